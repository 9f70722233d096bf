# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark early-warning``: failure scenarios x detectors -> recall, lead time, AUROC.

Protocol (docs/early_warning.md has the full text):

1. every scenario of ``salsa_ros.tools.ew_scenarios`` runs ``n_cal`` calibration and
   ``n_test`` test episodes with disjoint seeds (scenario i: calibration seeds
   seed_base + 100000 i + [0, n_cal), test seeds seed_base + 100000 i + 50000 + [0, n_test));
2. on calibration episodes only: the logistic detectors are fitted (pooled over
   all scenarios of the environment, labels 'failure within H steps'), the
   persistence/trend windows are chosen, and every detector's threshold is set
   at a 5% false-alarm rate of nominal calibration episodes (the upright
   window for the fault scenarios, the swing-up window for the heavy one);
3. everything reported is measured on the test episodes with those frozen
   thresholds (the realised test false-alarm rate is reported next to it).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.tools import ew_metrics as M
from salsa_ros.tools import ew_scenarios as S

PENDULUM_SCENARIOS = ("pendulum_nominal", "pendulum_control_loss", "pendulum_gain_loss", "pendulum_bias",
                      "pendulum_delay", "pendulum_obs_noise", "pendulum_heavy", "pendulum_impulse")
# Scenarios held out of calibration (the shipped config/early_warning.yaml never saw them); seeds follow
# PENDULUM_SCENARIOS' numbering (index 8 on), bench/heldout_scenarios.py scores the shipped calibration on them.
HELDOUT_SCENARIOS = ("pendulum_sensor_delay",)
LANDER_SCENARIOS = ("lander_nominal", "lander_main_engine_cut", "lander_side_stuck", "lander_gravity")
LUNAR_MODEL = "salsa_ros/models/lunarlander_hover_h4.npz"
CARTPOLE_SCENARIOS = ("cartpole_nominal", "cartpole_impulse", "cartpole_gain_loss", "cartpole_sensor_delay",
                      "cartpole_pole_length")
CARTPOLE_MODEL = "salsa_ros/models/cartpole_h3.npz"
DEFAULT_MODEL = "salsa_ros/models/pendulum_h3.npz"
KEY_DETECTORS = ("stability", "residual", "salsa", "action_diff", "action_norm", "state_novelty", "state",
                 "state_poly", "state_poly_stability", "rho", "rho_a", "jac_rho")


@dataclass
class EWConfig:
    """Settings of one early-warning benchmark run (logged with the results)."""

    model: str = DEFAULT_MODEL
    """SALSA Pendulum model file."""
    n_cal: int = 100
    """Calibration episodes per scenario."""
    n_test: int = 200
    """Test episodes per scenario."""
    horizon: int = 20
    """H: per-step label 'failure within the next H steps'."""
    far: float = 0.05
    """False-alarm rate (fraction of nominal episodes) at which thresholds are set."""
    kreiss_every: int = D.DEFAULT_KREISS_EVERY
    """Kreiss constant every this many steps (held in between, 2 s; 0: off). It costs ~20 ms
    per call where rho(A_t) < 1, so it is evaluated sparsely and only in scored windows."""
    torque_noise: float = S.TORQUE_NOISE
    """Unmeasured torque disturbance std at the plant (N m), every scenario."""
    sensor_noise: float = S.SENSOR_NOISE
    """Sensor noise std on theta (rad; theta_dot 5x), every scenario."""
    seed_base: int = 0
    """Seeds: seed_base + 100000 * scenario index + offset."""
    scenarios: list = field(default_factory=lambda: list(PENDULUM_SCENARIOS) + list(LANDER_SCENARIOS))
    """Scenario names (each family's nominal scenario is always run with it)."""
    lander_model: str = LUNAR_MODEL
    """SALSA LunarLander-hover model file (the lander scenarios are skipped if it does not exist)."""
    cartpole_model: str = CARTPOLE_MODEL
    """SALSA continuous-CartPole model file (the cartpole scenarios are skipped if it does not exist)."""
    persist_k: list = field(default_factory=lambda: [1, 2, 3, 5, 8])
    """Persistence windows tried on calibration seeds."""
    trend_k: list = field(default_factory=lambda: [2, 3, 5])
    """Trend windows tried on calibration seeds."""
    out: str = "bench/results"
    """Directory for early_warning.{md,json,yaml} and the plots (early_warning_*.png)."""
    config_out: str = ""
    """Also write the calibration here (``--write-config`` sets config/early_warning.yaml, the file the
    monitor reads by default); the calibration always goes to <out>/early_warning.yaml."""
    plots: bool = True
    """Write the ROC, lead-time and example-episode plots."""


class Split:
    """Simulated episodes of one scenario and one split, with their features."""

    def __init__(self, ep: S.Episodes, feats: dict):
        self.ep, self.f = ep, feats

    def view(self, ep: S.Episodes) -> "Split":
        return Split(ep, self.f)

    @property
    def ws(self):
        return self.ep.window_start

    @property
    def we(self):
        return self.ep.window_end


def _seeds(cfg: EWConfig, name: str, test: bool) -> np.ndarray:
    if name in PENDULUM_SCENARIOS:
        i = PENDULUM_SCENARIOS.index(name)
    elif name in HELDOUT_SCENARIOS:
        i = len(PENDULUM_SCENARIOS) + HELDOUT_SCENARIOS.index(name)
    elif name in CARTPOLE_SCENARIOS:
        i = 20 + CARTPOLE_SCENARIOS.index(name)
    else:
        i = 10 + LANDER_SCENARIOS.index(name)
    base = cfg.seed_base + 100000 * i + (50000 if test else 0)
    return base + np.arange(cfg.n_test if test else cfg.n_cal)


def simulate_split(cfg: EWConfig, model, fx: D.FeatureExtractor, name: str, test: bool) -> Split:
    if S.SCENARIOS[name].env == "lander":
        ep = S.simulate_lander(name, model, _seeds(cfg, name, test))
    elif S.SCENARIOS[name].env == "cartpole":
        ep = S.simulate_cartpole(name, model, _seeds(cfg, name, test))
    else:
        ep = S.simulate(name, model, _seeds(cfg, name, test), cfg.torque_noise, cfg.sensor_noise)
    kf = ep.window_start
    if name == "pendulum_nominal":  # also scored over the swing-up window (heavy's reference)
        kf = np.where(kf >= 0, np.minimum(kf, S.HEAVY_WINDOW_START), -1)
    return Split(ep, fx.batch(ep.obs, ep.prev_action, kreiss_from=kf))


def nominal_reference(splits: dict, scenario: str) -> Split:
    """Return the fault-free episodes a scenario's false alarms are measured on (not failed, scored alike)."""
    nom = splits[f"{S.SCENARIOS[scenario].env}_nominal"]
    ep = nom.ep
    if S.SCENARIOS[scenario].window == "swingup":
        ep = S.nominal_swingup_view(ep)
    keep = ep.valid & (ep.t_fail < 0)
    ws = np.where(keep, ep.window_start, -1)
    return Split(ep._replace(window_start=ws), nom.f)


def _concat(splits: Sequence[Split]) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    keys = splits[0].f.keys()
    f = {k: np.concatenate([s.f[k] for s in splits]) for k in keys}
    ws = np.concatenate([s.ws for s in splits])
    we = np.concatenate([s.we for s in splits])
    tf = np.concatenate([s.ep.t_fail for s in splits])
    return f, ws, we, tf


def evaluate(det: D.Detector, sc: Split, nom: Split, threshold: float, horizon: int, dt: float) -> dict:  # noqa: C901
    """Test metrics of one detector on one scenario at a frozen threshold."""
    s_sc = det.score_batch(sc.f)
    s_nom = det.score_batch(nom.f)
    ev = M.events(s_sc, threshold, sc.ws, sc.we, sc.ep.t_onset, sc.ep.t_fail)
    nom_max = M.episode_max(s_nom, nom.ws, nom.we)
    n_nom = int(np.isfinite(nom_max).sum())
    out = {"threshold": threshold, "n_events": int(ev.failed.sum()),
           "recall": float(ev.detected[ev.failed].mean()) if ev.failed.any() else math.nan,
           "test_far": float((nom_max > threshold).sum() / max(n_nom, 1)),
           "false_alarms_per_hour": M.false_alarms_per_hour(s_nom, threshold, nom.ws, nom.we, dt),
           "early_alarm_fraction": float(ev.early_alarm[sc.ep.valid].mean()) if sc.ep.valid.any() else math.nan,
           "lead": M.lead_stats(ev.lead_steps, dt)}
    # per-step ranking over the scenario's episodes plus the nominal ones as extra negatives
    if sc.ep.scenario.endswith("_nominal"):
        s_all, ws, we, tf, on = s_sc, sc.ws, sc.we, sc.ep.t_fail, sc.ep.t_onset
    else:
        s_all = np.concatenate([s_sc, s_nom])
        ws, we = np.concatenate([sc.ws, nom.ws]), np.concatenate([sc.we, nom.we])
        tf = np.concatenate([sc.ep.t_fail, np.full(len(nom.ws), -1)])
        on = np.concatenate([sc.ep.t_onset, np.full(len(nom.ws), -1)])
    out.update(M.step_metrics(s_all, ws, we, tf, horizon, on))
    out["_lead_steps"] = ev.lead_steps
    return out


def calibrate(cfg: EWConfig, cal: dict, dets: list) -> tuple[list, dict]:
    """Fit, choose windows and set thresholds on calibration splits only. Returns (detectors, notes)."""
    fault = [n for n in cal if not n.endswith("_nominal")]
    window_of = {}  # window type -> a scenario scored that way
    for n in fault:
        window_of.setdefault(S.SCENARIOS[n].window, n)
    notes = {}
    # 1. logistic fits, pooled over every scenario's calibration episodes (nominal included)
    pooled = [cal[n] for n in cal]
    f, ws, we, tf = _concat(pooled)
    mask = M.window_mask(ws.shape + (f["rho"].shape[1],), ws, we)
    onset = np.concatenate([s.ep.t_onset for s in pooled])
    labels = M.horizon_labels(mask.shape, tf, cfg.horizon, onset)
    nom_cal = nominal_reference(cal, next(n for n in cal if n.endswith("_nominal")))
    nom_mask = M.window_mask(nom_cal.f["rho"].shape, nom_cal.ws, nom_cal.we)
    for d in dets:
        if isinstance(d, D.LogisticDetector):
            d.fit(f, labels, mask)
        elif isinstance(d, D.NoveltyDetector):
            d.fit_nominal(nom_cal.f, nom_mask)  # label-free: nominal calibration operation only

    def thr(det, scen):
        nom = nominal_reference(cal, scen)
        if not (nom.ws >= 0).any():  # no fault-free reference episode: never alarm
            return math.inf
        return M.threshold_at_far(det.score_batch(nom.f), nom.ws, nom.we, cfg.far)

    def cal_recall(det):
        rs = []
        for n in fault:
            t = thr(det, n)
            ev = M.events(det.score_batch(cal[n].f), t, cal[n].ws, cal[n].we, cal[n].ep.t_onset, cal[n].ep.t_fail)
            if ev.failed.any():
                rs.append(ev.detected[ev.failed].mean())
        return float(np.mean(rs)) if rs else 0.0

    # 2. windows and the rho variant of the persistence / trend detectors
    out = []
    for d in dets:
        if isinstance(d, (D.PersistenceDetector, D.TrendDetector)):
            ks = cfg.persist_k if isinstance(d, D.PersistenceDetector) else cfg.trend_k
            best = None
            feats = (d.feature,) if isinstance(d, D.PersistenceDetector) else ("rho", "rho_a")
            for feat in feats:
                for k in ks:
                    c = (D.PersistenceDetector(feat, k, name=d.name) if isinstance(d, D.PersistenceDetector)
                         else D.TrendDetector(feat, k, name=d.name))
                    r = cal_recall(c)
                    if best is None or r > best[0] + 1e-12:
                        best = (r, c)
            notes[d.name] = {"chosen": best[1].params(), "calibration_mean_recall": best[0]}
            d = best[1]
        out.append(d)
    # 3. thresholds: one per detector and window type, at the FAR on nominal calibration episodes
    thresholds = {}
    for d in out:
        thresholds[d.name] = {w: thr(d, n) for w, n in window_of.items()}
        d.threshold = thresholds[d.name].get("upright", next(iter(thresholds[d.name].values()), math.inf))
        if isinstance(d, D.PersistenceDetector):
            d.clear_margin = 0.0
            d.reset()
    notes["thresholds"] = thresholds
    return out, notes


def _bootstrap_auroc_diff(a: D.Detector, b: D.Detector, sc: Split, nom: Split, horizon: int,
                          n_boot: int = 100, seed: int = 0) -> dict:
    """AUROC(a) - AUROC(b) on a scenario's test episodes (+ nominal negatives), with a 90% episode bootstrap."""
    sa = np.concatenate([a.score_batch(sc.f), a.score_batch(nom.f)])
    sb = np.concatenate([b.score_batch(sc.f), b.score_batch(nom.f)])
    ws, we = np.concatenate([sc.ws, nom.ws]), np.concatenate([sc.we, nom.we])
    tf = np.concatenate([sc.ep.t_fail, np.full(len(nom.ws), -1)])
    on = np.concatenate([sc.ep.t_onset, np.full(len(nom.ws), -1)])
    m = M.window_mask(sa.shape, ws, we)
    y = M.horizon_labels(sa.shape, tf, horizon, on)
    base = M.auroc(sa[m], y[m]) - M.auroc(sb[m], y[m])
    rng = np.random.default_rng(seed)
    ok = np.flatnonzero(ws >= 0)
    diffs = []
    for _ in range(n_boot):
        idx = rng.choice(ok, size=ok.size, replace=True)
        mm, yy = m[idx], y[idx]
        if yy[mm].all() or not yy[mm].any():
            continue
        diffs.append(M.auroc(sa[idx][mm], yy[mm]) - M.auroc(sb[idx][mm], yy[mm]))
    lo, hi = (np.percentile(diffs, [5, 95]) if diffs else (math.nan, math.nan))
    return {"diff": float(base), "ci90": [float(lo), float(hi)]}


def run_family(cfg: EWConfig, family: str, model, names: list, dt: float, log, t0: float) -> dict:
    """Simulate, calibrate and evaluate one environment family's scenarios."""
    fx = D.FeatureExtractor(model, env=family, kreiss_every=cfg.kreiss_every)
    cal, test = {}, {}
    for n in names:
        cal[n] = simulate_split(cfg, model, fx, n, test=False)
        test[n] = simulate_split(cfg, model, fx, n, test=True)
        log(f"[{time.time() - t0:6.1f}s] {n}: calibration {int(cal[n].ep.failed.sum())}/{int(cal[n].ep.valid.sum())} "
            f"failed, test {int(test[n].ep.failed.sum())}/{int(test[n].ep.valid.sum())} failed "
            f"(of {len(test[n].ep.seeds)} episodes)")
    dets, notes = calibrate(cfg, cal, D.default_detectors(env=family))
    log(f"[{time.time() - t0:6.1f}s] {family}: calibrated {len(dets)} detectors")
    results, leads = {}, {}
    for n in names:
        nom = nominal_reference(test, n)
        window = S.SCENARIOS[n].window
        results[n] = {}
        for d in dets:
            thr = notes["thresholds"][d.name].get(window, d.threshold)
            r = evaluate(d, test[n], nom, thr, cfg.horizon, dt)
            leads[(n, d.name)] = r.pop("_lead_steps")
            results[n][d.name] = r
    lead_vs_state = {}
    for n in names:
        ls = leads[(n, "state")]
        lead_vs_state[n] = {}
        for d in dets:
            ld = leads[(n, d.name)]
            both = np.isfinite(ld) & np.isfinite(ls)
            lead_vs_state[n][d.name] = {"n_both": int(both.sum()),
                                        "median_extra_steps": (float(np.median(ld[both] - ls[both])) if both.any()
                                                               else math.nan)}
    by = {d.name: d for d in dets}
    beyond_state = {}
    for n in names:
        if n.endswith("_nominal"):
            continue
        ref = nominal_reference(test, n)
        # what the stability channel adds to the strongest state baseline, and how it compares with the
        # label-free baselines a user would otherwise pick (stability alone, no residual)
        beyond_state[n] = {
            "state_poly_stability - state_poly": _bootstrap_auroc_diff(by["state_poly_stability"], by["state_poly"],
                                                                       test[n], ref, cfg.horizon),
            "stability - action_diff": _bootstrap_auroc_diff(by["stability"], by["action_diff"], test[n], ref,
                                                             cfg.horizon),
            "stability - state_novelty": _bootstrap_auroc_diff(by["stability"], by["state_novelty"], test[n], ref,
                                                               cfg.horizon),
            "state_salsa - state_logistic": _bootstrap_auroc_diff(by["state_salsa"], by["state_logistic"], test[n],
                                                                  ref, cfg.horizon)}
    sc_info = {n: {"description": S.SCENARIOS[n].description, "failure": S.SCENARIOS[n].failure,
                   "window": S.SCENARIOS[n].window, "dt": dt,
                   "calibration": {"episodes": len(cal[n].ep.seeds), "valid": int(cal[n].ep.valid.sum()),
                                   "failed": int(cal[n].ep.failed.sum()),
                                   "seeds": [int(cal[n].ep.seeds[0]), int(cal[n].ep.seeds[-1])]},
                   "test": {"episodes": len(test[n].ep.seeds), "valid": int(test[n].ep.valid.sum()),
                            "failed": int(test[n].ep.failed.sum()),
                            "seeds": [int(test[n].ep.seeds[0]), int(test[n].ep.seeds[-1])]}}
               for n in names}
    return {"model_id": model.model_id, "model_env": model.metadata.get("env_id"), "dt": dt, "scenarios": sc_info,
            "detectors": {d.name: d.params() for d in dets}, "calibration_notes": notes, "results": results,
            "lead_vs_state": lead_vs_state, "auroc_differences": beyond_state,
            "_dets": dets, "_test": test, "_leads": leads}


def run(cfg: EWConfig, log=print) -> dict:
    from salsa_ros import load_model
    t0 = time.time()
    fams = {}
    skipped = {}
    # (family, model file, dt): the Pendulum model is required (main() checks it); the others are skipped
    # with the reason when their model file is absent
    for family, model_file, dt in (("pendulum", cfg.model, S.DT), ("lander", cfg.lander_model, S.LANDER_DT),
                                   ("cartpole", cfg.cartpole_model, S.CARTPOLE_DT)):
        names = [n for n in cfg.scenarios if S.SCENARIOS[n].env == family]
        if not names:
            continue
        if family != "pendulum" and not Path(model_file).exists():
            skipped[f"{family}_*"] = f"{model_file} does not exist in this checkout"
            continue
        nominal = f"{family}_nominal"
        names = [nominal] + [n for n in names if n != nominal]
        fams[family] = run_family(cfg, family, load_model(model_file), names, dt, log, t0)
    main = fams.get("pendulum") or next(iter(fams.values()))
    out = {"config": asdict(cfg), "model_id": main["model_id"], "model_env": main["model_env"], "dt": main["dt"],
           "skipped": skipped,
           "families": {f: {"model_id": v["model_id"], "model_env": v["model_env"], "dt": v["dt"],
                            "detectors": v["detectors"], "calibration_notes": v["calibration_notes"]}
                        for f, v in fams.items()},
           "detectors": main["detectors"], "calibration_notes": main["calibration_notes"]}
    for key in ("scenarios", "results", "lead_vs_state", "auroc_differences"):
        out[key] = {k: v for f in fams.values() for k, v in f[key].items()}
    out["elapsed_s"] = time.time() - t0
    out_dir = Path(cfg.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "early_warning.json").write_text(json.dumps(_jsonable(out), indent=1))
    (out_dir / "early_warning.md").write_text(markdown(out))
    if "pendulum" in fams:
        write_config(cfg, out, out_dir / "early_warning.yaml")
        if cfg.config_out:
            write_config(cfg, out, Path(cfg.config_out))
    if cfg.plots and "pendulum" in fams:
        p = fams["pendulum"]
        plot_all(cfg, p["_dets"], p["calibration_notes"], p["_test"], p["_leads"], out_dir)
    log(f"[{time.time() - t0:6.1f}s] wrote {out_dir / 'early_warning.md'}")
    return out


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    return o


def _f(x, fmt="{:.2f}"):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def markdown(out: dict) -> str:
    cfg = out["config"]
    names = list(out["results"])
    dets = list(out["results"][names[0]])
    fam = out.get("families", {})
    ids = ", ".join(f"{f} `{v['model_id']}`" for f, v in fam.items()) or f"`{out['model_id']}`"
    L = [f"# Early warning: failure benchmark (models: {ids})", "",
         f"`python -m salsa_ros.tools.benchmark early-warning --model {cfg['model']}` — {cfg['n_cal']} calibration and "
         f"{cfg['n_test']} test episodes per scenario (disjoint seeds), H = {cfg['horizon']} steps, thresholds at "
         f"{cfg['far']:.0%} false alarms of nominal *calibration* episodes, everything below on *test* episodes. "
         f"dt = {out['dt']} s (lander and cart-pole: {S.LANDER_DT} s, lead times in steps of each environment). "
         f"Every Pendulum episode has a torque disturbance N(0, {cfg['torque_noise']}²) N m at the plant "
         f"and sensor noise N(0, {cfg['sensor_noise']}²) rad on θ (5× on θ̇). Definitions: docs/early_warning.md.", "",
         "Each cell: recall at the calibrated 5%-FAR threshold / median lead time (steps) / per-step AUROC "
         "('failure within H steps', nominal test steps included as negatives). What the numbers say, targets met "
         "and missed: docs/early_warning.md, section Results.", ""]
    L.append("| scenario | events | " + " | ".join(dets) + " |")
    L.append("| (channel) | | " + " | ".join(D.channel_of(d) for d in dets) + " |")
    L.append("|---|---|" + "---|" * len(dets))
    for n in names:
        if n.endswith("_nominal"):
            continue
        r = out["results"][n]
        cells = [f"{_f(r[d]['recall'])} / {_f(r[d]['lead']['median_steps'], '{:.0f}')} / {_f(r[d]['auroc'])}"
                 for d in dets]
        L.append(f"| {n} | {r[dets[0]]['n_events']} | " + " | ".join(cells) + " |")
    L += ["", "Realised false alarms on test nominal episodes (fraction of episodes / alarms per hour):", "",
          "| reference | " + " | ".join(dets) + " |", "|---|" + "---|" * len(dets)]
    for n, label in (("pendulum_control_loss", "upright"), ("pendulum_heavy", "swing-up"),
                     ("lander_main_engine_cut", "lander"), ("cartpole_impulse", "cart-pole")):
        if n in out["results"]:
            r = out["results"][n]
            L.append(f"| nominal ({label}) | " + " | ".join(
                f"{_f(r[d]['test_far'])} / {_f(r[d]['false_alarms_per_hour'], '{:.0f}')}" for d in dets) + " |")
    L += ["", "AUPRC (positive rate in brackets):", "", "| scenario | " + " | ".join(dets) + " |",
          "|---|" + "---|" * len(dets)]
    for n in names:
        if n.endswith("_nominal"):
            continue
        r = out["results"][n]
        pr = r[dets[0]]["n_pos"] / max(r[dets[0]]["n_steps"], 1)
        L.append(f"| {n} ({pr:.3f}) | " + " | ".join(_f(r[d]["auprc"]) for d in dets) + " |")
    L += ["", "Lead time over the state baseline (median of per-event differences, events both detect, steps):", "",
          "| scenario | " + " | ".join(dets) + " |", "|---|" + "---|" * len(dets)]
    for n in names:
        if n.endswith("_nominal"):
            continue
        r = out["lead_vs_state"][n]
        L.append(f"| {n} | " + " | ".join(f"{_f(r[d]['median_extra_steps'], '{:+.0f}')} ({r[d]['n_both']})"
                                          for d in dets) + " |")
    L += ["", "AUROC differences with 90% episode-bootstrap intervals (the stability channel is the logistic "
          "`stability` on rho(I+A), rho(A), Im, action-Jacobian radius and gap: no residual, no state):", ""]
    keys = list(next(iter(out["auroc_differences"].values()), {}))
    L += ["| scenario | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    for n, v in out["auroc_differences"].items():
        L.append(f"| {n} | " + " | ".join(f"{_f(v[k]['diff'], '{:+.3f}')} [{_f(v[k]['ci90'][0], '{:+.3f}')}, "
                                          f"{_f(v[k]['ci90'][1], '{:+.3f}')}]" for k in keys) + " |")
    L += ["", "Lead-time percentiles (p10 / median / p90, seconds) for the key detectors:", "",
          "| scenario | " + " | ".join(k for k in KEY_DETECTORS if k in dets) + " |",
          "|---|" + "---|" * len([k for k in KEY_DETECTORS if k in dets])]
    for n in names:
        if n.endswith("_nominal"):
            continue
        r = out["results"][n]
        L.append(f"| {n} | " + " | ".join(
            f"{_f(r[d]['lead']['p10_s'])} / {_f(r[d]['lead']['median_s'])} / {_f(r[d]['lead']['p90_s'])}"
            for d in KEY_DETECTORS if d in dets) + " |")
    L += ["", "Episodes (calibration / test: valid, failed):", ""]
    for n, s in out["scenarios"].items():
        L.append(f"- `{n}`: {s['description']}. Failure: {s['failure']}. Calibration {s['calibration']['valid']} "
                 f"valid, {s['calibration']['failed']} failed; test {s['test']['valid']} valid, {s['test']['failed']} "
                 f"failed (seeds {s['test']['seeds'][0]}–{s['test']['seeds'][1]}).")
    for k, v in out["skipped"].items():
        L.append(f"- `{k}`: skipped — {v}.")
    for f, v in (fam or {"pendulum": out}).items():
        ch = {k: c for k, c in v["calibration_notes"].items() if k != "thresholds"}
        L += ["", f"Windows chosen on calibration seeds ({f}): " + "; ".join(
            f"{k}: {c['chosen']['feature']}, k = {c['chosen']['k']}" for k, c in ch.items())]
    L.append("")
    return "\n".join(L) + "\n"


def write_config(cfg: EWConfig, out: dict, path: Path) -> None:
    """config/early_warning.yaml: calibrated detector parameters, with where they came from."""
    import yaml
    dets = out["detectors"]
    th = out["calibration_notes"]["thresholds"]
    body = {"model_id": out["model_id"], "far": cfg.far, "horizon": cfg.horizon,
            "recommended_detector": "salsa",
            "detectors": {}}
    for name, p in dets.items():
        p = _jsonable(dict(p))
        p["threshold"] = _jsonable(th[name].get("upright", p.get("threshold")))
        if "swingup" in th[name]:
            p["threshold_swingup"] = _jsonable(th[name]["swingup"])
        p["kreiss_every"] = int(cfg.kreiss_every)  # the features were computed so; the monitor must match
        body["detectors"][name] = p
    header = (f"# Early-warning detector defaults, calibrated by `python -m salsa_ros.tools.benchmark early-warning "
              f"--model {cfg.model}`\n"
              f"# on CALIBRATION seeds only ({cfg.n_cal} episodes per scenario; test seeds are disjoint), model_id "
              f"{out['model_id']}.\n"
              f"# threshold: {cfg.far:.0%} of nominal upright episodes alarm (threshold_swingup: the same over the "
              f"swing-up window).\n"
              f"# Scores are in each detector's own units (rho_persistence: rho(I+A); rho_a_persistence: rho(A); "
              f"logistic detectors: log-odds).\n"
              f"# For the monitor (config/pendulum.yaml): its built-in detector 'rho_persistence' (rho(I+A)) maps to\n"
              f"#   raise_threshold = detectors.rho_persistence.threshold, clear_threshold = the same, "
              f"raise_steps = k.\n"
              f"# Regenerated by the benchmark; results in {cfg.out}/early_warning.md.\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=120))


def plot_all(cfg: EWConfig, dets: list, notes: dict, test: dict, leads: dict, out_dir: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    by = {d.name: d for d in dets}
    names = [n for n in test if n != "pendulum_nominal"]
    key = [k for k in KEY_DETECTORS if k in by]
    nc = 3
    nr = int(math.ceil(len(names) / nc))
    # ROC curves
    fig, axes = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.8 * nr), squeeze=False)
    for ax, n in zip(axes.flat, names):
        nom = nominal_reference(test, n)
        for k in key:
            d = by[k]
            s = np.concatenate([d.score_batch(test[n].f), d.score_batch(nom.f)])
            ws = np.concatenate([test[n].ws, nom.ws])
            we = np.concatenate([test[n].we, nom.we])
            tf = np.concatenate([test[n].ep.t_fail, np.full(len(nom.ws), -1)])
            on = np.concatenate([test[n].ep.t_onset, np.full(len(nom.ws), -1)])
            m = M.window_mask(s.shape, ws, we)
            y = M.horizon_labels(s.shape, tf, cfg.horizon, on)
            if y[m].any() and not y[m].all():
                fpr, tpr, _ = M.roc_curve(s[m], y[m])
                ax.plot(fpr, tpr, label=f"{k} ({M.auroc(s[m], y[m]):.2f})", lw=1.2)
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_title(n, fontsize=9)
        ax.set_xlabel("false positive rate (steps)")
        ax.set_ylabel("true positive rate")
        ax.legend(fontsize=6, loc="lower right")
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out_dir / "early_warning_roc.png", dpi=110)
    plt.close(fig)
    # lead-time histograms
    fig, axes = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.2 * nr), squeeze=False)
    bins = np.arange(0, 301, 5) * S.DT
    for ax, n in zip(axes.flat, names):
        for k in ("salsa", "state", "action_diff"):
            lead = leads[(n, k)]
            lead = lead[np.isfinite(lead)] * S.DT
            if lead.size:
                ax.hist(lead, bins=bins, alpha=0.5, label=f"{k} (n={lead.size})")
        ax.set_title(n, fontsize=9)
        ax.set_xlabel("lead time (s)")
        ax.legend(fontsize=6)
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out_dir / "early_warning_lead_hist.png", dpi=110)
    plt.close(fig)
    # one example episode per scenario
    fig, axes = plt.subplots(2, len(names), figsize=(3.6 * len(names), 5.5), squeeze=False, sharex="col")
    for j, n in enumerate(names):
        ep = test[n].ep
        cand = np.flatnonzero(ep.failed)
        if cand.size == 0:
            axes[0, j].set_title(f"{n}: no failure")
            continue
        i = int(cand[0])
        T = ep.theta.shape[1]
        t = np.arange(T) * S.DT
        end = min(T, ep.t_fail[i] + 40)
        ax = axes[0, j]
        ax.plot(t[:end], ep.theta[i, :end], label="theta (true)")
        ax.axhline(S.FAIL_ANGLE, color="r", ls=":", lw=0.8)
        ax.axhline(-S.FAIL_ANGLE, color="r", ls=":", lw=0.8)
        ax.set_title(n, fontsize=9)
        ax.set_ylabel("theta (rad)")
        ax2 = axes[1, j]
        win = S.SCENARIOS[n].window
        for k, c in (("salsa", "C0"), ("state", "C1")):
            d = by[k]
            s = d.score_batch({kk: v[i:i + 1] for kk, v in test[n].f.items()})[0]
            thr = notes["thresholds"][k][win]
            if k == "state":  # rescale to the salsa axis for display: show alarms instead
                a = s > thr
                ax2.fill_between(t[:end], 0, 1, where=a[:end], color=c, alpha=0.2, transform=ax2.get_xaxis_transform(),
                                 label="state alarm")
            else:
                ax2.plot(t[:end], s[:end], color=c, label="salsa score (log-odds)")
                ax2.axhline(thr, color=c, ls="--", lw=0.8, label="salsa threshold")
        for a_ in (ax, ax2):
            a_.axvline(ep.t_fail[i] * S.DT, color="k", lw=1.0)
            if ep.t_onset[i] >= 0:
                a_.axvline(ep.t_onset[i] * S.DT, color="m", ls="--", lw=0.8)
            if ep.window_start[i] >= 0:
                a_.axvspan(0, ep.window_start[i] * S.DT, color="grey", alpha=0.1)
        ax2.set_xlabel("time (s)")
        ax2.legend(fontsize=6)
        ax.legend(fontsize=6)
    fig.suptitle("First failed test episode per scenario. Black: failure, magenta: fault onset, grey: not scored, "
                 "orange: state-baseline alarm, blue: salsa score and its 5%-FAR threshold", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / "early_warning_examples.png", dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="salsa-benchmark early-warning", description=__doc__.split("\n")[0])
    d = EWConfig()
    p.add_argument("--model", default=d.model, help="SALSA Pendulum model file")
    p.add_argument("--lander-model", default=d.lander_model, help="SALSA LunarLander-hover model file")
    p.add_argument("--cartpole-model", default=d.cartpole_model, help="SALSA continuous-CartPole model file")
    p.add_argument("--n-cal", type=int, default=d.n_cal, help="calibration episodes per scenario")
    p.add_argument("--n-test", type=int, default=d.n_test, help="test episodes per scenario")
    p.add_argument("--horizon", type=int, default=d.horizon, help="H (steps) for per-step labels")
    p.add_argument("--far", type=float, default=d.far, help="false-alarm rate for thresholds")
    p.add_argument("--kreiss-every", type=int, default=d.kreiss_every, help="Kreiss constant every N steps (0: off)")
    p.add_argument("--torque-noise", type=float, default=d.torque_noise, help="torque disturbance std (N m)")
    p.add_argument("--sensor-noise", type=float, default=d.sensor_noise, help="theta sensor noise std (rad)")
    p.add_argument("--seed-base", type=int, default=d.seed_base)
    p.add_argument("--scenarios", default=",".join(d.scenarios), help="comma-separated scenario names")
    p.add_argument("--out", default=d.out, help="output directory")
    p.add_argument("--config-out", default=d.config_out,
                   help="also write the calibration to this YAML (it always goes to OUT/early_warning.yaml)")
    p.add_argument("--write-config", action="store_true",
                   help="also write config/early_warning.yaml, the calibration the monitor reads by default")
    p.add_argument("--no-plots", action="store_true")
    a = p.parse_args(argv)
    scen = [s for s in a.scenarios.split(",") if s]
    bad = [s for s in scen if s not in S.SCENARIOS]
    if bad:
        p.error(f"unknown scenario(s) {bad}; known: {list(S.SCENARIOS)}")
    if any(S.SCENARIOS[n].env == "pendulum" for n in scen) and not Path(a.model).exists():
        p.error(f"model file {a.model} does not exist")
    cfg = EWConfig(model=a.model, lander_model=a.lander_model, cartpole_model=a.cartpole_model, n_cal=a.n_cal,
                   n_test=a.n_test, horizon=a.horizon,
                   far=a.far,
                   kreiss_every=a.kreiss_every, torque_noise=a.torque_noise, sensor_noise=a.sensor_noise,
                   seed_base=a.seed_base, scenarios=scen, out=a.out,
                   config_out="config/early_warning.yaml" if a.write_config else a.config_out, plots=not a.no_plots)
    run(cfg, log=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
