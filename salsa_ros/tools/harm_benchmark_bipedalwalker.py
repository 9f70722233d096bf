# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark harm-bipedalwalker``: the harm-aware benchmark on BipedalWalker (issue 27 item 1).

The shared run of ``salsa_ros.tools.harm_benchmark_terminating`` on the families of
``salsa_ros.tools.harm_scenarios_bipedalwalker`` (fixed and committed before any detector ran on them) with
the shipped model bipedalwalker_h6.npz on its own env, BipedalWalker-v3; the failure is the env's failing
termination (the hull on the ground, x < 0); reaching the end of the terrain ends operation without failing.
Seeds: calibration ``SEED_CAL + [0, n_cal)``, family i ``SEED_TEST + 10000 i + [0, n)``, disjoint from the
other harm benchmarks'. The state novelty is a Mahalanobis distance on the 14 proprioceptive observation
components (hull, joints, contacts; not the lidar, which reads the terrain); the shipped alarm of
config/bipedalwalker.yaml (rho(I + A) above 1.14 for 3 steps) is scored at its threshold.

The danger forecast is off by default (``--forecast 0``) and was not scored in the committed run: one forecast
(H = 40, K = 8, the linear plant) measured 6.1 ms of thread CPU per observation, 30% of the 20 ms period, and
the run has about 0.75 million steps of operation (at the lander run's batched 0.6 ms per step, 7-8 min more
than the whole 7.3 min run); a 24-dimensional linear plant
(its lidar reads the terrain ahead, its contacts switch) would also need the closed-loop check the lander's
got (bench/harm_lunarlander_plant.py) before its alarms could mean anything. That did not fit this session.
With ``--forecast 1`` it runs with a plant linear in the state and the action and the safe set ``SAFE_SET``.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Optional, Sequence

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import harm_benchmark as HB
from salsa_ros.tools import harm_benchmark_cartpole as HBC
from salsa_ros.tools import harm_benchmark_terminating as HT
from salsa_ros.tools import harm_scenarios_bipedalwalker as HW

SEED_CAL = 8_000_000
SEED_TEST = 8_100_000
DEFAULT_MODEL = "salsa_ros/models/bipedalwalker_h6.npz"
SHIPPED_RHO = (1.14, 3)
"""config/bipedalwalker.yaml's alarm: rho(I + A) above 1.14 for 3 steps."""
SAFE_SET = "obs[0] in [-1, 1]"
"""The hull angle within 1 rad (57 deg): beyond it the hull meets the ground (the env's failure)."""
STATE_FEATURES = D.obs_features(14)


def fit_plant(S0, U0, S1, holdout, follows, cfg):
    """Fit a plant linear (``--degree``) in the state and the raw action, its member noise the held-out residual."""
    return F.fit_polynomial_plant(S0, U0, S1, HW.DT, cfg.degree, cfg.ridge, holdout=holdout, follows=follows,
                                  fit=cfg.plant_fit, process_noise=False,
                                  info={"fitted_on": f"{cfg.n_cal} nominal calibration episodes (BipedalWalker)"})


ENV = HT.TerminatingEnv("BipedalWalker", HW.FAMILIES, HW.simulate_family, HW.operation_mask, HW.DT, "",
                        STATE_FEATURES, SAFE_SET, fit_plant, SHIPPED_RHO, SEED_CAL, SEED_TEST)
CHANNEL = {**HBC.CHANNEL, "rho_persistence@shipped": "stability (config/bipedalwalker.yaml's alarm)",
           "state_novelty": "state (label-free, 14 proprioceptive components)"}


@dataclass
class BipedalWalkerHarmConfig(HB.HarmConfig):
    """Settings of one BipedalWalker harm-aware benchmark run (logged with the results)."""

    model: str = DEFAULT_MODEL
    n_cal: int = 100
    """Nominal calibration episodes (about 1070 steps, 21 s each)."""
    n_nominal_test: int = 100
    n_test: int = 40
    n_ceiling: int = 0
    degree: int = 1
    plant_fit: str = "ls"
    greybox: int = 0
    forecast: int = 0
    """Off by default: its cost does not fit (see the module docstring)."""
    out: str = "bench/results/harm_bipedalwalker"


def run(cfg: BipedalWalkerHarmConfig) -> dict:
    """Calibrate on nominal episodes, score every family's test episodes; the results as a JSON-able dict."""
    return HT.run(cfg, ENV)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark and write harm_benchmark.{json,md} under --out."""
    return HT.main(argv, "harm-bipedalwalker", __doc__, BipedalWalkerHarmConfig, ENV, HW.HARMFUL, HW.HARMLESS,
                   HBC.ROWS, CHANNEL)


if __name__ == "__main__":
    sys.exit(main())
