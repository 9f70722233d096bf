# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Simulators as plant models for the danger forecast: the benchmark's ceiling.

A plant model for ``salsa_ros.runtime.forecast.Forecaster`` is anything with
``step(obs, action) -> next obs`` (batched over rows), ``noise_std`` (n,), ``dt``,
``obs_dim`` and ``action_dim``. ``PendulumSimPlant`` is the benchmark's own Pendulum
physics (``salsa_ros.tools.ew_scenarios.pendulum_step``) with its state set from the
observation (theta = atan2(sin, cos), theta_dot): with the nominal parameters it is the
best a plant model fitted on nominal data can hope to be. ``CartPoleSimPlant`` is the same for
CartPole (``ew_scenarios.cartpole_step``; its state is the observation).
"""
from __future__ import annotations

import numpy as np

from salsa_ros.tools import ew_scenarios as S


class PendulumSimPlant:
    """Pendulum-v1's physics as a plant model (observation cos, sin, theta_dot; action the torque)."""

    obs_dim, action_dim = 3, 1

    def __init__(self, g: float = 10.0, m: float = 1.0, noise_std=(0.0, 0.0, 0.0)):
        self.g, self.m = float(g), float(m)
        self.noise_std = np.asarray(noise_std, dtype=np.float64)
        self.dt = S.DT

    def step(self, obs, action) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        th = np.arctan2(obs[..., 1], obs[..., 0])
        th1, thd1 = S.pendulum_step(th, obs[..., 2], np.asarray(action, dtype=np.float64)[..., 0], g=self.g, m=self.m)
        return S.pendulum_obs(th1, thd1)


class CartPoleSimPlant:
    """CartPole-v1's physics as a plant model (observation x, x_dot, theta, theta_dot; action the force / 10 N)."""

    obs_dim, action_dim = 4, 1

    def __init__(self, masspole: float = 0.1, masscart: float = 1.0, length: float = 0.5, noise_std=(0.0,) * 4):
        self.masspole, self.masscart, self.length = float(masspole), float(masscart), float(length)
        self.noise_std = np.asarray(noise_std, dtype=np.float64)
        self.dt = S.CARTPOLE_DT

    def step(self, obs, action) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        force = 10.0 * np.clip(np.asarray(action, dtype=np.float64)[..., 0], -1.0, 1.0)
        flat = S.cartpole_step(obs.reshape(-1, 4), force.reshape(-1), masspole=self.masspole, masscart=self.masscart,
                               length=self.length)
        return flat.reshape(obs.shape)
