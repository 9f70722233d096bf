# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark harm-lunarlander``: the harm-aware benchmark on LunarLander (issue 27 item 1).

The shared run of ``salsa_ros.tools.harm_benchmark_terminating`` (the Pendulum benchmark's scoring) on the
families of ``salsa_ros.tools.harm_scenarios_lunarlander`` (fixed and committed before any detector ran on
them) with the shipped model lunarlander_h3.npz on its own env, LunarLanderContinuous-v3; the failure is the
env's failing termination (the body touches the ground: its crash; |x| >= 1), a landing (the lander at
rest) ends operation without failing:

1. Seeds: nominal calibration episodes ``SEED_CAL + [0, n_cal)``; test episodes of family i
   ``SEED_TEST + 10000 i + [0, n)``, disjoint from each other and from the Pendulum (7.0M, 7.1M), CartPole
   (7.2M, 7.3M, recordings 7.4M) and early-warning benchmarks' seeds.
2. Calibration, label-free on the nominal calibration episodes' operation: the danger forecast's plant is a
   polynomial (degree ``--degree``, 1: linear; least squares: the observation has no sensor noise) fitted on their
   transitions with the engines' powers as its input (``EnginePowerPlant``: the env's documented actuator
   map with its dead zones, which a polynomial in the raw action cannot represent); its one-step residual
   on the held-out 20% is reported beside the raw-action fit's and the step changes' own spread. The safe
   set is ``SAFE_SET``, written from the physics and nominal margins before any detector ran. The shipped
   alarm of config/lunarlander.yaml (rho(I + A) above 1.30 for 3 steps) is scored at its threshold.
3. No simulator ceiling: the observation does not determine the Box2D state (the two leg bodies and their
   joints, the terrain away from the pad, the contacts), so the simulator cannot be set from it without
   rebuilding a world per member; ``n_ceiling`` is 0.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import harm_benchmark as HB
from salsa_ros.tools import harm_benchmark_cartpole as HBC
from salsa_ros.tools import harm_benchmark_terminating as HT
from salsa_ros.tools import harm_scenarios_lunarlander as HL
from salsa_ros.tools.envs import engine_power_batch

SEED_CAL = 7_800_000
SEED_TEST = 7_900_000
DEFAULT_MODEL = "salsa_ros/models/lunarlander_h3.npz"
SHIPPED_RHO = (1.30, 3)
"""config/lunarlander.yaml's alarm: rho(I + A) above 1.30 for 3 steps."""
SAFE_SET = "obs[0] in [-1, 1]; obs[4] in [-0.8, 0.8]; linear(0, 1, 0, 1, 0, 0, 0, 0) in [-0.4, inf]"
"""The lander's physical safe set, written before any detector ran: |x| <= 1 (the env's own out-of-screen
termination); |angle| <= 0.8 rad (46 deg: nominal flight stays within 0.50); and the landing speed: y + v_y
>= -0.4 in observation units, at the pad's height (y = 0) a descent slower than 0.4 (3 m/s; nominal
touchdowns are slower than 0.27, the crashes of the design runs hit at 0.5-1.0), each unit of height above
allowing one more unit of descent speed to brake (nominal operation never below -0.30)."""


class EnginePowerPlant:
    """A polynomial plant whose input is the engines' powers (``engine_power_batch``), not the raw action."""

    obs_dim, action_dim = 8, 2

    def __init__(self, base: F.PolynomialPlant):
        self.base, self.noise_std, self.dt, self.info = base, base.noise_std, base.dt, base.info

    def step(self, obs, action) -> np.ndarray:
        return self.base.step(obs, engine_power_batch(action))


def fit_plant(S0, U0, S1, holdout, follows, cfg) -> EnginePowerPlant:
    """Fit the engine-power plant on the calibration transitions; the raw-action fit's residual beside it."""
    info = {"fitted_on": f"{cfg.n_cal} nominal calibration episodes (LunarLander), input: the engines' powers"}
    # member noise: the held-out residual itself (process_noise False): with no sensor noise the errors-in-
    # variables correction has nothing to remove, and the model error's autocorrelation would inflate it
    kw = dict(holdout=holdout, follows=follows, fit=cfg.plant_fit, process_noise=False)
    base = F.fit_polynomial_plant(S0, engine_power_batch(U0), S1, HL.DT, cfg.degree, cfg.ridge, info=info, **kw)
    raw = F.fit_polynomial_plant(S0, U0, S1, HL.DT, cfg.degree, cfg.ridge, **kw)
    base.info["raw_action_residual_rms"] = raw.info["residual_rms"]
    base.info["step_change_std"] = [float(v) for v in (S1 - S0)[np.asarray(holdout, bool)].std(0)]
    return EnginePowerPlant(base)


ENV = HT.TerminatingEnv("LunarLander", HL.FAMILIES, HL.simulate_family, HL.operation_mask, HL.DT, "lander",
                        D.LANDER_STATE_FEATURES, SAFE_SET, fit_plant, SHIPPED_RHO, SEED_CAL, SEED_TEST)
CHANNEL = {**HBC.CHANNEL, "rho_persistence@shipped": "stability (config/lunarlander.yaml's alarm)",
           "danger": "danger forecast (fitted engine-power plant)",
           "danger@0.5": "danger forecast (fitted engine-power plant)"}


@dataclass
class LunarLanderHarmConfig(HB.HarmConfig):
    """Settings of one LunarLander harm-aware benchmark run (logged with the results): the Pendulum run's fields."""

    model: str = DEFAULT_MODEL
    n_cal: int = 60
    """Nominal calibration episodes (up to 1000 steps each, most land after 210-700)."""
    n_nominal_test: int = 60
    n_test: int = 30
    n_ceiling: int = 0
    """No simulator ceiling (see the module docstring)."""
    horizon: int = 40
    """Forecast horizon H, steps (0.8 s at 50 Hz)."""
    degree: int = 1
    """Linear in the state and the engines' powers: on nominal calibration-side episodes (seeds 555+, before any
    detector ran) degrees 2 and 3 diverge in closed loop (non-finite 20 steps ahead from 3-18% of the states,
    p > 0.5 on 16-45% of nominal steps), degree 1 does not (0%) and has the lowest one-step residual."""
    plant_fit: str = "ls"
    """Least squares: the observation has no sensor noise here (the iv fit is for noisy ones)."""
    greybox: int = 0
    """Not used: the shared run has no grey-box correction."""
    out: str = "bench/results/harm_lunarlander"


def run(cfg: LunarLanderHarmConfig) -> dict:
    """Calibrate on nominal episodes, score every family's test episodes; the results as a JSON-able dict."""
    return HT.run(cfg, ENV)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark and write harm_benchmark.{json,md} under --out."""
    return HT.main(argv, "harm-lunarlander", __doc__, LunarLanderHarmConfig, ENV, HL.HARMFUL, HL.HARMLESS,
                   HBC.ROWS, CHANNEL)


if __name__ == "__main__":
    sys.exit(main())
