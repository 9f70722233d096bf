# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Risk flag logic: a threshold, N consecutive steps to raise, hysteresis to clear.

Pure Python, no ROS, so the monitor node and the offline benchmark run the
same code. A score (by default rho(I + A_t)) above ``raise_threshold`` for
``raise_steps`` consecutive steps raises the flag; it clears only after the
score stays below ``clear_threshold`` (<= raise_threshold) for ``clear_steps``
consecutive steps. The gap between the two thresholds and the two windows keep
the flag from chattering when the score hovers near the threshold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: risk_level values published in the report
RISK_OK, RISK_WARN, RISK_ALARM = 0, 1, 2


@dataclass
class RiskConfig:
    raise_threshold: float = 1.0
    """Score above which a step counts towards raising the flag."""
    clear_threshold: float = 1.0
    """Score below which a step counts towards clearing it (<= raise_threshold)."""
    raise_steps: int = 3
    """Consecutive steps above raise_threshold needed to raise."""
    clear_steps: int = 5
    """Consecutive steps below clear_threshold needed to clear."""

    def validate(self) -> None:
        for name in ("raise_threshold", "clear_threshold"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if self.clear_threshold > self.raise_threshold:
            raise ValueError(f"clear_threshold ({self.clear_threshold}) must be <= raise_threshold "
                             f"({self.raise_threshold})")
        for name in ("raise_steps", "clear_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")


class RiskFlag:
    """Stateful persistence/hysteresis flag over a stream of scores."""

    def __init__(self, config: RiskConfig | None = None):
        self.config = config or RiskConfig()
        self.config.validate()
        self.reset()

    def reset(self) -> None:
        self.at_risk = False
        self._above = 0
        self._below = 0
        self.raised_count = 0

    def reconfigure(self, config: RiskConfig) -> None:
        """Change thresholds at runtime; the current flag state is kept."""
        config.validate()
        self.config = config

    def update(self, score: float) -> bool:
        """Feed one score; returns the flag after it. NaN counts as neither above nor below."""
        c = self.config
        if math.isnan(score):
            return self.at_risk
        if score > c.raise_threshold:
            self._above += 1
        else:
            self._above = 0
        if score < c.clear_threshold:
            self._below += 1
        else:
            self._below = 0
        if not self.at_risk and self._above >= c.raise_steps:
            self.at_risk = True
            self.raised_count += 1
        elif self.at_risk and self._below >= c.clear_steps:
            self.at_risk = False
        return self.at_risk

    @property
    def level(self) -> int:
        """RISK_ALARM when raised, RISK_WARN while counting towards raising, else RISK_OK."""
        if self.at_risk:
            return RISK_ALARM
        return RISK_WARN if self._above > 0 else RISK_OK

    def run(self, scores) -> list[bool]:
        """Offline: the flag after each score of a sequence (from the current state)."""
        return [self.update(float(s)) for s in scores]
