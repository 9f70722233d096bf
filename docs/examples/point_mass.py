# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""A 2-D point mass pushed to a target: the custom environment of docs/own_system.md.

Importing this module registers ``PointMass-v0`` with gymnasium, so every salsa_ros tool
takes it as ``point_mass:PointMass-v0`` (gymnasium's ``module:Id`` form) with this folder
in the working directory or on PYTHONPATH.

State: position p and velocity v in the plane; the target is the origin. The observation is
(p_x, p_y, v_x, v_y), the action a force in [-1, 1]^2. With mass m, damping c and a constant
wind force w, one step of length dt = 0.1 s is semi-implicit Euler:

    v' = v + (a + w - c v) / m * dt,    p' = p + v' dt

Reward: -|p'| - 0.05 |a|^2. An episode starts at rest at a uniform point of [-1, 1]^2, ends
(terminated) when |p| > 2 (the mass has left the working area: the failure) and is truncated
after 100 steps (10 s).
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PointMass(gym.Env):
    """The point mass; ``set_params(mass=, damping=, wind_x=, wind_y=)`` changes the physics at once."""

    metadata = {"render_modes": []}
    dt = 0.1
    """Seconds per step (the sim node reads it and records it)."""

    def __init__(self, mass: float = 1.0, damping: float = 0.5, wind_x: float = 0.0, wind_y: float = 0.0):
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.set_params(mass=mass, damping=damping, wind_x=wind_x, wind_y=wind_y)
        self.state = np.zeros(4)

    def set_params(self, **params) -> dict:
        for name, value in params.items():
            if name not in ("mass", "damping", "wind_x", "wind_y"):
                raise ValueError(f"PointMass has no parameter {name!r}")
            v = float(value)
            if not math.isfinite(v) or (name == "mass" and v <= 0) or (name == "damping" and v < 0):
                raise ValueError(f"PointMass parameter {name!r} out of range: {value!r}")
            setattr(self, name, v)
        return {k: getattr(self, k) for k in ("mass", "damping", "wind_x", "wind_y")}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = np.r_[self.np_random.uniform(-1.0, 1.0, 2), 0.0, 0.0]
        return self.state.astype(np.float32), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        p, v = self.state[:2], self.state[2:]
        v = v + (a + np.array([self.wind_x, self.wind_y]) - self.damping * v) / self.mass * self.dt
        p = p + v * self.dt
        self.state = np.r_[p, v]
        dist = float(np.linalg.norm(p))
        reward = -dist - 0.05 * float(a @ a)
        return self.state.astype(np.float32), reward, dist > 2.0, False, {}


if "PointMass-v0" not in gym.registry:
    gym.register(id="PointMass-v0", entry_point=PointMass, max_episode_steps=100)
