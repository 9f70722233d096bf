# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The exterior eigenvalues of M_t = I + A_t at large h, warm-started from the previous observation.

The monitor reads three numbers from the spectrum of M = I + A_t: rho(M) = max |lambda|,
rho(A_t) = max |lambda - 1| and max |Im lambda|. Each is the maximum of a convex function over the
eigenvalues, so each is attained at a vertex of their convex hull: an *exterior* eigenvalue. A
dense solve (LAPACK dgeev) finds all h of them in O(h^3): at h = 128 that is 5-10 ms on one core,
beyond a 500 Hz loop. Consecutive observations of a robot give nearby A_t, so the exterior
eigenvalues move little from one step to the next; this module tracks them:

    B      orthonormal basis: the previous step's wanted Ritz vectors (real and imaginary parts)
    repeat Rayleigh-Ritz on span(B): H = B^T M B, (theta, w) = eig(H), y = B w
           residual r = M y - theta y of each wanted pair (largest |theta|, |theta - 1|, |Im theta|)
           stop when every wanted residual is <= tol (relative to max(1, |theta|))
           else B <- orth([B, Re r, Im r]) (Davidson expansion without preconditioner: a Krylov step);
                a basis wider than ``max_basis`` restarts from the wanted Ritz vectors

The error is bounded and reported. A Ritz pair (theta, y), ||y|| = 1, with residual ||r|| is an
exact eigenpair of M + E for E = -r y^H, ||E||_2 = ||r||: ``bound`` is the largest such backward
error among the three pairs the numbers come from (the forward error of a simple eigenvalue is at
most about its condition number times this). What no residual can show is an exterior eigenvalue
whose eigenvector the basis has not met: every ``full_every``-th call (and the first, and after a
solve that does not converge in ``max_iter`` sweeps) is a full dgeev, which also re-seeds the basis
from the exact Schur vectors; bench/bench_robot_scale.py reports the largest difference from the full
solve over recorded trajectories.

numpy only (the monitor's per-step path).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["DominantEigResult", "DominantEig", "exterior_indices"]


class DominantEigResult(NamedTuple):
    """What the monitor reads from the spectrum of M = I + A_t at one step."""

    eigenvalues: np.ndarray
    """The converged exterior eigenvalues (all h of them after a full solve), descending modulus."""
    spectral_radius: float
    """rho(M) = max |lambda|."""
    spectral_radius_a: float
    """rho(A) = max |lambda - 1|."""
    max_imag: float
    """max |Im lambda|."""
    bound: float
    """Largest backward error ||M y - theta y|| of the three Ritz pairs above (0.0 after a full solve)."""
    iterations: int
    """Rayleigh-Ritz sweeps this step (0: a full solve)."""
    full: bool
    """Whether this step was a full dgeev."""


def exterior_indices(theta: np.ndarray) -> np.ndarray:
    """Return the indices giving max |theta|, max |theta - 1| and max |Im theta| (and their conjugates)."""
    picks = {int(np.argmax(np.abs(theta))), int(np.argmax(np.abs(theta - 1.0))), int(np.argmax(np.abs(theta.imag)))}
    for i in list(picks):  # the conjugate partner spans the same real subspace
        if theta[i].imag != 0.0:
            j = int(np.argmin(np.abs(theta - np.conj(theta[i]))))
            picks.add(j)
    return np.array(sorted(picks))


def _orth(X: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """Orthonormal basis of the range of X (SVD; directions below rtol times the largest dropped).

    Not a QR with its small diagonal entries dropped: without pivoting, a dependent column in the middle
    leaves weight of the later columns on the dropped vector, and the basis would miss them.
    """
    if X.shape[1] == 0:
        return X
    u, sv, _ = np.linalg.svd(X, full_matrices=False)
    return u[:, sv > rtol * sv[0]] if sv[0] > 0 else u[:, :0]


class DominantEig:
    """Track the exterior eigenvalues of a slowly changing h x h matrix M (one call per observation).

    Parameters
    ----------
    n : int
        Matrix size h.
    keep : int
        Wanted Ritz vectors kept between calls besides the three exterior pairs (the next-largest
        moduli: a candidate that overtakes the current maximum is already in the basis).
    tol : float
        Residual tolerance, relative to max(1, |theta|), for every reported pair.
    max_iter : int
        Rayleigh-Ritz sweeps before the step falls back to the full solve.
    max_basis : int
        Basis width at which the expansion restarts from the wanted Ritz vectors.
    full_every : int
        Every this many calls is a full solve (0: only the first and the fall-backs).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> M = np.eye(64) + 0.05 * rng.normal(size=(64, 64))
    >>> d = DominantEig(64)
    >>> r0 = d(M)                      # first call: full solve
    >>> r1 = d(M + 1e-6 * rng.normal(size=(64, 64)))
    >>> r0.full, r1.full, r1.bound < 1e-9
    (True, False, True)

    """

    def __init__(self, n: int, keep: int = 6, tol: float = 1e-11, max_iter: int = 4, max_basis: int = 40,
                 full_every: int = 0):
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n must be a positive int, got {n!r}")
        for name, v, lo in (("keep", keep, 0), ("max_iter", max_iter, 1), ("max_basis", max_basis, 2),
                            ("full_every", full_every, 0)):
            if not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
        if not (tol > 0.0):
            raise ValueError(f"tol must be > 0, got {tol!r}")
        self.n, self.keep, self.tol, self.max_iter = n, keep, float(tol), max_iter
        self.max_basis, self.full_every = min(max_basis, n), full_every
        self.basis: np.ndarray | None = None
        self.ref = None
        self.calls = 0
        self.counts = {"full": 0, "fallback": 0, "tracked": 0, "sweeps": 0}

    def reset(self) -> None:
        """Forget the warm start (the next call is a full solve)."""
        self.basis = None

    # --- one step -----------------------------------------------------------------------------
    def __call__(self, M: np.ndarray) -> DominantEigResult:
        M = np.asarray(M, dtype=np.float64)
        if M.shape != (self.n, self.n):
            raise ValueError(f"M must be ({self.n}, {self.n}), got {M.shape}")
        self.calls += 1
        due = self.full_every and (self.calls - 1) % self.full_every == 0
        if self.basis is None or due or self.n <= 3 * self.keep:
            return self._full(M)
        res = self._track(M)
        if res is None:
            self.counts["fallback"] += 1
            return self._full(M)
        self.counts["tracked"] += 1
        return res

    def _full(self, M: np.ndarray) -> DominantEigResult:
        lam, vec = np.linalg.eig(M)
        order = np.argsort(-np.abs(lam), kind="stable")
        lam, vec = lam[order], vec[:, order]
        want = np.union1d(exterior_indices(lam), np.arange(min(self.keep, lam.size)))
        self.basis = _orth(np.concatenate([vec[:, want].real, vec[:, want].imag], axis=1))
        try:  # the preconditioner (M_ref - theta I)^-1 = V diag(1 / (lam - theta)) V^-1 of the tracked steps
            self.ref = (lam, vec, np.linalg.inv(vec))
        except np.linalg.LinAlgError:  # defective to working precision: track without a preconditioner
            self.ref = None
        self.counts["full"] += 1
        return DominantEigResult(lam, float(np.abs(lam[0])), float(np.abs(lam - 1.0).max()),
                                 float(np.abs(lam.imag).max()), 0.0, 0, True)

    def _track(self, M: np.ndarray) -> DominantEigResult | None:
        B = self.basis
        for it in range(1, self.max_iter + 1):
            MB = M @ B
            theta, W = np.linalg.eig(B.T @ MB)
            by_mod = np.argsort(-np.abs(theta), kind="stable")
            ext = exterior_indices(theta)
            want = np.union1d(ext, by_mod[:self.keep])
            Y = B @ W[:, want]
            norms = np.linalg.norm(Y, axis=0)
            R = (MB @ W[:, want] - Y * theta[want]) / norms
            res = np.linalg.norm(R, axis=0)
            scale = np.maximum(1.0, np.abs(theta[want]))
            done = res <= self.tol * scale
            is_ext = np.isin(want, ext)
            if done[is_ext].all():
                self.counts["sweeps"] += it
                Yw = Y / norms
                self.basis = _orth(np.concatenate([Yw.real, Yw.imag], axis=1))
                t = theta[want][done]
                t = t[np.argsort(-np.abs(t), kind="stable")]
                i_rho = int(np.argmax(np.abs(theta)))
                i_a = int(np.argmax(np.abs(theta - 1.0)))
                i_im = int(np.argmax(np.abs(theta.imag)))
                bound = max(float(res[want == i][0]) for i in {i_rho, i_a, i_im})
                return DominantEigResult(t, float(np.abs(theta[i_rho])), float(np.abs(theta[i_a] - 1.0)),
                                         float(np.abs(theta[i_im].imag)), bound, it, False)
            new = self._correction(theta[want][~done], (Y / norms)[:, ~done], R[:, ~done])
            if B.shape[1] + 2 * new.shape[1] > self.max_basis:  # restart from the wanted Ritz vectors
                Yw = Y / norms
                B = _orth(np.concatenate([Yw.real, Yw.imag], axis=1))
            X = np.concatenate([new.real, new.imag], axis=1)
            X -= B @ (B.T @ X)  # twice: classical Gram-Schmidt loses orthogonality once
            X -= B @ (B.T @ X)
            B = np.concatenate([B, _orth(X)], axis=1)
        self.counts["sweeps"] += self.max_iter
        return None

    def _correction(self, theta: np.ndarray, Y: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Davidson corrections t = P r - eps P y (Olsen), P = (M_ref - theta I)^-1 from the last full solve.

        The reference's eigenvectors make P cost two matrix-vector products; near M_ref it is close to the
        exact inverse, so the step is close to Newton's (Olsen's eps keeps t from collapsing onto y).
        Without a reference the correction is the residual itself (a Krylov step).
        """
        if self.ref is None:
            return R
        lam, V, Vinv = self.ref
        d = lam[:, None] - theta[None, :]
        d = np.where(np.abs(d) < 1e-14, 1e-14, d)
        Pr = V @ ((Vinv @ R) / d)
        Py = V @ ((Vinv @ Y) / d)
        eps = np.sum(Y.conj() * Pr, axis=0) / np.sum(Y.conj() * Py, axis=0)
        return Pr - Py * eps
