# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One harm family's episodes in a Box2D env (LunarLander, BipedalWalker), one episode at a time.

The loop the two families modules share (``harm_scenarios_lunarlander``, ``harm_scenarios_bipedalwalker``):
reset the env with the episode's seed, run the model's fast path on what it sees until the env terminates
or truncates, and record per step the observation as seen, the executed actions, the true angle and rate.
What a family changes is a ``Change`` (one per episode): the plant before a step (``before_step``), the
observation (``observe``: the shared freeze and sensor-noise artefacts), the executed action (``act``).

Bookkeeping (``ew_scenarios.Episodes``): ``t_fail`` the first step whose state has failed (the step after the
env's failing termination, which ``failed(env, obs)`` tells from a success), at or after the onset (nominal:
anywhere); a failure before the onset excludes the episode (window_start -1); a failing termination on the
very last step is not counted (no step sees it); ``window_end`` one past the last step of operation (the
step after any termination, else T); the state is frozen after a termination.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from salsa_ros.tools import ew_scenarios as S


class Change:
    """What a family changes in one episode from ``onset`` on (this base: the observation artefacts only).

    ``fault`` 'freeze': the observation refreshed at ``period - held`` of every ``period`` steps; 'noise':
    N(0, std^2) on the components ``noised`` (from ``noise``, (T, len(noised)) standard normals).
    """

    def __init__(self, fault: str, onset: int, held: int = 0, period: int = 1, noised=(), noise=None,
                 std: float = 0.0):
        self.fault, self.onset = fault, int(onset)
        self.held, self.period = int(held), int(period)
        self.noised, self.noise, self.std = np.asarray(noised, dtype=np.int64), noise, float(std)
        self._held_obs = None

    def active(self, t: int) -> bool:
        return self.fault != "none" and t >= self.onset

    def before_step(self, t: int, env) -> None:
        """Change the plant (``env`` unwrapped) before s_t is observed."""

    def observe(self, t: int, seen: np.ndarray) -> np.ndarray:
        if self.fault == "noise" and self.active(t):
            seen[self.noised] += self.noise[t] * self.std
        if self.fault == "freeze":
            since = t - self.onset
            if self._held_obs is None or not self.active(t) or since % self.period < self.period - self.held:
                self._held_obs = seen
            seen = self._held_obs.copy()
        return seen

    def act(self, t: int, a: np.ndarray) -> np.ndarray:
        return a

    def close(self) -> None:
        """Undo what outlives the episode (the env is reused)."""


def simulate(name: str, env_id: str, model, seeds, n_steps: int, change_for: Callable, failed: Callable,
             dims: tuple, angle: tuple) -> S.Episodes:
    """Run the episodes of ``seeds`` with ``change_for(seed) -> Change`` (see the module docstring).

    ``dims`` (obs_dim, action_dim) the model must have; ``angle`` the observation indices of the true angle
    and angular rate recorded as ``theta``/``thdot``; ``failed(env, obs)`` whether a termination is a failure.
    """
    from salsa_ros.tools.envs import make_env
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), int(n_steps)
    fast = model.fast
    n, m = dims
    if fast.n != n or fast.m != m:
        raise ValueError(f"a {env_id} model must have obs_dim {n} and action_dim {m}, got {fast.n}, {fast.m}")
    env = make_env(env_id)
    plant = env.unwrapped
    obs, prev_a, act = np.zeros((N, T, n)), np.zeros((N, T, m)), np.zeros((N, T, m))
    theta, thdot = np.zeros((N, T)), np.zeros((N, T))
    t_onset, t_fail, param, t_end = np.full(N, -1), np.full(N, -1), np.full(N, np.nan), np.full(N, T)
    try:
        for i, s in enumerate(seeds):
            ch = change_for(int(s), plant)
            t_onset[i] = ch.onset if ch.fault != "none" else -1
            param[i] = getattr(ch, "param", np.nan)
            try:
                o, _ = env.reset(seed=int(s))
                prev = np.asarray(model.reset_action, dtype=np.float64).copy()
                for t in range(T):
                    ch.before_step(t, plant)
                    true = np.asarray(o, dtype=np.float64)
                    seen = ch.observe(t, true.copy())
                    a = ch.act(t, np.clip(fast.step(seen, prev).action, fast.low, fast.high).copy())
                    obs[i, t], prev_a[i, t], act[i, t] = seen, prev, a
                    theta[i, t], thdot[i, t] = true[angle[0]], true[angle[1]]
                    o, _, term, trunc, _ = env.step(a.astype(np.float32))
                    prev = a
                    if term or trunc:
                        t_end[i] = t + 1
                        if term and failed(plant, o) and t + 1 < T:
                            counted = ch.fault == "none" or t + 1 >= ch.onset
                            t_fail[i] = t + 1 if counted else T + t + 1  # T + t: before the change (excluded)
                        if t + 1 < T:  # frozen after the termination: never operation, never scored
                            obs[i, t + 1:], prev_a[i, t + 1:], act[i, t + 1:] = seen, a, a
                            theta[i, t + 1:], thdot[i, t + 1:] = float(o[angle[0]]), float(o[angle[1]])
                        break
            finally:
                ch.close()
    finally:
        env.close()
    ep = S.cartpole_episodes(name, seeds, obs, prev_a, act, theta, thdot, np.zeros(N, int), t_onset, t_fail, param)
    return ep._replace(window_end=t_end)


def operation_mask(ep: S.Episodes) -> np.ndarray:
    """(N, T) the steps of operation: before the env's termination (a landing, a failure) or its time limit."""
    return np.arange(ep.obs.shape[1])[None, :] < ep.window_end[:, None]
