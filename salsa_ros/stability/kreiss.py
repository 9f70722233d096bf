"""Discrete-time Kreiss constant with a global (certified) supremum.

K(M) = sup_{|z|>1} (|z| - 1) ||(zI - M)^{-1}||_2 = sup_{r>1} (r - 1) / h(r),
h(r) = min_{|z|=r} sigma_min(zI - M).

The Kreiss matrix theorem bounds the transient growth of the powers of M:
K(M) <= sup_k ||M^k||_2 <= e * n * K(M); it is the quantity that tells a
power-bounded but strongly non-normal propagator from a benign one.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla

__all__ = ["KreissResult", "kreiss_constant", "kreiss_constant_details"]

#: |rho(M) - 1| below this is treated as "on the unit circle" (see Notes of
#: kreiss_constant_details): the eigenvalues of a matrix with a unimodular
#: eigenvalue come out of LAPACK within a few ulps of 1, never exactly on it.
MARGINAL_TOL = 1e-12
#: Lowest radius r = 1 + MARGINAL_DELTA searched when rho(M) is marginal.
MARGINAL_DELTA = 1e-6
_MAX_NODES = 400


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
    if a.ndim < 2 or a.shape[-1] != a.shape[-2] or a.shape[-1] == 0:
        raise ValueError(f"{name} must have shape (n, n) or (..., n, n) with n >= 1, got {a.shape}")
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
    a = a.astype(np.complex128)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or Inf")
    return a


class _Problem:
    """sigma_min(zI - T) on circles, for T the complex Schur form of M."""

    def __init__(self, T: np.ndarray):
        self.T = T
        self.n = T.shape[0]
        self.eye = np.eye(self.n)
        self.TH = T.conj().T
        self.n_evals = 0
        self.n_eigs = 0
        lam = np.diag(T)
        # eigenvalue angles, largest modulus first: near the spectrum the
        # minimiser of sigma_min on a circle sits close to one of them.
        order = np.argsort(-np.abs(lam))
        self.eig_angles = np.angle(lam[order][:8])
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
        """sigma_min and d sigma / d theta at z = r e^{i th}."""
        z = r * np.exp(1j * th)
        U, s, Vh = np.linalg.svd(z * self.eye - self.T)
        self.n_evals += 1
        w = np.vdot(U[:, -1], Vh[-1].conj())  # u^H v; d sigma = Re(u^H dA v)
        self._record(r, np.array([th]), s[-1:])
        return s[-1], float(np.real(1j * z * w))

    def _record(self, r, th, s):
        # any evaluated point gives a valid lower bound (r-1)/sigma <= K
        if r > 1.0:
            with np.errstate(divide="ignore"):
                g = (r - 1.0) / s
            k = int(np.argmax(g))
            if g[k] > self.best[0]:
                self.best = (float(g[k]), complex(r * np.exp(1j * th[k])))

    # -- inner problem ---------------------------------------------------------
    def refine_theta(self, r: float, th: float, s0: float):
        """Local min of sigma_min over theta (safeguarded secant on d/dtheta)."""
        best_s, best_t = s0, th
        s, d = self.sig_d(r, th)
        if s < best_s:
            best_s, best_t = s, th
        step = -np.sign(d) * 1e-4 if d != 0 else 0.0
        t_prev, d_prev = th, d
        for _ in range(10):
            if step == 0.0:
                break
            t = t_prev + step
            s, d = self.sig_d(r, t)
            if s < best_s:
                best_s, best_t = s, t
            denom = d - d_prev
            if denom * step > 0:  # positive curvature: secant (Newton) step
                new = -d * step / denom
            else:  # concave locally: walk downhill
                new = -np.sign(d) * 4 * abs(step)
            new = float(np.clip(new, -0.3, 0.3))
            t_prev, d_prev, step = t, d, new
            if abs(step) < 1e-11:
                break
        return best_s, best_t

    def crossings(self, r: float, gamma: float) -> np.ndarray:
        """Angles on |z| = r where some singular value of zI - T equals gamma.

        gamma is a singular value of zI - T with |z| = r iff z is an
        eigenvalue of [[T, gamma I], [0, r^2 I]] - z [[I, 0], [gamma I, T^H]]:
        the pencil says (T - zI) u + gamma v = 0 and -z gamma u +
        (r^2 I - z T^H) v = 0; on the circle r^2 = z conj(z), so the second
        row is conj(z) I - T^H = (zI - T)^H applied to v equals gamma u.
        """
        n = self.n
        A = np.zeros((2 * n, 2 * n), complex)
        B = np.zeros((2 * n, 2 * n), complex)
        A[:n, :n] = self.T
        A[:n, n:] = gamma * self.eye
        A[n:, n:] = r * r * self.eye
        B[:n, :n] = self.eye
        B[n:, :n] = gamma * self.eye
        B[n:, n:] = self.TH
        self.n_eigs += 1
        ab = sla.eigvals(A, B, homogeneous_eigvals=True, check_finite=False,
                         overwrite_a=True)
        al, be = ab[0], ab[1]
        ok = np.abs(be) > 1e-300
        z = al[ok] / be[ok]
        # eigenvalues off the circle come in pairs (z, r^2/conj z); genuine
        # crossings are accurate to ~eps*cond, tangencies to ~sqrt(eps).
        on = np.abs(np.abs(z) / r - 1.0) < 1e-6
        return np.sort(np.angle(z[on]))

    def h_cert(self, r: float, tau: float, seeds):
        """(h_est, theta, lower): h_est = sigma_min at theta (>= h(r)) and a
        certified lower bound h(r) >= lower = h_est (1 - tau).

        Boyd-Balakrishnan: if the pencil at gamma' = h_est (1 - tau) has no
        eigenvalue on the circle, sigma_min - gamma' has no zero on it and is
        positive at theta, hence everywhere; otherwise the midpoints of the
        arcs between crossings contain a point of every sublevel arc.
        """
        th = np.concatenate([np.asarray(seeds, float), self.eig_angles,
                             np.linspace(-np.pi, np.pi, 8, endpoint=False) + np.pi / 8])
        s = self.sig_batch(r, th)
        k = int(np.argmin(s))
        h, t = self.refine_theta(r, th[k], s[k])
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
            h, t = self.refine_theta(r, mids[k], sm[k])
        return h, t, 0.0  # pragma: no cover - BB converges quadratically


def _ub_interval(a, la, b, lb):
    """Upper bound of (r-1)/h(r) on [a, b] from certified h(a) >= la, h(b) >= lb.

    Uses (i) log h concave in log r with slope >= 1 (Hadamard three-circle
    theorem for the subharmonic log||R(z)||, which behaves like -log|z| at
    infinity), so h(r) >= la (r/a)^p, p = max(1, log(lb/la)/log(b/a)); and
    (ii) h monotone and 1-Lipschitz: h(r) >= max(la, lb - (b - r)).
    """
    if la <= 0.0:
        if lb <= 0.0:
            return math.inf
        # only the Lipschitz bound is available
        c = b - lb
        return math.inf if a <= c else max((a - 1) / (a - c), (b - 1) / lb)
    p = 1.0
    if lb > la and b > a:
        p = max(1.0, math.log(lb / la) / math.log(b / a))
    rc = b if p <= 1.0 + 1e-15 else min(max(p / (p - 1.0), a), b)
    ub1 = (rc - 1.0) / (la * (rc / a) ** p)
    c = b - lb
    rs = min(max(la + c, a), b)
    ub2 = max((rs - 1.0) / la, (b - 1.0) / lb if lb > 0 else math.inf)
    return max(0.0, min(ub1, ub2))


def _num_radius_ub(T: np.ndarray) -> float:
    """Upper bound on the numerical radius w(T) = max_theta l_max(Re(e^{i th} T)).

    lambda_max(Re(e^{i th} T)) is the support function of the numerical range
    W(T); W(T) lies in the N-gon of those supporting half-planes, whose
    vertices have modulus <= max_k f(th_k) / cos(pi / N).
    """
    N = 24
    th = np.linspace(0, 2 * np.pi, N, endpoint=False)
    E = np.exp(1j * th)[:, None, None] * T
    H = 0.5 * (E + np.conj(np.swapaxes(E, -1, -2)))
    f = np.linalg.eigvalsh(H)[:, -1].max()
    return float(max(f, 0.0) / math.cos(math.pi / N))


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
    secant minimisation over theta seeded on a grid plus the eigenvalue
    angles, then *certified*: a Boyd-Balakrishnan level-set test (one
    2n x 2n generalized eigenproblem, see ``_Problem.crossings``) at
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

    P = _Problem(T)
    normM = float(np.linalg.svd(T, compute_uv=False)[0])
    omega = min(normM, _num_radius_ub(T)) if normM > 1.0 else normM
    marginal = rho >= 1.0 - MARGINAL_TOL
    tau_min = rtol / 5.0

    # nodes: r -> (h_est, theta, lower, tau)
    nodes: dict[float, list] = {}

    def L():
        return max(1.0, P.best[0])

    def add(r, tau=None):
        if r in nodes:
            return
        seeds = [v[1] for v in nodes.values()][-3:]
        if tau is None:
            # quick estimate first: loose certificate where g is far below L
            s = P.sig_batch(r, np.concatenate([np.asarray(seeds, float), P.eig_angles]))
            g0 = (r - 1.0) / max(float(s.min()), 1e-300)
            tau = float(np.clip(0.3 * (1.0 - g0 / L()), tau_min, 1e-2))
        h, t, low = P.h_cert(r, tau, seeds)
        nodes[r] = [h, t, low, tau]

    if marginal:
        r_lo = 1.0 + MARGINAL_DELTA
        add(r_lo, tau_min)
        add(1.0 + 10 * MARGINAL_DELTA, tau_min)
        g1 = MARGINAL_DELTA / nodes[r_lo][0]
        g10 = 10 * MARGINAL_DELTA / nodes[1.0 + 10 * MARGINAL_DELTA][0]
        if g1 > 3.0 * g10 and g1 > 1e3:
            return KreissResult(math.inf, complex(1.0, 0.0), P.best[0], math.inf, P.n_evals, P.n_eigs)
    else:
        r_lo = 1.0
        add(1.0, 1e-2)
    # initial radii: geometric in r - 1 from the spectral gap to past ||M||
    d0 = max(1.0 - rho, MARGINAL_DELTA)
    d = d0
    while d < 2.0 * max(normM, 1.0):
        add(1.0 + d)
        d *= 10.0
    add(1.0 + d)

    upper = math.inf
    for _ in range(_MAX_NODES):
        rs = sorted(nodes)
        lo = [nodes[r][2] for r in rs]
        lbest = L()
        thr = lbest * (1.0 + rtol)
        ubs = [_ub_interval(rs[i], lo[i], rs[i + 1], lo[i + 1]) for i in range(len(rs) - 1)]
        # tail [r_m, inf): h >= max(l_m r / r_m, r - omega)
        rm, lm = rs[-1], lo[-1]
        if omega <= 1.0:
            ub_tail = 1.0
        elif lm <= 0.0 or lm >= rm:
            ub_tail = math.inf
        else:
            rc = max(rm, omega / (1.0 - lm / rm))
            ub_tail = (rc - 1.0) / (rc - omega)
        upper = max(max(ubs, default=0.0), ub_tail, lbest)
        if upper <= thr:
            break
        if ub_tail > thr and ub_tail >= max(ubs, default=0.0):
            target = omega + (omega - 1.0) / max(thr - 1.0, 1e-300)
            add(min(max(2.0 * rm, target * 1.01), 100.0 * rm))
            continue
        i = int(np.argmax(ubs))
        a_, b_ = rs[i], rs[i + 1]
        # an endpoint whose loose certificate alone blocks pruning: tighten it
        tightened = False
        for r in (a_, b_):
            if nodes[r][3] > tau_min:
                h, t, _, _ = nodes[r]
                nodes.pop(r)
                P_seed = t
                hh, tt, low = P.h_cert(r, tau_min, [P_seed])
                nodes[r] = [hh, tt, low, tau_min]
                tightened = True
        if tightened:
            continue
        w = b_ - a_
        rb = 1.0 + (P.best[1].real ** 2 + P.best[1].imag ** 2) ** 0.5 - 1.0 if math.isfinite(P.best[1].real) else None
        split = None
        if rb is not None and a_ - 1e-15 <= rb <= b_ + 1e-15:
            # the best point lies here: first put a node on it, then shrink
            # geometrically around it (chord bounds are second order in width)
            if min(rb - a_, b_ - rb) > 1e-3 * w:
                split = rb
            else:
                split = a_ + 0.15 * w if rb - a_ < b_ - rb else b_ - 0.15 * w
        if split is None:
            # local parabola in r through the node values of (r-1)/h_est
            split = 0.5 * (a_ + b_) if w < 1.0 or a_ <= 1.0 + 1e-300 else math.sqrt((a_ - 1.0) * (b_ - 1.0)) + 1.0
        if not (a_ < split < b_):
            split = 0.5 * (a_ + b_)
        if split in nodes or w <= 1e-14 * b_:
            break
        add(split)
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
