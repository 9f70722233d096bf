# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Discrete-time Kreiss constant with a global (certified) supremum.

K(M) = sup_{|z|>1} (|z| - 1) ||(zI - M)^{-1}||_2 = sup_{r>1} (r - 1) / h(r),
h(r) = min_{|z|=r} sigma_min(zI - M).

The Kreiss matrix theorem bounds the transient growth of the powers of M:
K(M) <= sup_k ||M^k||_2 <= e * n * K(M); it is the quantity that tells a
power-bounded but strongly non-normal propagator from a benign one.
"""
from __future__ import annotations

import cmath
import math
from typing import NamedTuple

import numpy as np

from salsa_ros.runtime.stability import lapack as _numpy_lapack
from salsa_ros.runtime.stability.local import as_square_batch

# LAPACK: the library numpy links, through ctypes (stability/lapack.py: no scipy in the monitor process, whose
# import costs it ~18 MB), else scipy's wrappers of the same routines.
if _numpy_lapack.ROUTINES is None:  # pragma: no cover - depends on how numpy was built
    import scipy.linalg as sla
    from scipy.linalg import lapack as _lapack
    LAPACK = "scipy"
else:
    sla = _lapack = None
    LAPACK = "numpy"

__all__ = ["KreissResult", "kreiss_constant", "kreiss_constant_details"]

#: |rho(M) - 1| below this is treated as "on the unit circle" (see Notes of
#: kreiss_constant_details): the eigenvalues of a matrix with a unimodular
#: eigenvalue come out of LAPACK within a few ulps of 1, never exactly on it.
MARGINAL_TOL = 1e-12
#: Lowest radius r = 1 + MARGINAL_DELTA searched when rho(M) is marginal.
MARGINAL_DELTA = 1e-6
_MAX_NODES = 400
_GRID6 = np.linspace(-np.pi, np.pi, 6, endpoint=False) + np.pi / 6


class KreissResult(NamedTuple):
    """Kreiss constant with its certificate.

    value : float      best value found (= lower; inf when unbounded)
    z_argmax : complex where the supremum is attained (complex(inf, 0) when it
                       is only approached as |z| -> inf, e.g. normal M)
    lower : float      value attained at an evaluated point (always <= K)
    upper : float      rigorous upper bound from the branch-and-bound
    n_evals : int      number of sigma_min evaluations (SVDs), all phases
    n_eigs : int       number of 2n x 2n pencil eigen-solves (certificates)
    """

    value: float
    z_argmax: complex
    lower: float
    upper: float
    n_evals: int
    n_eigs: int


def _validate(M, name="M") -> np.ndarray:
    a = np.asarray(M)
    if a.dtype == bool:  # a 0/1 matrix is a matrix too
        a = a.astype(np.float64)
    a = as_square_batch(a, name)  # shape, numeric, finite: the checks local_stability makes
    if a.shape[-1] == 0:
        raise ValueError(f"{name} must have shape (n, n) or (..., n, n) with n >= 1, got {a.shape}")
    return a.astype(np.complex128)


class _Problem:
    """sigma_min(zI - T) on circles, for T the complex Schur form of M."""

    def __init__(self, T: np.ndarray, M0: np.ndarray | None = None):
        self.T = T
        self.n = T.shape[0]
        self.eye = np.eye(self.n)
        self.TH = T.conj().T
        self.negT = np.asfortranarray(-T)
        # the level-set pencil is unitarily similar for T and for M itself:
        # a real M gives a real pencil (real QZ, ~4x cheaper than complex)
        if M0 is None:
            M0 = T
        self.real = not np.iscomplexobj(M0)
        self.M0 = M0
        self.M0H = M0.conj().T
        n2 = 2 * self.n
        self._lwork = max(64 * n2, 1)
        self.n_evals = 0
        self.n_eigs = 0
        lam = np.diag(T)
        # eigenvalue angles, largest modulus first: near the spectrum the
        # minimiser of sigma_min on a circle sits close to one of them.
        order = np.argsort(-np.abs(lam))
        self.eig_angles = np.angle(lam[order][:6])
        self.best = (0.0, complex(math.inf, 0.0))  # (g, z)

    # -- sigma_min -----------------------------------------------------------
    def sig_batch(self, r: float, th: np.ndarray) -> np.ndarray:
        z = r * np.exp(1j * th)
        A = z[:, None, None] * self.eye - self.T
        self.n_evals += len(th)
        s = np.linalg.svd(A, compute_uv=False)[:, -1]
        self._record(r, th, s)
        return s

    def sig_d(self, r: float, th: float):
        """Compute sigma_min, d sigma/d theta, d sigma/d r and d^2 sigma/d theta^2 at z = r e^{i th}.

        First and second order perturbation theory of a simple singular value,
        from the full SVD.
        """
        e = cmath.exp(1j * th)
        z = r * e
        A = self.negT.copy(order="F")
        A.flat[:: self.n + 1] += z
        if _lapack is None:
            U, s, Vh = np.linalg.svd(A)  # zgesdd, jobz 'A', as scipy's wrapper calls it
        else:
            U, s, Vh, info = _lapack.zgesdd(A, overwrite_a=1)
            if info != 0:  # pragma: no cover - fall back to numpy's driver
                U, s, Vh = np.linalg.svd(z * self.eye - self.T)
        self.n_evals += 1
        vh = Vh[-1]  # conj(v)
        sn = float(s[-1])
        iz = 1j * z
        p = iz * np.conj(vh @ U)  # a_jn = u_j^H A' v_n, A' = i z I
        q = iz.conjugate() * (Vh @ U[:, -1])  # conj(a_nj), a_nj = u_n^H A' v_j
        w = p[-1] / iz  # u^H v; d sigma = Re(u^H dA v)
        self._record1(r, th, sn)
        if sn > 0.0:
            sj = s[:-1]
            pp, qq = p[:-1], q[:-1]
            t1 = pp + qq
            t2 = pp - qq
            d2 = ((-z * w).real
                  + float(np.dot((t1.real ** 2 + t1.imag ** 2), 0.5 / np.minimum(sn - sj, -1e-300)))
                  + float(np.dot((t2.real ** 2 + t2.imag ** 2), 0.5 / (sn + sj)))
                  + p[-1].imag ** 2 / sn)
        else:
            d2 = math.nan
        return sn, (iz * w).real, (e * w).real, d2

    def _record1(self, r, th, s):
        if r > 1.0 and s > 0.0:
            g = (r - 1.0) / s
            if g > self.best[0]:
                self.best = (g, complex(r * np.exp(1j * th)))
        elif r > 1.0 and self.best[0] < math.inf:
            self.best = (math.inf, complex(r * np.exp(1j * th)))

    def _record(self, r, th, s):
        # any evaluated point gives a valid lower bound (r-1)/sigma <= K
        if r > 1.0:
            with np.errstate(divide="ignore"):
                g = (r - 1.0) / s
            k = int(np.argmax(g))
            if g[k] > self.best[0]:
                self.best = (float(g[k]), complex(r * np.exp(1j * th[k])))

    # -- inner problem ---------------------------------------------------------
    def refine_theta(self, r: float, th: float, s0: float, tol: float = 1e-14):
        """Find a local min of sigma_min over theta.

        Safeguarded Newton on d/dtheta, exact second derivative from the SVD.
        """
        s, d, dr, d2 = self.sig_d(r, th)
        t = th
        walk = 1e-3
        for _ in range(12):
            if d == 0.0:
                break
            if d2 > 0.0 and math.isfinite(d2):
                step = -d / d2
                # predicted decrease d^2 / (2 d2) negligible: converged
                if d * d <= 2.0 * tol * d2 * s:
                    break
            else:  # concave locally: walk downhill
                step = -math.copysign(walk, d)
                walk = min(4.0 * walk, 0.3)
            step = min(max(step, -0.3), 0.3)
            if abs(step) < 1e-12:
                break
            for _bt in range(6):
                sn, dn, drn, d2n = self.sig_d(r, t + step)
                if sn <= s:
                    break
                step *= 0.5
            if sn > s:
                break
            t, s, d, dr, d2 = t + step, sn, dn, drn, d2n
        self.last_dr = dr
        return s, t

    def crossings(self, r: float, gamma: float) -> np.ndarray:
        """Angles on |z| = r where some singular value of zI - T equals gamma.

        gamma is a singular value of zI - T with |z| = r iff z is an
        eigenvalue of [[T, gamma I], [0, r^2 I]] - z [[I, 0], [gamma I, T^H]]:
        the pencil says (T - zI) u + gamma v = 0 and -z gamma u +
        (r^2 I - z T^H) v = 0; on the circle r^2 = z conj(z), so the second
        row is conj(z) I - T^H = (zI - T)^H applied to v equals gamma u.
        """
        n = self.n
        dt = float if self.real else complex
        A = np.zeros((2 * n, 2 * n), dt, order="F")
        B = np.zeros((2 * n, 2 * n), dt, order="F")
        A[:n, :n] = self.M0
        idx = np.arange(n)
        A[idx, n + idx] = gamma
        A[n + idx, n + idx] = r * r
        B[idx, idx] = 1.0
        B[n + idx, idx] = gamma
        B[n:, n:] = self.M0H
        self.n_eigs += 1
        if _lapack is None and self.real:
            ar, ai, be, info = _numpy_lapack.dggev(A, B, self._lwork)
            al = ar + 1j * ai
        elif _lapack is None:
            al, be, info = _numpy_lapack.zggev(A, B, self._lwork)
        elif self.real:
            ar, ai, be, _, _, _, info = _lapack.dggev(
                A, B, compute_vl=0, compute_vr=0, lwork=self._lwork, overwrite_a=1, overwrite_b=1)
            al = ar + 1j * ai
        else:
            al, be, _, _, _, info = _lapack.zggev(
                A, B, compute_vl=0, compute_vr=0, lwork=self._lwork, overwrite_a=1, overwrite_b=1)
        if info != 0:  # pragma: no cover - QZ failure: retry through scipy
            import scipy.linalg as sla_
            A2 = np.zeros((2 * n, 2 * n), complex)
            B2 = np.zeros((2 * n, 2 * n), complex)
            A2[:n, :n] = self.T
            A2[:n, n:] = gamma * self.eye
            A2[n:, n:] = r * r * self.eye
            B2[:n, :n] = self.eye
            B2[n:, :n] = gamma * self.eye
            B2[n:, n:] = self.TH
            ab = sla_.eigvals(A2, B2, homogeneous_eigvals=True, check_finite=False)
            al, be = ab[0], ab[1]
        ok = np.abs(be) > 1e-300
        z = al[ok] / be[ok]
        # eigenvalues off the circle come in pairs (z, r^2/conj z); genuine
        # crossings are accurate to ~eps*cond, tangencies to ~sqrt(eps).
        on = np.abs(np.abs(z) / r - 1.0) < 1e-6
        return np.sort(np.angle(z[on]))

    def h_cert(self, r: float, tau: float, seeds, full: bool = True):
        """Return (h_est, theta, lower): h_est = sigma_min at theta (>= h(r)) and a certified lower bound.

        The certified bound is h(r) >= lower = h_est (1 - tau).

        Boyd-Balakrishnan: if the pencil at gamma' = h_est (1 - tau) has no
        eigenvalue on the circle, sigma_min - gamma' has no zero on it and is
        positive at theta, hence everywhere; otherwise the midpoints of the
        arcs between crossings contain a point of every sublevel arc.
        """
        # the local minimum only has to be accurate well inside tau (its
        # excess over the true minimum only makes the certificate fail)
        rtol_in = 0.05 * tau
        if full or len(seeds) == 0:
            th = np.concatenate([np.asarray(seeds, float), self.eig_angles, _GRID6])
        else:
            # bisection nodes: the neighbours' minimisers are near-optimal
            # seeds; a wrong local minimum is caught by the level-set test
            # below (crossings), so globality does not rest on the seeds.
            th = np.asarray(seeds, float)
        if self.real:
            # sigma_min(conj(z) I - M) = sigma_min(z I - M) for real M
            th = np.unique(np.abs(th))
        if not full and th.size and np.ptp(th) < 1e-3:
            # neighbours agree on the minimiser: refine from it directly
            h, t = self.refine_theta(r, float(th[0]), math.inf, rtol_in)
        else:
            s = self.sig_batch(r, th)
            k = int(np.argmin(s))
            h, t = self.refine_theta(r, th[k], s[k], rtol_in)
        for _ in range(30):
            gam = h * (1.0 - tau)
            if gam <= 0.0:
                return h, t, 0.0
            ang = self.crossings(r, gam)
            if ang.size == 0:
                return h, t, gam
            mids = np.concatenate([(ang[:-1] + ang[1:]) / 2, [(ang[-1] + ang[0]) / 2 + np.pi]])
            sm = self.sig_batch(r, mids)
            k = int(np.argmin(sm))
            if sm[k] >= gam:
                # every crossing belongs to a larger singular value (or is a
                # rounding artefact): the sublevel set of sigma_min is empty
                return h, t, gam
            h, t = self.refine_theta(r, mids[k], sm[k], rtol_in)
        return h, t, 0.0  # pragma: no cover - BB converges quadratically


def _ub_interval(a, la, b, lb):
    """Upper bound of (r-1)/h(r) on [a, b] from certified h(a) >= la, h(b) >= lb.

    Uses (i) log h concave in log r with slope >= 1 (Hadamard three-circle
    theorem for the subharmonic log||R(z)||, which behaves like -log|z| at
    infinity), so h(r) >= la (r/a)^p, p = max(1, log(lb/la)/log(b/a)); and
    (ii) h monotone and 1-Lipschitz: h(r) >= max(la, lb - (b - r)).
    Returns (bound, r where the bound is attained).
    """
    if la <= 0.0:
        if lb <= 0.0:
            return math.inf, 0.5 * (a + b)
        # only the Lipschitz bound is available
        c = b - lb
        if a <= c:
            return math.inf, 0.5 * (a + b)
        return (max((a - 1) / (a - c), (b - 1) / lb), b)
    p = 1.0
    if lb > la and b > a:
        p = max(1.0, math.log(lb / la) / math.log(b / a))
    rc = b if p <= 1.0 + 1e-15 else min(max(p / (p - 1.0), a), b)
    ub1 = (rc - 1.0) / (la * (rc / a) ** p)
    rs = min(max(la + b - lb, a), b)
    ub2 = max((rs - 1.0) / la, (b - 1.0) / lb if lb > 0 else math.inf)
    if ub1 <= ub2:
        return max(0.0, ub1), rc
    return max(0.0, ub2), rs


def _num_radius_ub(T: np.ndarray, N: int = 32) -> float:
    """Rigorous upper bound on the numerical radius w(T).

    f(th) = lambda_max(Re(e^{-i th} T)) is the support function of the
    numerical range W(T), so W(T) lies in the polygon cut out by the N
    supporting half-planes {Re(e^{-i th_k} w) <= f_k}; w(T) is at most the
    largest vertex modulus of that polygon (exact formula for the
    intersection of two adjacent supporting lines).
    """
    th = np.linspace(0, 2 * np.pi, N, endpoint=False)
    E = np.exp(-1j * th)[:, None, None] * T
    H = 0.5 * (E + np.conj(np.swapaxes(E, -1, -2)))
    f = np.linalg.eigvalsh(H)[:, -1]
    f1 = np.roll(f, -1)
    dlt = 2 * np.pi / N
    v2 = (f * f + f1 * f1 - 2 * f * f1 * math.cos(dlt)) / math.sin(dlt) ** 2
    return float(math.sqrt(max(float(v2.max()), 0.0)) * (1 + 1e-12))


def _tail_ub(r_m: float, omega: float, normM: float, normM2: float) -> float:
    """Upper bound of (r-1)/h(r) on [r_m, inf) from the Neumann series.

    With w = 1/z, t = |w| = 1/r, F = (I - wM)^{-1} = I + wM + w^2 M^2 F, so
    ||F|| <= ||I + wM|| + t^2 ||M^2|| / (1 - t w(M)), ||I + wM||^2 <=
    1 + 2 t w(M) + t^2 ||M||^2, and (r-1)/h(r) <= (1 - t) max_{|w|=t} ||F||.
    The bound B(t) is increasing in t and (1 - t) decreasing, so on a grid
    max (1 - t) B(t) <= max_i (1 - t_i) B(t_{i+1}): rigorous, and tight to
    second order in 1/r (the first-order term 1 + (w - 1)/r is exact).
    """
    t_m = 1.0 / r_m
    if t_m * omega >= 1.0:
        return math.inf
    t = np.linspace(0.0, t_m, 257)
    B = np.sqrt(1 + 2 * t * omega + (t * normM) ** 2) + t * t * normM2 / (1 - t * omega)
    return float(np.max((1 - t[:-1]) * B[1:]))


def kreiss_constant_details(M, rtol: float = 1e-6) -> KreissResult:
    """Discrete-time Kreiss constant of one matrix, with certificate.

    Parameters
    ----------
    M : array_like, shape (n, n)
        Real or complex square matrix (the one-step propagator).
    rtol : float
        Relative gap ``upper <= lower * (1 + rtol)`` at which the search stops.

    Returns
    -------
    KreissResult
        ``value`` (inf when rho(M) > 1), ``z_argmax``, ``lower``, ``upper``,
        ``n_evals`` (sigma_min evaluations) and ``n_eigs`` (pencil solves).

    Notes
    -----
    Algorithm. M is reduced once to complex Schur form T (unitary, so the
    resolvent norm is unchanged). For a radius r the inner value
    h(r) = min_theta sigma_min(r e^{i theta} I - T) is obtained by a local
    Newton minimisation over theta (exact first and second derivatives of
    the smallest singular value from one SVD) seeded on a grid plus the
    eigenvalue angles (bisection nodes: the neighbouring nodes' minimisers),
    then *certified*: a Boyd-Balakrishnan level-set test (one 2n x 2n
    generalized eigenproblem, see ``_Problem.crossings``; real QZ through
    LAPACK when M is real, the pencil being built from M itself) at
    gamma' = h (1 - tau) either proves h(r) >= gamma' or yields arcs whose
    midpoints improve h, quadratically convergent. The outer problem over
    r in (1, inf) is a branch-and-bound on radii using only rigorous facts:
    log h is concave in log r with slope >= 1 for r > rho(M) (three-circle
    theorem for the subharmonic log ||R(z)||), h is 1-Lipschitz, and
    h(r) >= r - w(M) with w the numerical radius (sigma_min(zI - M) >=
    dist(z, W(M))), which bounds the unbounded tail. Each interval gets an
    upper bound on (r - 1)/h(r) from the certified lower values at its ends;
    the interval with the largest bound is split (parabolic step toward the
    best node, else at the bound's maximiser) until
    max bound <= lower * (1 + rtol). The supremum is therefore global: every
    r > 1 is covered by a certified bound, and every theta by the level-set
    test, no grid is trusted. tau per node is loose (<= 1e-2) far from the
    maximum and rtol/5 near it, so only nodes that matter pay for accuracy.

    rho(M) > 1 + 1e-12: power-unbounded, K = inf. |rho(M) - 1| <= 1e-12
    (e.g. I, a rotation, or a Jordan block at 1): the search is restricted to
    r >= 1 + 1e-6 and the constant is declared inf when (r - 1)/h(r) grows
    like 1/(r - 1) between r - 1 = 1e-5 and 1e-6 (a defective unimodular
    eigenvalue, exactly the Jordan-block case, where K = inf); a semisimple
    unimodular spectrum gives a finite K (1 for I or a rotation).
    Normal M (Schur form diagonal to 1e-14) with rho <= 1 returns K = 1
    exactly without search.

    """
    a = _validate(M)
    if a.ndim != 2:
        raise ValueError(f"M must have shape (n, n) for details, got {a.shape}; use kreiss_constant for batches")
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"rtol must be a positive finite float, got {rtol}")
    if sla is None:
        T, info = _numpy_lapack.schur_complex(a)
        if info != 0:  # pragma: no cover - QR failure: scipy's driver says how
            import scipy.linalg as sla_
            T, _ = sla_.schur(a, output="complex", check_finite=False)
    else:
        T, _ = sla.schur(a, output="complex", check_finite=False)
    lam = np.diag(T)
    rho = float(np.max(np.abs(lam)))
    inf_z = complex(math.inf, 0.0)
    if rho > 1.0 + MARGINAL_TOL:
        k = int(np.argmax(np.abs(lam)))
        return KreissResult(math.inf, complex(lam[k]), math.inf, math.inf, 0, 0)
    scale = max(float(np.max(np.abs(T))), 1e-300)
    if np.max(np.abs(np.triu(T, 1))) <= 1e-14 * scale:
        # normal: ||R(z)|| = 1/dist(z, spec), (r-1)/(r-rho) < 1 -> 1 at inf
        return KreissResult(1.0, inf_z, 1.0, 1.0, 0, 0)

    M0 = a.real.copy() if not np.any(a.imag) else a
    P = _Problem(T, M0)
    sv = np.linalg.svd(T, compute_uv=False)
    normM = float(sv[0])
    normM2 = float(np.linalg.norm(T @ T, 2))
    omega = min(normM, _num_radius_ub(T)) if normM > 1.0 else normM
    marginal = rho >= 1.0 - MARGINAL_TOL
    tau = rtol / 5.0  # certified h(r) >= h_est (1 - tau) at every node

    nodes: dict[float, tuple] = {}  # r -> (h_est, theta, certified lower)

    def L():
        return max(1.0, P.best[0])

    def add(r, seeds=(), full=True):
        if r in nodes:
            return
        rs = sorted(nodes)
        j = int(np.searchsorted(rs, r))
        near = [nodes[rs[i]][1] for i in (j - 1, j) if 0 <= i < len(rs)]
        nodes[r] = P.h_cert(r, tau, list(seeds) + near, full)

    def g_node(r):
        return (r - 1.0) / nodes[r][0] if nodes[r][0] > 0 else math.inf

    if marginal:
        r_lo = 1.0 + MARGINAL_DELTA
        add(r_lo)
        add(1.0 + 10 * MARGINAL_DELTA)
        g1, g10 = g_node(r_lo), g_node(1.0 + 10 * MARGINAL_DELTA)
        if g1 > 3.0 * g10 and g1 > 1e3:
            return KreissResult(math.inf, complex(1.0, 0.0), P.best[0], math.inf, P.n_evals, P.n_eigs)
    else:
        r_lo = 1.0
        add(1.0)
    # coarse radii: geometric in r - 1 from the spectral gap to past ||M||
    d = max(1.0 - rho, MARGINAL_DELTA)
    while True:
        add(1.0 + d)
        if d >= 2.0 * max(normM, 1.0):
            break
        d *= 10.0

    # -- local phase: maximise g(r) = (r-1)/h(r) near the best coarse node by
    # regula falsi on N(r) = h - (r-1) h' (sign of g'); these evaluations are
    # not certified (they only ever raise the lower bound).
    rs = sorted(nodes)
    k = max(range(len(rs)), key=lambda i: g_node(rs[i]))
    theta = nodes[rs[k]][1]

    def local(r, th):
        h, t = P.refine_theta(r, th, math.inf)
        return h - (r - 1.0) * P.last_dr, h, t, P.last_dr

    pts = []  # (r, N, h, h')
    lo = rs[k - 1] if k > 0 else rs[k]
    hi = rs[k + 1] if k + 1 < len(rs) else 4.0 * rs[k]
    Nk, hk, theta, dk = local(rs[k], theta)
    pts.append((rs[k], Nk, hk, dk))
    if Nk > 0:
        lo_v, lo = Nk, rs[k]
        Nh, _, th_h, dh = local(hi, theta)
        hi_v = Nh
    else:
        hi_v, hi = Nk, rs[k]
        lo_v = local(lo, theta)[0] if lo > 1.0 else 1.0
    if lo_v > 0 > hi_v:
        side = 0
        for _ in range(40):
            rn = hi - hi_v * (hi - lo) / (hi_v - lo_v)
            if not (lo < rn < hi):
                rn = 0.5 * (lo + hi)
            Nn, hn, theta, dn = local(rn, theta)
            pts.append((rn, Nn, hn, dn))
            if Nn > 0:
                lo, lo_v = rn, Nn
                if side == 1:
                    hi_v *= 0.5  # Illinois: avoid a stuck endpoint
                side = 1
            else:
                hi, hi_v = rn, Nn
                if side == -1:
                    lo_v *= 0.5
                side = -1
            if hi - lo <= 1e-7 * hi or Nn == 0.0:
                break
    z_loc = P.best[1]
    if math.isfinite(z_loc.real):
        r_star = abs(z_loc)
        # bracket nodes at +-ds in log r: the chord bound's excess over the
        # truth is |phi''| ds^2 / 8 in log h, so this width meets rtol.
        pts.sort()
        phi2 = 1.0
        if len(pts) >= 2:
            q = sorted(pts, key=lambda p_: abs(p_[0] - r_star))[:2]
            (r1, _, h1, d1), (r2, _, h2, d2) = q
            if abs(r1 - r2) > 0:
                phi2 = abs((r1 * d1 / h1 - r2 * d2 / h2) / math.log(r1 / r2))
        ds = float(np.clip(0.8 * math.sqrt(8 * tau / max(phi2, 1e-12)), 1e-7, 0.2))
        # two nodes at r* e^{+-ds} (not r* itself): the chord over the
        # whole bracket exceeds the truth by phi'' (2 ds)^2 / 8 <= 0.52 rtol,
        # which with tau = rtol / 5 still closes the bracket at once.
        th_star = [math.atan2(z_loc.imag, z_loc.real)]
        r_left, r_right = r_star * math.exp(-ds), r_star * math.exp(ds)
        if r_left > r_lo:
            add(r_left, th_star)
            add(r_right, th_star)
        else:
            add(r_star, th_star)
            add(r_right)

    iv_cache: dict = {}
    tail_cache: dict = {}

    def tail(r):
        v = tail_cache.get(r)
        if v is None:
            v = tail_cache[r] = _tail_ub(r, omega, normM, normM2)
        return v

    upper = math.inf
    for _ in range(_MAX_NODES):
        rs = sorted(nodes)
        lows = [nodes[r][2] for r in rs]
        lbest = L()
        thr = lbest * (1.0 + rtol)
        ivs = []
        for i in range(len(rs) - 1):  # interval bounds depend on its ends only
            key = (rs[i], rs[i + 1])
            v = iv_cache.get(key)
            if v is None:
                v = iv_cache[key] = _ub_interval(rs[i], lows[i], rs[i + 1], lows[i + 1])
            ivs.append(v)
        ubs = [v[0] for v in ivs]
        rm, lm = rs[-1], lows[-1]
        if omega <= 1.0:
            ub_tail = 1.0
        else:
            ub_tail = tail(rm)
            if 0.0 < lm < rm:
                rc = max(rm, omega / (1.0 - lm / rm))
                ub_tail = min(ub_tail, (rc - 1.0) / (rc - omega))
        upper = max(max(ubs, default=0.0), ub_tail, lbest)
        if upper <= thr:
            break
        if ub_tail > thr and ub_tail >= max(ubs, default=0.0):
            # smallest radius (by doubling) past which the Neumann bound prunes
            r_new = 2.0 * rm
            while tail(r_new) > thr and r_new < 1e15:
                r_new *= 2.0
            add(r_new)
            continue
        i = int(np.argmax(ubs))
        a_, b_ = rs[i], rs[i + 1]
        w = b_ - a_
        if w <= 1e-13 * b_:
            break  # cannot split further in floating point
        # Piyavskii-style: split where the bound peaks, kept off the ends
        split = min(max(ivs[i][1], a_ + 0.1 * w), b_ - 0.1 * w)
        add(split, full=False)
    zb = P.best[1]
    lower = P.best[0]
    if lower < 1.0:
        lower, zb = 1.0, inf_z
    return KreissResult(float(lower), zb, float(lower), float(max(upper, lower)), P.n_evals, P.n_eigs)


def kreiss_constant(M, rtol: float = 1e-6):
    """Discrete-time Kreiss constant K(M) = sup_{|z|>1} (|z|-1) ||(zI-M)^{-1}||_2.

    Parameters
    ----------
    M : array_like, shape (n, n) or (..., n, n)
        Real or complex square matrix, or a batch of them (looped).
    rtol : float
        Target relative accuracy of the certified global supremum.

    Returns
    -------
    float or ndarray
        Python float for one matrix (``math.inf`` when rho(M) > 1, i.e. the
        powers are unbounded), else an array of shape ``M.shape[:-2]``.

    Notes
    -----
    K >= 1 always (the |z| -> inf limit), K = 1 for normal M with rho <= 1,
    and 1 <= K <= sup_k ||M^k|| <= e n K (Kreiss matrix theorem). See
    :func:`kreiss_constant_details` for the algorithm and the certificate.

    """
    a = _validate(M)
    if a.ndim == 2:
        return kreiss_constant_details(a, rtol).value
    flat = a.reshape(-1, a.shape[-2], a.shape[-1])
    out = np.array([kreiss_constant_details(m, rtol).value for m in flat], float)
    return out.reshape(a.shape[:-2])
