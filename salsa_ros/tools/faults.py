# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Fault injection for the sim node (pure Python, no ROS).

A ``FaultSchedule`` says what goes wrong and when, in steps within an episode
(step 0 is the first action after reset), so lockstep runs are reproducible:

* ``zero_action``: [start, end) intervals where the executed action is zero (control loss);
* ``param_changes``: physical parameters set at a step (e.g. gravity ``g``, mass ``m``);
* ``action_gain`` / ``action_bias``: executed action = gain * a + bias (per dimension or scalar);
* ``obs_noise_std``: Gaussian noise added to the published observation;
* ``obs_hold``: (held, period, start): from step ``start`` on, in each period of ``period`` steps the
  observation is refreshed at the first ``period - held`` steps and held at the other ``held`` (the last
  published observation repeated bit for bit, its noise included: a frozen sensor, as harm_scenarios'
  freeze families);
* ``episodes``: which episode indices the faults apply to (empty: all).

``FaultInjector`` applies a schedule during a run. Its noise generator is
seeded from (seed, episode), so equal seeds give equal noise.

String forms (what the sim's parameters take)::

    zero_action   = "120:160, 300:310"       # [start, end) step intervals
    param_changes = "g=15.0@100, m=1.5@150"  # name=value@step
    obs_hold      = "4/5@100"                # HELD/PERIOD@STEP; "" for none
    episodes      = "1, 3"                   # or "" for every episode
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np


@dataclass
class FaultSchedule:
    """What goes wrong and when (steps within an episode)."""

    zero_action: list = field(default_factory=list)
    """[(start, end), ...]: the executed action is zero for start <= step < end."""
    param_changes: list = field(default_factory=list)
    """[(step, {name: value}), ...]: set physical parameters when that step is taken."""
    action_gain: list = field(default_factory=lambda: [1.0])
    """Executed action = gain * a + bias; one value, or one per action dimension."""
    action_bias: list = field(default_factory=lambda: [0.0])
    """See action_gain."""
    obs_noise_std: float = 0.0
    """Standard deviation of Gaussian noise added to each published observation."""
    episodes: list = field(default_factory=list)
    """Episode indices the faults apply to; empty for every episode."""
    obs_hold: tuple | None = None
    """(held, period, start) or None: from step start, the reading is fresh iff (step - start) % period <
    period - held, else the last published one repeated."""

    def __post_init__(self):
        self.zero_action = [(int(a), int(b)) for a, b in self.zero_action]
        self.param_changes = [(int(s), {str(k): float(v) for k, v in p.items()}) for s, p in self.param_changes]
        self.action_gain = [float(x) for x in np.atleast_1d(self.action_gain)]
        self.action_bias = [float(x) for x in np.atleast_1d(self.action_bias)]
        self.obs_noise_std = float(self.obs_noise_std)
        if self.obs_hold is not None:
            self.obs_hold = tuple(int(x) for x in self.obs_hold)
        self.episodes = [int(e) for e in self.episodes]
        self.validate()

    def validate(self) -> None:
        for a, b in self.zero_action:
            if a < 0 or b <= a:
                raise ValueError(f"zero_action interval ({a}, {b}) must have 0 <= start < end")
        for s, p in self.param_changes:
            if s < 0:
                raise ValueError(f"param_changes step must be >= 0, got {s}")
            for k, v in p.items():
                if not math.isfinite(v):
                    raise ValueError(f"param_changes value for {k!r} must be finite, got {v}")
        for name in ("action_gain", "action_bias"):
            v = getattr(self, name)
            if not v or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be one or more finite numbers, got {v!r}")
        if not (math.isfinite(self.obs_noise_std) and self.obs_noise_std >= 0):
            raise ValueError(f"obs_noise_std must be finite and >= 0, got {self.obs_noise_std}")
        if self.obs_hold is not None:
            if len(self.obs_hold) != 3:
                raise ValueError(f"obs_hold must be (held, period, start), got {self.obs_hold!r}")
            held, period, start = self.obs_hold
            if not 0 <= held < period:
                raise ValueError(f"obs_hold needs 0 <= held < period (one fresh reading per period), got "
                                 f"{held}/{period}")
            if start < 0:
                raise ValueError(f"obs_hold start step must be >= 0, got {start}")
        if any(e < 0 for e in self.episodes):
            raise ValueError(f"episodes must be >= 0, got {self.episodes}")

    @property
    def empty(self) -> bool:
        """Return True when the schedule changes nothing."""
        return (not self.zero_action and not self.param_changes and self.obs_noise_std == 0.0
                and (self.obs_hold is None or self.obs_hold[0] == 0)
                and all(g == 1.0 for g in self.action_gain) and all(b == 0.0 for b in self.action_bias))

    def applies_to(self, episode: int) -> bool:
        return not self.episodes or int(episode) in self.episodes

    def zero_at(self, step: int) -> bool:
        return any(a <= step < b for a, b in self.zero_action)

    def changes_at(self, step: int) -> dict:
        """Parameters to set when ``step`` is taken (later entries win)."""
        out: dict = {}
        for s, p in self.param_changes:
            if s == step:
                out.update(p)
        return out

    def held_at(self, step: int) -> bool:
        """Whether the reading at ``step`` is held (the last published one repeated) rather than fresh."""
        if self.obs_hold is None or step < self.obs_hold[2]:
            return False
        held, period, start = self.obs_hold
        return (step - start) % period >= period - held

    def describe(self) -> str:
        if self.empty:
            return "no faults"
        parts = []
        if self.zero_action:
            parts.append("zero action " + ", ".join(f"[{a},{b})" for a, b in self.zero_action))
        if self.param_changes:
            parts.append("params " + ", ".join(f"{k}={v:g}@{s}" for s, p in self.param_changes for k, v in p.items()))
        if any(g != 1.0 for g in self.action_gain) or any(b != 0.0 for b in self.action_bias):
            parts.append(f"action gain {self.action_gain} bias {self.action_bias}")
        if self.obs_noise_std:
            parts.append(f"obs noise std {self.obs_noise_std:g}")
        if self.obs_hold is not None and self.obs_hold[0]:
            held, period, start = self.obs_hold
            parts.append(f"obs held {held} of every {period} steps from step {start}")
        where = "every episode" if not self.episodes else "episodes " + ",".join(map(str, self.episodes))
        return "; ".join(parts) + f" ({where})"

    # --- string forms --------------------------------------------------------------------------------
    @classmethod
    def from_strings(cls, zero_action: str = "", param_changes: str = "",
                     action_gain: Sequence[float] | float = (1.0,), action_bias: Sequence[float] | float = (0.0,),
                     obs_noise_std: float = 0.0, episodes: str | Sequence[int] = "",
                     obs_hold: str = "") -> "FaultSchedule":
        """Build a schedule from the sim's parameter values (see the module docstring)."""
        if isinstance(episodes, str):
            episodes = parse_int_list(episodes, "episodes")
        return cls(parse_intervals(zero_action), parse_param_changes(param_changes),
                   list(np.atleast_1d(action_gain)), list(np.atleast_1d(action_bias)),
                   obs_noise_std, list(episodes), parse_obs_hold(obs_hold))


def _items(text: str) -> list[str]:
    if not isinstance(text, str):
        raise ValueError(f"expected a string, got {text!r}")
    return [t.strip() for t in text.replace(";", ",").split(",") if t.strip()]


def parse_intervals(text: str) -> list[tuple[int, int]]:
    """Parse "120:160, 300:310" -> [(120, 160), (300, 310)] ([start, end) steps)."""
    out = []
    for item in _items(text):
        try:
            a, b = item.split(":")
            out.append((int(a), int(b)))
        except ValueError:
            raise ValueError(f"zero_action item {item!r} must be START:END (integer steps)") from None
    return out


def parse_param_changes(text: str) -> list[tuple[int, dict]]:
    """Parse "g=15.0@100, m=1.5@150" -> [(100, {'g': 15.0}), (150, {'m': 1.5})]."""
    out = []
    for item in _items(text):
        try:
            kv, step = item.split("@")
            k, v = kv.split("=")
            k = k.strip()
            if not k.isidentifier():
                raise ValueError
            out.append((int(step), {k: float(v)}))
        except ValueError:
            raise ValueError(f"param_changes item {item!r} must be NAME=VALUE@STEP") from None
    return out


def parse_obs_hold(text: str) -> tuple[int, int, int] | None:
    """Parse "4/5@100" -> (4, 5, 100) (held HELD of every PERIOD steps from STEP); "" -> None."""
    if not isinstance(text, str):
        raise ValueError(f"obs_hold must be a string HELD/PERIOD@STEP, got {text!r}")
    if not text.strip():
        return None
    try:
        rate, step = text.split("@")
        held, period = rate.split("/")
        return int(held), int(period), int(step)
    except ValueError:
        raise ValueError(f"obs_hold {text!r} must be HELD/PERIOD@STEP (integers, e.g. 4/5@100)") from None


def parse_int_list(text: str, name: str = "list") -> list[int]:
    try:
        return [int(t) for t in _items(text)]
    except ValueError:
        raise ValueError(f"{name} must be comma-separated integers, got {text!r}") from None


class FaultInjector:
    """Applies a FaultSchedule to actions, observations and parameters during a run.

    Call ``start_episode(episode)`` after each reset; then, for each step,
    ``action(a, step)`` for the executed action, ``changes(step)`` for the
    parameters to set before stepping, and ``observation(obs, step)`` for what is
    published.
    """

    def __init__(self, schedule: FaultSchedule | None = None, seed: int = 0):
        self.schedule = schedule or FaultSchedule()
        self.seed = int(seed)
        self.episode = 0
        self._rng = np.random.default_rng([self.seed, 0])
        self._last = None  # the last observation published this episode (what a held reading repeats)

    def start_episode(self, episode: int) -> None:
        self.episode = int(episode)
        self._rng = np.random.default_rng([self.seed, self.episode])
        self._last = None

    @property
    def active(self) -> bool:
        return self.schedule.applies_to(self.episode)

    def action(self, action, step: int) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if not self.active:
            return a
        s = self.schedule
        if s.zero_at(step):
            return np.zeros_like(a)
        if len(s.action_gain) not in (1, a.size) or len(s.action_bias) not in (1, a.size):
            raise ValueError(f"action_gain/action_bias need 1 or {a.size} values, got "
                             f"{len(s.action_gain)} and {len(s.action_bias)}")
        return np.asarray(s.action_gain) * a + np.asarray(s.action_bias)

    def zeroed(self, step: int) -> bool:
        return self.active and self.schedule.zero_at(step)

    def changes(self, step: int) -> dict:
        return self.schedule.changes_at(step) if self.active else {}

    def observation(self, obs, step: int) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        if not self.active:
            return o
        s = self.schedule
        if s.obs_noise_std != 0.0:  # drawn at held steps too: the fresh readings are those of the run without holds
            o = o + self._rng.normal(0.0, s.obs_noise_std, size=o.shape)
        if s.held_at(step) and self._last is not None and self._last.shape == o.shape:
            o = self._last  # after the noise: a held reading is exactly what was published before
        self._last = o.copy()
        return o.copy()
