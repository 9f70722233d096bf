# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark harm-cartpole``: the harm-aware benchmark on CartPole (issue 27 item 1).

The Pendulum benchmark's protocol (``salsa_ros.tools.harm_benchmark``, whose scoring this reuses) on the
families of ``salsa_ros.tools.harm_scenarios_cartpole`` (fixed and committed before any detector ran on
them), the failure being CartPole-v1's termination (|x| > 2.4 m or |theta| > 12 deg):

1. Seeds: nominal calibration episodes ``SEED_CAL + [0, n_cal)``; test episodes of family i
   ``SEED_TEST + 10000 i + [0, n)``, disjoint from each other, from the Pendulum benchmark's and from the
   early-warning benchmark's.
2. Calibration is label-free, on the nominal calibration episodes only, every step up to a termination:
   the danger forecast's plant (``fit_polynomial_plant``, degree 3, process noise by errors in variables)
   and its arm rule (``arm_steps_from_nominal``), the state novelty's mean and covariance, and every
   detector's threshold at 1 alarm onset per hour and at 5% of episodes. The shipped cartpole detector
   (config/cartpole.yaml before this benchmark: rho_persistence above 1.0685 for 2 steps) is also scored
   at its threshold, and the danger detector at its fixed level p > 0.5. With ``--calibration FILE`` (a
   salsa-calibrate file for the model) its detectors are also scored at the thresholds the file sets.
3. Test and attribution: as the Pendulum benchmark (``score_family``), with CartPole's dt = 0.02 s.
   Nominal false alarms are counted over every step of every nominal test episode up to its
   termination, per hour of that operation.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_benchmark as HB
from salsa_ros.tools import harm_benchmark_terminating as HT
from salsa_ros.tools import harm_scenarios_cartpole as HC

SEED_CAL = 7_200_000
SEED_TEST = 7_300_000
DEFAULT_MODEL = "salsa_ros/models/cartpole_h3.npz"
SHIPPED_RHO = (1.0685, 2)
"""config/cartpole.yaml's detector before this benchmark: rho(I + A) above 1.0685 for 2 steps."""
CHANNEL = {**HB.CHANNEL, "rho_persistence@shipped": "stability (the file's alarm before)",
           "obs_novelty": "state (label-free, s_t itself)",
           "obs_novelty@calibrated": "state (label-free, s_t itself), salsa-calibrate's file",
           "nominal_density@calibrated": "label-free combined, salsa-calibrate's file",
           "rho_persistence@calibrated": "stability, salsa-calibrate's file",
           "residual@calibrated": "mismatch, salsa-calibrate's file"}
ROWS = [("obs_novelty@calibrated", "fixed"), ("nominal_density@calibrated", "fixed"),
        ("rho_persistence@calibrated", "fixed"), ("residual@calibrated", "fixed"),
        ("rho_persistence@shipped", "fixed"), ("rho_persistence", "per_hour"), ("rho_persistence", "per_episode"),
        ("residual", "per_hour"), ("state_novelty", "per_hour"), ("state_novelty", "per_episode"),
        ("nominal_density", "per_hour"), ("nominal_density", "per_episode"), ("obs_novelty", "per_hour"),
        ("obs_novelty", "per_episode"), ("danger@0.5", "fixed"),
        ("danger", "per_hour"), ("danger", "per_episode"), ("danger|residual", "per_hour"),
        ("danger@0.5|residual", "fixed"), ("danger_sim@0.5", "fixed"), ("danger_sim", "per_hour")]


@dataclass
class CartPoleHarmConfig(HB.HarmConfig):
    """Settings of one CartPole harm-aware benchmark run (logged with the results): the Pendulum run's fields."""

    model: str = DEFAULT_MODEL
    n_cal: int = 100
    """Nominal calibration episodes (500 steps, 10 s each)."""
    n_nominal_test: int = 100
    n_test: int = 50
    n_ceiling: int = 20
    horizon: int = 40
    """Forecast horizon H, steps (0.8 s at 50 Hz)."""
    out: str = "bench/results/harm_cartpole"


def alive_mask(ep: S.Episodes) -> np.ndarray:
    """(N, T) steps before the episode's termination (the state is frozen after it); all steps if none."""
    T = ep.obs.shape[1]
    end = np.where(ep.t_fail >= 0, ep.t_fail, T)
    return np.arange(T)[None, :] < end[:, None]


def _fit_plant(S0, U0, S1, holdout, follows, cfg):
    return F.fit_polynomial_plant(S0, U0, S1, HC.DT, cfg.degree, holdout=holdout, follows=follows,
                                  info={"fitted_on": f"{cfg.n_cal} nominal calibration episodes (CartPole)"})


def _sim_plant(noise_std):
    from salsa_ros.tools.sim_plants import CartPoleSimPlant
    return CartPoleSimPlant(noise_std=noise_std)


ENV = HT.TerminatingEnv("CartPole", HC.FAMILIES, HC.simulate_family, alive_mask, HC.DT, "cartpole",
                        D.CARTPOLE_STATE_FEATURES, "cartpole", _fit_plant, SHIPPED_RHO, SEED_CAL, SEED_TEST,
                        _sim_plant)


def run(cfg: CartPoleHarmConfig) -> dict:
    """Calibrate on nominal episodes, score every family's test episodes; the results as a JSON-able dict."""
    return HT.run(cfg, ENV)


def build_parser():
    """Return the command line: one option per CartPoleHarmConfig field."""
    return HT.build_parser("salsa-benchmark harm-cartpole", __doc__, CartPoleHarmConfig)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark and write harm_benchmark.{json,md} under --out."""
    return HT.main(argv, "harm-cartpole", __doc__, CartPoleHarmConfig, ENV, HC.HARMFUL, HC.HARMLESS, ROWS, CHANNEL)


if __name__ == "__main__":
    sys.exit(main())
