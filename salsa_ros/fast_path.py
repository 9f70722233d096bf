"""Single-step evaluation with numpy only (no torch call per step).

The monitor evaluates A_t and its eigenvalues once per observation. A torch
forward pass of a tiny MLP costs far more in dispatch overhead than in
arithmetic, so the weights are exported to float64 numpy arrays once at load
time and the step is a few matmuls plus ``np.linalg.eigvals``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgeev
from torch import nn

from .model import SalsaNet


def _export_mlp(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
    layers = [m for m in seq if isinstance(m, nn.Linear)]
    # y = x W^T + b; keep W^T contiguous so x @ Wt is one BLAS call.
    return [(l.weight.detach().double().numpy().T.copy(), l.bias.detach().double().numpy().copy()) for l in layers]


def _mlp_forward(layers, x: np.ndarray) -> np.ndarray:
    last = len(layers) - 1
    for i, (wt, b) in enumerate(layers):
        x = x @ wt
        x += b
        if i < last:
            np.maximum(x, 0.0, out=x)
    return x


class FastStep(NamedTuple):
    action: np.ndarray
    A: np.ndarray
    z: np.ndarray
    z_next: np.ndarray
    raw_action_unit: np.ndarray


class FastSalsa:
    """numpy copy of a SalsaNet's networks (float64)."""

    def __init__(self, enc, dec, dyn, h, m, n, uses_prev, low, high, obs_offset, obs_scale):
        self.enc, self.dec, self.dyn = enc, dec, dyn
        self.h, self.m, self.n, self.uses_prev = h, m, n, uses_prev
        self.low, self.high = low, high
        self.obs_offset, self.inv_obs_scale = obs_offset, 1.0 / obs_scale
        self._eye = np.eye(h)

    @classmethod
    def from_net(cls, net: SalsaNet) -> "FastSalsa":
        c = net.config
        f = lambda t: t.detach().double().numpy().copy()
        return cls(_export_mlp(net.encoder), _export_mlp(net.decoder), _export_mlp(net.dynamics_net),
                   c.latent_dim, c.action_dim, c.obs_dim, c.dynamics_uses_prev_action,
                   f(net.action_low), f(net.action_high), f(net.obs_offset), f(net.obs_scale))

    def to_unit(self, a):
        return 2.0 * (a - self.low) / (self.high - self.low) - 1.0

    def from_unit(self, u):
        return self.low + (u + 1.0) * 0.5 * (self.high - self.low)

    def dynamics(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        """A_t = 2 tanh(N(s_t)) for one observation or a batch."""
        x = (np.asarray(obs, dtype=np.float64) - self.obs_offset) * self.inv_obs_scale
        if self.uses_prev:
            if prev_action is None:
                raise ValueError("this model's dynamics network needs prev_action")
            x = np.concatenate([x, self.to_unit(np.asarray(prev_action, dtype=np.float64))], axis=-1)
        out = _mlp_forward(self.dyn, x)
        return 2.0 * np.tanh(out).reshape(out.shape[:-1] + (self.h, self.h))

    def propagator(self, obs, prev_action=None) -> np.ndarray:
        """M_t = I + A_t."""
        return self._eye + self.dynamics(obs, prev_action)

    def encode(self, action) -> np.ndarray:
        return np.tanh(_mlp_forward(self.enc, self.to_unit(np.asarray(action, dtype=np.float64))))

    def step(self, obs, prev_action) -> FastStep:
        """One control step in environment units (single or batched)."""
        prev = np.asarray(prev_action, dtype=np.float64)
        A = self.dynamics(obs, prev)
        z = np.tanh(_mlp_forward(self.enc, self.to_unit(prev)))
        z_next = z + np.einsum("...ij,...j->...i", A, z)
        raw = _mlp_forward(self.dec, z_next)
        return FastStep(self.from_unit(np.clip(raw, -1.0, 1.0)), A, z, z_next, raw)

    def eig_step(self, obs, prev_action=None) -> tuple[np.ndarray, np.ndarray]:
        """(A_t, eigenvalues of I + A_t) for one observation: the monitor's hot path.

        Calls LAPACK's dgeev directly: np.linalg.eigvals spends about 7 us of
        its 10 us on a 3x3 matrix in argument checks and dispatch (measured
        here), which is a third of the per-step budget.
        """
        A = self.dynamics(obs, prev_action)
        if A.ndim != 2:
            return A, np.linalg.eigvals(self._eye + A)
        M = A + self._eye
        wr, wi, _, _, info = dgeev(M, compute_vl=0, compute_vr=0, overwrite_a=1)
        if info != 0:  # no convergence (never seen); let numpy raise its own clear error
            return A, np.linalg.eigvals(A + self._eye)
        return A, wr + 1j * wi
