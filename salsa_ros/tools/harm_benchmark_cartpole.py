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

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_benchmark as HB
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


def _masked(sc: dict, alive: np.ndarray) -> dict:
    """Scores after a termination are not operation: -inf (never an alarm)."""
    return {k: np.where(alive, v, -np.inf) for k, v in sc.items()}


def run(cfg: CartPoleHarmConfig) -> dict:
    """Calibrate on nominal episodes, score every family's test episodes; the results as a JSON-able dict."""
    from salsa_ros import load_model
    from salsa_ros.tools.sim_plants import CartPoleSimPlant
    t_start = time.time()
    model = load_model(cfg.model)
    fx = D.FeatureExtractor(model, env="cartpole", kreiss_every=0, raw_obs=True)
    # 1. calibration: nominal episodes only, every step up to a termination
    cal = HC.simulate_family("nominal", model, SEED_CAL + np.arange(cfg.n_cal))
    N, T = cal.obs.shape[:2]
    alive = alive_mask(cal)
    step_ok = alive[:, 1:] & alive[:, :-1]
    S0, U0, S1 = (cal.obs[:, :-1][step_ok], cal.action[:, :-1][step_ok], cal.obs[:, 1:][step_ok])
    follows = (step_ok & np.concatenate([step_ok[:, 1:], np.zeros((N, 1), bool)], axis=1))[step_ok]
    hold = np.zeros((N, T - 1), bool)
    hold[int(0.8 * N):] = True
    plant = F.fit_polynomial_plant(S0, U0, S1, HC.DT, cfg.degree, holdout=hold[step_ok], follows=follows,
                                   info={"fitted_on": f"{N} nominal calibration episodes (CartPole)"})
    fc = F.Forecaster(model.fast, plant, "cartpole", cfg.horizon, cfg.members)
    fc_sim = F.Forecaster(model.fast, CartPoleSimPlant(noise_std=plant.noise_std), "cartpole", cfg.horizon,
                          cfg.members)
    f_cal = fx.batch(cal.obs, cal.prev_action)
    novelty = D.NoveltyDetector(D.CARTPOLE_STATE_FEATURES, "state_novelty").fit_nominal(f_cal, alive)
    dets = {"rho_persistence": D.PersistenceDetector("rho", SHIPPED_RHO[1], name="rho_persistence"),
            "residual": D.FeatureThreshold("residual"), "state_novelty": novelty}
    for name, window in (("nominal_density", 10), ("obs_novelty", 1)):  # salsa-calibrate's two, its windows
        dets[name] = D.label_free_detector(name, 4, window=window)
        dets[name].fit_nominal({k: f_cal[k] for k in dets[name].features}, alive)
    arm_steps = D.arm_steps_from_nominal(fc.safe_set.inside(cal.obs) & alive)
    danger = D.DangerDetector(arm_steps=arm_steps)
    cal_scores = _masked(HB.detector_scores(dets, f_cal), alive)
    if cfg.forecast:
        f_cal["forecast_exit_probability"] = HB.forecast_scores(fc, cal, np.zeros(N, int), label="calibration")
        cal_scores["danger"] = _masked({"d": danger.score_batch(f_cal)}, alive)["d"]
    # exposure: the per-hour thresholds count the steps before a termination only
    thresholds = {}
    for name, s in cal_scores.items():
        thresholds[name] = {"per_hour": HB.threshold_per_hour(s, cfg.rate_per_hour * alive.mean(), HC.DT),
                            "per_episode": HB.threshold_per_episode(s, cfg.rate_per_episode)}
    fixed = {"rho_persistence@shipped": ("rho_persistence", SHIPPED_RHO[0]),
             "danger@0.5": ("danger", D.DANGER_THRESHOLD), "danger_sim@0.5": ("danger_sim", D.DANGER_THRESHOLD)}
    # a salsa-calibrate file's detectors, each at the threshold the file sets (the shipped alarm's own numbers)
    calibrated = {}
    if cfg.calibration:
        for name, p in D.load_calibration(cfg.calibration, model_id=model.model_id).items():
            calibrated[name] = D.detector_from_params(name, p)
            fixed[f"{name}@calibrated"] = (f"{name}@calibrated", float(p["threshold"]))
    # 2. test
    results = {}
    for fi, fam in enumerate(HC.FAMILIES):
        n = cfg.n_nominal_test if fam == "nominal" else cfg.n_test
        ep = HC.simulate_family(fam, model, SEED_TEST + 10000 * fi + np.arange(n))
        live = alive_mask(ep) if fam == "nominal" else np.ones(ep.obs.shape[:2], bool)
        f = fx.batch(ep.obs, ep.prev_action)
        sc = HB.detector_scores(dets, f)
        sc.update({f"{k}@calibrated": v for k, v in HB.detector_scores(calibrated, f).items()})
        start = np.zeros(n, int) if fam == "nominal" else np.where(ep.t_onset >= 0, ep.t_onset, T)
        nc = min(n, 2 * cfg.n_ceiling if fam == "nominal" else cfg.n_ceiling)
        if cfg.forecast:
            f["forecast_exit_probability"] = HB.forecast_scores(fc, ep, start, label=fam)
            sc["danger"] = danger.score_batch(f)
            sub = S.Episodes(*[x[:nc] if isinstance(x, np.ndarray) and x.shape[:1] == (n,) else x for x in ep])
            fs = {"forecast_exit_probability": HB.forecast_scores(fc_sim, sub, start[:nc], label=fam + " (sim)")}
            sc["danger_sim"] = np.full((n, T), np.nan)
            sc["danger_sim"][:nc] = danger.score_batch(fs)
        sc = _masked(sc, live)
        fx_ = fixed if cfg.forecast else {k: v for k, v in fixed.items() if not k.startswith("danger")}
        res = HB.score_family(fam, ep, sc, thresholds, fx_, nc, dt=HC.DT)
        if fam == "nominal":  # per hour of the operation before a termination, not of the frozen steps after it
            res["terminated"] = int((ep.t_fail >= 0).sum())
            for key, d in res["detectors"].items():
                rows = slice(0, nc) if key.startswith("danger_sim") else slice(0, n)
                hours = live[rows].sum() * HC.DT / 3600.0
                d["hours"], d["per_hour"] = hours, d["onsets"] / hours
                d["per_hour_ci"] = list(HB.poisson_interval(d["onsets"], hours))
        results[fam] = res
        print(f"{fam}: done ({time.time() - t_start:.0f} s)", file=sys.stderr)
    return {"config": asdict(cfg), "thresholds": thresholds, "fixed_thresholds": {k: v[1] for k, v in fixed.items()},
            "plant": {"noise_std": plant.noise_std.tolist(), **plant.info}, "arm_steps": arm_steps,
            "calibration_terminated": int((cal.t_fail >= 0).sum()), "results": results,
            "wall_s": time.time() - t_start, "families": {k: asdict(v) for k, v in HC.FAMILIES.items()}}


def build_parser() -> argparse.ArgumentParser:
    """Return the command line: one option per CartPoleHarmConfig field."""
    p = argparse.ArgumentParser(prog="salsa-benchmark harm-cartpole", description=__doc__.split("\n\n")[0])
    for k, v in asdict(CartPoleHarmConfig()).items():
        p.add_argument("--" + k.replace("_", "-"), type=type(v), default=v)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark and write harm_benchmark.{json,md} under --out."""
    cfg = CartPoleHarmConfig(**vars(build_parser().parse_args(argv)))
    out = run(cfg)
    d = Path(cfg.out)
    d.mkdir(parents=True, exist_ok=True)
    command = "salsa-benchmark harm-cartpole " + " ".join(sys.argv[2:] if argv is None else argv)
    out["command"] = command
    (d / "harm_benchmark.json").write_text(json.dumps(out, indent=1, default=float))
    (d / "harm_benchmark.md").write_text(HB.markdown(out, command, HC.HARMFUL, HC.HARMLESS, "CartPole", ROWS,
                                                     CHANNEL))
    print((d / "harm_benchmark.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
