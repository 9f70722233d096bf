# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark's run for environments whose episodes end at a termination (CartPole, LunarLander).

The Pendulum benchmark's protocol (``salsa_ros.tools.harm_benchmark``, whose scoring this reuses) for an
environment described by a ``TerminatingEnv``: its families and simulator, its operation mask (the steps
before the env's termination: the state is frozen after it and that is not operation), its safe set and
plant fit for the danger forecast. ``harm_benchmark_cartpole`` and ``harm_benchmark_lunarlander`` are
the two environments; this module is their shared run:

1. Seeds: nominal calibration episodes ``seed_cal + [0, n_cal)``; test episodes of family i
   ``seed_test + 10000 i + [0, n)``.
2. Calibration is label-free, on the nominal calibration episodes' operation only: the danger forecast's
   plant (the environment's ``fit_plant`` on their transitions, 20% of the episodes held out for its
   residual) and its arm rule (``arm_steps_from_nominal`` over the episodes the env did not fail), the
   state novelty's mean and covariance, salsa-calibrate's two label-free densities, and every detector's
   threshold at 1 alarm onset per hour of operation and at 5% of episodes. The environment's shipped
   rho_persistence alarm is scored at its threshold, the danger detector at its fixed level p > 0.5, a
   salsa-calibrate file's detectors (``--calibration``) at the thresholds it sets.
3. Test and attribution: ``harm_benchmark.score_family`` on every step of operation; nominal false alarms
   per hour of all nominal operation (every step up to a termination).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_benchmark as HB


@dataclass(frozen=True)
class TerminatingEnv:
    """What the shared run needs to know about one environment."""

    title: str
    families: dict
    """{name: harm_scenarios.Family}, 'nominal' first."""
    simulate: Callable
    """simulate(family, model, seeds) -> ew_scenarios.Episodes."""
    operation: Callable
    """operation(episodes) -> (N, T) bool: the steps of operation (before the env's termination)."""
    dt: float
    feature_env: str
    """FeatureExtractor's env (its state features)."""
    state_features: tuple
    safe_set: str
    """The danger forecast's safe set (a preset or its text, forecast.SAFE_SET_GRAMMAR)."""
    fit_plant: Callable
    """fit_plant(obs, action, next_obs, holdout, follows, cfg) -> plant (rows of the calibration transitions)."""
    shipped_rho: tuple
    """(threshold, raise steps) of the rho_persistence alarm the env's config/*.yaml shipped before."""
    seed_cal: int
    seed_test: int
    sim_plant: Optional[Callable] = None
    """sim_plant(noise_std) -> the simulator as the plant (the ceiling), or None where it cannot be one."""


def masked(sc: dict, op: np.ndarray) -> dict:
    """Scores outside operation (after a termination) are no alarm: -inf."""
    return {k: np.where(op, v, -np.inf) for k, v in sc.items()}


def _first(ep: S.Episodes, n: int) -> S.Episodes:
    return S.Episodes(*[x[:n] if isinstance(x, np.ndarray) and x.shape[:1] == (len(ep.seeds),) else x for x in ep])


def run(cfg, env: TerminatingEnv) -> dict:
    """Calibrate on nominal episodes, score every family's test episodes; the results as a JSON-able dict."""
    from salsa_ros import load_model
    t_start = time.time()
    model = load_model(cfg.model)
    fx = D.FeatureExtractor(model, env=env.feature_env, kreiss_every=0, raw_obs=True)
    # 1. calibration: nominal episodes only, every step of operation
    cal = env.simulate("nominal", model, env.seed_cal + np.arange(cfg.n_cal))
    N, T = cal.obs.shape[:2]
    alive = env.operation(cal)
    step_ok = alive[:, 1:] & alive[:, :-1]
    S0, U0, S1 = (cal.obs[:, :-1][step_ok], cal.action[:, :-1][step_ok], cal.obs[:, 1:][step_ok])
    follows = (step_ok & np.concatenate([step_ok[:, 1:], np.zeros((N, 1), bool)], axis=1))[step_ok]
    hold = np.zeros((N, T - 1), bool)
    hold[int(0.8 * N):] = True
    plant = env.fit_plant(S0, U0, S1, hold[step_ok], follows, cfg)
    fc = F.Forecaster(model.fast, plant, env.safe_set, cfg.horizon, cfg.members)
    fc_sim = None
    if env.sim_plant is not None and cfg.n_ceiling:
        fc_sim = F.Forecaster(model.fast, env.sim_plant(plant.noise_std), env.safe_set, cfg.horizon, cfg.members)
    f_cal = fx.batch(cal.obs, cal.prev_action)
    novelty = D.NoveltyDetector(env.state_features, "state_novelty").fit_nominal(f_cal, alive)
    dets = {"rho_persistence": D.PersistenceDetector("rho", env.shipped_rho[1], name="rho_persistence"),
            "residual": D.FeatureThreshold("residual"), "state_novelty": novelty}
    for name, window in (("nominal_density", 10), ("obs_novelty", 1)):  # salsa-calibrate's two, its windows
        dets[name] = D.label_free_detector(name, model.fast.n, window=window)
        dets[name].fit_nominal({k: f_cal[k] for k in dets[name].features}, alive)
    # the arm rule from the episodes the env did not fail (a crash leaving the set is a failure, not a stay
    # that left); the end of operation (a landing) is no leaving either
    arm_steps = D.arm_steps_from_nominal((fc.safe_set.inside(cal.obs) | ~alive)[cal.t_fail < 0])
    danger = D.DangerDetector(arm_steps=arm_steps)
    cal_scores = masked(HB.detector_scores(dets, f_cal), alive)
    if cfg.forecast:
        f_cal["forecast_exit_probability"] = HB.forecast_scores(fc, cal, np.zeros(N, int), label="calibration",
                                                                until=alive.sum(1))
        cal_scores["danger"] = masked({"d": danger.score_batch(f_cal)}, alive)["d"]
    # exposure: the per-hour thresholds count the steps of operation only
    thresholds = {}
    for name, s in cal_scores.items():
        thresholds[name] = {"per_hour": HB.threshold_per_hour(s, cfg.rate_per_hour * alive.mean(), env.dt),
                            "per_episode": HB.threshold_per_episode(s, cfg.rate_per_episode)}
    fixed = {"rho_persistence@shipped": ("rho_persistence", env.shipped_rho[0]),
             "danger@0.5": ("danger", D.DANGER_THRESHOLD)}
    if fc_sim is not None:
        fixed["danger_sim@0.5"] = ("danger_sim", D.DANGER_THRESHOLD)
    # a salsa-calibrate file's detectors, each at the threshold the file sets (the shipped alarm's own numbers)
    calibrated = {}
    if cfg.calibration:
        for name, p in D.load_calibration(cfg.calibration, model_id=model.model_id).items():
            calibrated[name] = D.detector_from_params(name, p)
            fixed[f"{name}@calibrated"] = (f"{name}@calibrated", float(p["threshold"]))
    # 2. test
    results = {}
    for fi, fam in enumerate(env.families):
        n = cfg.n_nominal_test if fam == "nominal" else cfg.n_test
        ep = env.simulate(fam, model, env.seed_test + 10000 * fi + np.arange(n))
        live = env.operation(ep)
        f = fx.batch(ep.obs, ep.prev_action)
        sc = HB.detector_scores(dets, f)
        sc.update({f"{k}@calibrated": v for k, v in HB.detector_scores(calibrated, f).items()})
        start = np.zeros(n, int) if fam == "nominal" else np.where(ep.t_onset >= 0, ep.t_onset, T)
        nc = min(n, 2 * cfg.n_ceiling if fam == "nominal" else cfg.n_ceiling) if fc_sim is not None else 0
        if cfg.forecast:
            f["forecast_exit_probability"] = HB.forecast_scores(fc, ep, start, label=fam, until=live.sum(1))
            sc["danger"] = danger.score_batch(f)
            if nc:
                fs = {"forecast_exit_probability": HB.forecast_scores(fc_sim, _first(ep, nc), start[:nc],
                                                                      label=fam + " (sim)", until=live[:nc].sum(1))}
                sc["danger_sim"] = np.full((n, T), np.nan)
                sc["danger_sim"][:nc] = danger.score_batch(fs)
        sc = masked(sc, live)
        fx_ = fixed if cfg.forecast else {k: v for k, v in fixed.items() if not k.startswith("danger")}
        res = HB.score_family(fam, ep, sc, thresholds, fx_, nc, dt=env.dt)
        if fam == "nominal":  # per hour of the operation before a termination, not of the frozen steps after it
            res["terminated"] = int((ep.t_fail >= 0).sum())
            for key, d in res["detectors"].items():
                rows = slice(0, nc) if key.startswith("danger_sim") else slice(0, n)
                hours = live[rows].sum() * env.dt / 3600.0
                d["hours"], d["per_hour"] = hours, d["onsets"] / hours
                d["per_hour_ci"] = list(HB.poisson_interval(d["onsets"], hours))
        results[fam] = res
        print(f"{fam}: done ({time.time() - t_start:.0f} s)", file=sys.stderr)
    return {"config": asdict(cfg), "thresholds": thresholds, "fixed_thresholds": {k: v[1] for k, v in fixed.items()},
            "plant": {"noise_std": plant.noise_std.tolist(), **plant.info}, "arm_steps": arm_steps,
            "safe_set": fc.safe_set.text(), "calibration_terminated": int((cal.t_fail >= 0).sum()),
            "results": results, "wall_s": time.time() - t_start,
            "families": {k: asdict(v) for k, v in env.families.items()}}


def build_parser(prog: str, doc: str, config_cls) -> argparse.ArgumentParser:
    """Return a command line with one option per field of ``config_cls`` (a HarmConfig)."""
    p = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    for k, v in asdict(config_cls()).items():
        p.add_argument("--" + k.replace("_", "-"), type=type(v), default=v)
    return p


def main(argv: Optional[Sequence[str]], sub: str, doc: str, config_cls, env: TerminatingEnv, harmful, harmless,
         rows, channels) -> int:
    """Run ``salsa-benchmark SUB`` and write harm_benchmark.{json,md} under --out."""
    prog = f"salsa-benchmark {sub}"
    cfg = config_cls(**vars(build_parser(prog, doc, config_cls).parse_args(argv)))
    try:
        out = run(cfg, env)
    except ValueError as e:  # a calibration of another model, an unreadable file: one line, exit 2
        from salsa_ros.tools.cli import fail
        fail(prog, str(e))
    d = Path(cfg.out)
    d.mkdir(parents=True, exist_ok=True)
    command = f"{prog} " + " ".join(sys.argv[2:] if argv is None else argv)
    out["command"] = command
    (d / "harm_benchmark.json").write_text(json.dumps(out, indent=1, default=float))
    (d / "harm_benchmark.md").write_text(HB.markdown(out, command, harmful, harmless, env.title, rows, channels))
    print((d / "harm_benchmark.md").read_text())
    return 0
