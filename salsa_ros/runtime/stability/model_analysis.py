# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Stability quantities that need the model: sweep, action Jacobian, manifold gap."""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from salsa_ros.runtime.stability.local import local_stability


class SweepResult(NamedTuple):
    """Neighbourhood sweep of paper Algorithm 1 (ρ over a grid of states)."""

    grid: list
    """One 1-D array of coordinate values per swept dimension."""
    states: np.ndarray
    """The swept states, shape (n_1[, n_2], obs_dim)."""
    spectral_radius: np.ndarray
    """ρ(I + A) on the grid, shape (n_1[, n_2])."""
    spectral_radius_A: np.ndarray
    """ρ(A) on the grid (the paper's Algorithm 2 quantity)."""
    max_imag: np.ndarray
    """max |Im λ| on the grid."""
    dims: tuple


def sweep(model, obs, dims: int | Sequence[int], ranges, n: int | Sequence[int] = 51,
          prev_action=None, relative: bool = False) -> SweepResult:
    """Vary one or two state coordinates around ``obs`` and evaluate ρ on the grid.

    Parameters
    ----------
    model : SalsaModel
        The model whose dynamics network gives A at every grid state.
    obs : array_like, shape (obs_dim,)
        The observed state s_t the neighbourhood is centred on.
    dims : int or sequence of 1 or 2 ints
        State coordinates to vary.
    ranges : (lo, hi) or a sequence of one (lo, hi) per dim
        Grid bounds per dim; absolute values, or offsets from ``obs`` if ``relative``.
    n : int or sequence of ints
        Grid points per dim.
    prev_action : array_like, optional
        Used only if the model's dynamics network takes the previous action.
    relative : bool
        ``ranges`` are offsets from ``obs`` (True) or absolute values (False).

    Returns
    -------
    SweepResult, evaluated in one batched pass through the network and one
    batched eigendecomposition.

    """
    o = np.asarray(obs, dtype=np.float64)
    if o.shape != (model.obs_dim,):
        raise ValueError(f"obs must have shape ({model.obs_dim},), got {o.shape}")
    dims = (dims,) if np.isscalar(dims) else tuple(int(d) for d in dims)
    if not 1 <= len(dims) <= 2 or any(not 0 <= d < model.obs_dim for d in dims):
        raise ValueError(f"dims must be 1 or 2 indices in [0, {model.obs_dim}), got {dims}")
    rng = np.asarray(ranges, dtype=np.float64)
    if rng.shape == (2,):
        rng = np.tile(rng, (len(dims), 1))
    if rng.shape != (len(dims), 2) or not np.all(np.isfinite(rng)):
        raise ValueError(f"ranges must be (lo, hi) or {len(dims)} finite (lo, hi) pairs, got {ranges!r}")
    ns = (n,) * len(dims) if np.isscalar(n) else tuple(int(k) for k in n)
    if len(ns) != len(dims) or min(ns) < 1:
        raise ValueError(f"n must be a positive int or one per dim, got {n!r}")
    grid = [np.linspace(lo, hi, k) + (o[d] if relative else 0.0) for (lo, hi), k, d in zip(rng, ns, dims)]
    mesh = np.meshgrid(*grid, indexing="ij")
    states = np.broadcast_to(o, mesh[0].shape + (model.obs_dim,)).copy()
    for d, g in zip(dims, mesh):
        states[..., d] = g
    prev = None if prev_action is None else np.broadcast_to(np.asarray(prev_action, float),
                                                            mesh[0].shape + (model.action_dim,))
    r = local_stability(model.dynamics(states, prev))
    return SweepResult(grid, states, r.spectral_radius, r.spectral_radius_A, r.max_imag, dims)


class ActionJacobian(NamedTuple):
    jacobian: np.ndarray
    """J_t = ∂a_t/∂a_{t-1} in environment units, shape (..., m, m)."""
    spectral_radius: np.ndarray
    """ρ(J_t), shape (...)."""
    clipped: np.ndarray
    """Which action components were clipped (their rows of J are zero), (..., m)."""


def action_jacobian(model, obs, prev_action) -> ActionJacobian:
    """J_t = ∂a_t/∂a_{t-1} at fixed s_t: Dec'(z')·(I + A_t)·Enc'(a_{t-1}), rescaled to env units.

    Clipping: a clipped component of a_t does not move with a_{t-1}, so its row
    of J is zero (the derivative of clip at the bound, taken from inside the
    saturated side). If the dynamics network also sees a_{t-1}, its path
    through A_t is included (it is part of ∂a_t/∂a_{t-1}).

    ρ(J_t) is the basis-free counterpart of ρ(I + A_t): latent coordinates are
    fixed only up to a nonlinear change of variables, the action space is physical.
    Computed analytically by the kernel (salsa_ros.runtime.kernel); tests compare it with
    autograd through the torch model.
    """
    o, p = model._obs_prev(obs, prev_action)
    k = model.fast.evaluate(o, p, diagnostics=True)
    return ActionJacobian(k.jacobian, k.action_spectral_radius, np.abs(k.raw_action_unit) > 1.0)


def manifold_gap(model, obs, prev_action) -> np.ndarray:
    """||Enc(Dec(z')) − z'||: how far the latent update leaves the autoencoder's image.

    A large gap means the decoder is being used as a general nonlinearity on
    latents it never saw in pretraining, and ρ(I + A_t) stops describing how
    actions evolve (z' is not re-encoded to itself at the next step).
    """
    o, p = model._obs_prev(obs, prev_action)
    return model.fast.evaluate(o, p, diagnostics=True).manifold_gap
