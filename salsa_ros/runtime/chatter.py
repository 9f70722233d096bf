# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Command chatter: the share of sign reversals of the action change Δa_t = a_t − a_{t−1} over a window.

A policy that holds an equilibrium by alternating its command every step (the paper's Case 1 with a
comb in the action panel) reverses the sign of Δa at every step: share 1. A smooth command reverses
it rarely (a swing-up's bang-bang changes direction once per swing); a random walk of Δa gives
about 0.5. Changes with |Δa| at or below ``deadband`` (env units, per dimension) count as no change,
so a converged policy's rounding-level jitter is not chatter. With several action dimensions the
figure is the largest share over the dimensions.

``window`` W is the number of reversal opportunities: consecutive pairs (Δa_{t−1}, Δa_t), so W + 2
actions. O(m) per step, in plain floats.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["sign_reversal_share", "ChatterWindow", "DEFAULT_WINDOW", "DEFAULT_DEADBAND"]

DEFAULT_WINDOW = 40
DEFAULT_DEADBAND = 0.1
"""Default deadband as a share of the action half-range (high − low) / 2 (the monitor converts it)."""


def _signs(da: np.ndarray, deadband) -> np.ndarray:
    return np.where(np.abs(da) > deadband, np.sign(da), 0.0)


def sign_reversal_share(actions, deadband=0.0) -> np.ndarray:
    """Share of sign reversals of Δa over a whole window; batched over leading dims.

    Parameters
    ----------
    actions : array (..., W + 2, m)
        Consecutive executed actions a_{t−W−1} .. a_t.
    deadband : float or array (m,)
        |Δa| at or below it is no change (env units).

    Returns
    -------
    array (...,): the largest share over the m dimensions, in [0, 1].

    """
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2] < 3:
        raise ValueError(f"actions must have shape (..., W + 2 >= 3, m), got {a.shape}")
    s = _signs(np.diff(a, axis=-2), deadband)
    rev = (s[..., 1:, :] * s[..., :-1, :]) < 0
    return rev.mean(axis=-2).max(axis=-1)


class ChatterWindow:
    """The same share, one executed action at a time (the monitor's per-step path).

    ``push(a)`` returns the share over the last ``window`` reversal opportunities, NaN until there
    have been that many since the last ``reset`` (an episode start).
    """

    def __init__(self, action_dim: int, window: int = DEFAULT_WINDOW, deadband=0.0):
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"chatter_window must be an int >= 1, got {window!r}")
        db = np.broadcast_to(np.asarray(deadband, dtype=np.float64), (int(action_dim),)).copy()
        if not np.all(np.isfinite(db)) or np.any(db < 0):
            raise ValueError(f"chatter deadband must be finite and >= 0, got {deadband!r}")
        self.window, self.deadband, self.m = int(window), db, int(action_dim)
        self._db = db.tolist()
        self.reset()

    def reset(self) -> None:
        self._last = None
        self._last_sign = None
        self._ring = [[0] * self.m for _ in range(self.window)]
        self._count = [0] * self.m
        self._i = 0
        self._n = 0
        self.value = math.nan

    def push(self, action) -> float:
        # Plain floats: on an m-vector of a few numbers numpy's per-call overhead is most of the cost.
        a = np.asarray(action, dtype=np.float64).ravel().tolist()
        last, self._last = self._last, a
        if last is None:
            return self.value
        sign = [1 if d > e else (-1 if d < -e else 0) for d, e in zip((x - y for x, y in zip(a, last)), self._db)]
        prev_sign, self._last_sign = self._last_sign, sign
        if prev_sign is None:
            return self.value
        old, count = self._ring[self._i], self._count
        new = [1 if p * q < 0 else 0 for p, q in zip(sign, prev_sign)]
        for j in range(self.m):
            count[j] += new[j] - old[j]
        self._ring[self._i] = new
        self._i = (self._i + 1) % self.window
        if self._n < self.window:
            self._n += 1
        if self._n == self.window:
            self.value = max(count) / self.window
        return self.value
