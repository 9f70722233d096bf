# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Local (one-step) stability of the latent update z' = (I + A_t) z.

The paper (Section 3.4) defines local stability by rho(I + A_t) < 1 but its
Algorithm 2 computes ``eigvals(A_t)``. We report both, always named:

* ``spectral_radius``   = rho(I + A_t), the propagator the equations define;
* ``spectral_radius_A`` = rho(A_t), what Algorithm 2 computes (and most likely
  what the paper's figures show).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Relative tolerance on |Im lambda| for calling a step oscillatory. LAPACK's
#: real eigensolver returns real eigenvalues of a real matrix with an exact zero
#: imaginary part; a complex pair closer than this to the real axis means a
#: rotation of less than about 1e-6 rad per step, i.e. a period of millions of
#: steps, which is not an oscillation anyone controls.
IMAG_TOL = 1e-6

REGIMES = ("stable", "oscillatory", "unstable")


def as_square_batch(A, name: str = "A") -> np.ndarray:
    """Validate a (..., n, n) finite array and return it as float or complex."""
    a = np.asarray(A)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"{name} must have shape (..., n, n), got {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
    if not np.issubdtype(a.dtype, np.complexfloating):
        a = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or Inf")
    return a


@dataclass(frozen=True)
class LocalStability:
    """Local stability of I + A_t, batched over the leading dimensions of A."""

    spectral_radius: np.ndarray
    """rho(I + A_t), shape (...)."""
    spectral_radius_A: np.ndarray
    """rho(A_t), shape (...): the paper's Algorithm 2 quantity."""
    eigenvalues: np.ndarray
    """Eigenvalues of I + A_t, complex, shape (..., n), sorted by descending modulus."""
    max_imag: np.ndarray
    """max_i |Im lambda_i(I + A_t)| (the same for A_t), shape (...)."""
    regime: np.ndarray | str
    """'stable', 'oscillatory' or 'unstable' per step (a str for a single matrix)."""

    def __getitem__(self, key):  # dict-style access, as the API promises "attributes or keys"
        return getattr(self, key)

    def keys(self):
        return ("spectral_radius", "spectral_radius_A", "eigenvalues", "max_imag", "regime")


def classify_regime(spectral_radius, max_imag, imag_tol: float = IMAG_TOL, rho_tol: float = 0.0):
    """Paper Section 3.4: rho > 1 unstable; else oscillatory if Im lambda != 0; else stable.

    ``Im lambda != 0`` is taken as ``max_imag > imag_tol * max(1, rho)``.
    ``rho_tol`` lets rho = 1 + rounding count as stable (default exact).
    """
    rho = np.asarray(spectral_radius, dtype=np.float64)
    im = np.asarray(max_imag, dtype=np.float64)
    out = np.where(rho > 1.0 + rho_tol, "unstable",
                   np.where(im > imag_tol * np.maximum(1.0, rho), "oscillatory", "stable"))
    return str(out) if out.ndim == 0 else out


def local_stability(A, imag_tol: float = IMAG_TOL) -> LocalStability:
    """Spectral radius, eigenvalues and regime of the one-step propagator I + A.

    Parameters
    ----------
    A : array_like, shape (..., n, n)
        The latent dynamics matrices A_t (not I + A_t).
    imag_tol : float
        Relative tolerance for a non-zero imaginary part (see ``IMAG_TOL``).

    Returns
    -------
    LocalStability

    Notes
    -----
    eig(I + A) = 1 + eig(A) exactly, so one eigendecomposition serves both
    radii and the imaginary parts are shared.

    Examples
    --------
    >>> import numpy as np
    >>> r = local_stability(np.array([[-0.5, 0.0], [0.0, -1.5]]))
    >>> float(r.spectral_radius), float(r.spectral_radius_A), r.regime
    (0.5, 1.5, 'stable')

    """
    a = as_square_batch(A)
    lam_a = np.linalg.eigvals(a)
    lam = lam_a + 1.0
    order = np.argsort(-np.abs(lam), axis=-1, kind="stable")
    lam = np.take_along_axis(lam, order, axis=-1)
    rho = np.abs(lam).max(axis=-1) if lam.shape[-1] else np.zeros(lam.shape[:-1])
    rho_a = np.abs(lam_a).max(axis=-1) if lam.shape[-1] else np.zeros(lam.shape[:-1])
    im = np.abs(lam.imag).max(axis=-1) if lam.shape[-1] else np.zeros(lam.shape[:-1])
    return LocalStability(rho, rho_a, lam, im, classify_regime(rho, im, imag_tol))


def spectral_radius(M) -> np.ndarray:
    """rho(M) of (..., n, n) matrices (no identity added)."""
    m = as_square_batch(M, "M")
    return np.abs(np.linalg.eigvals(m)).max(axis=-1)
