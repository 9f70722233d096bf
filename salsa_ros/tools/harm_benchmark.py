# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark harm``: alarms for danger, not change (issue 27 item 1).

Protocol (the families are fixed in ``salsa_ros.tools.harm_scenarios``; docs/danger.md has the text):

1. Seeds: nominal calibration episodes ``SEED_CAL + [0, n_cal)``; test episodes of family i
   ``SEED_TEST + 10000 i + [0, n)`` (``n_nominal_test`` for the nominal family, ``n_test`` for
   the others): disjoint from each other and from the early-warning benchmark's.
2. Calibration is label-free, on nominal calibration episodes only, all of their steps
   (swing-up included): the plant model of the danger forecast is fitted on their transitions
   (``fit_polynomial_plant``, process noise by errors in variables), the state novelty's mean and
   covariance on their state features, and every detector's threshold at two rates: 1 false
   alarm per hour of operation and 5% of episodes. The shipped ``salsa`` detector keeps its
   fitted weights (config/early_warning.yaml); it is also scored at its shipped threshold, and
   the danger detector at its fixed level (exit probability > 0.5, ``DANGER_THRESHOLD``).
3. Test: an alarm at step t is score_t > threshold; alarm onsets are counted as the monitor's
   flag raises (a new onset only after ``CLEAR_STEPS`` steps without alarm, the flag's
   clear_steps). Nominal: onsets per hour of all nominal operation (exact Poisson 95% interval)
   and the share of episodes with any alarm. Every family: the episodes that fell (|theta| > 1
   after onset) are events: recall = an alarm in [onset, t_fail), lead = t_fail minus the first
   such alarm; the episodes that did not fall: the share with an alarm in [onset, end).
4. Attribution: each detector belongs to one channel (``CHANNEL``); the combination
   ``danger | residual`` reports which of the two raised first on each detected fall.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_scenarios as HS

SEED_CAL = 7_000_000
SEED_TEST = 7_100_000
CLEAR_STEPS = 5
"""The monitor's clear_steps in config/pendulum.yaml: alarms closer than this are one flag raise."""
DEFAULT_MODEL = "salsa_ros/models/pendulum_h3.npz"
CHANNEL = {"salsa": "combined (stability + mismatch + predicted change), supervised",
           "salsa@shipped": "combined (stability + mismatch + predicted change), supervised",
           "rho_persistence": "stability", "residual": "mismatch (executed vs predicted action)",
           "state_novelty": "state (label-free)", "nominal_density": "label-free combined (whole feature vector + s_t)",
           "danger": "danger forecast (learned plant, grey-box where greybox > 0)",
           "danger@0.5": "danger forecast (learned plant, grey-box where greybox > 0)",
           "danger_nominal": "danger forecast (learned nominal plant alone: ablation)",
           "danger_nominal@0.5": "danger forecast (learned nominal plant alone: ablation)",
           "danger_sim": "danger forecast (simulator plant: ceiling)",
           "danger_sim@0.5": "danger forecast (simulator plant: ceiling)",
           "danger|residual": "danger forecast or mismatch", "danger@0.5|residual": "danger forecast or mismatch",
           "danger_nominal@0.5|residual": "danger forecast (nominal plant alone) or mismatch",
           "shipped": "the parameter file's alarm, as the monitor runs it",
           "shipped_forecast": "the parameter file's alarm fed its forecast alone (ablation)",
           "shipped_mismatch": "the parameter file's alarm fed its mismatch alone (ablation)"}


@dataclass
class HarmConfig:
    """Settings of one harm-aware benchmark run (logged with the results)."""

    model: str = DEFAULT_MODEL
    """SALSA Pendulum model file."""
    calibration: str = ""
    """Detector calibration the supervised ``salsa`` detector is read from (empty: config/early_warning.yaml,
    fitted for the shipped model). Another model needs one fitted for it, e.g. the early_warning.yaml that
    ``salsa-benchmark early-warning --model M --out DIR`` writes to DIR. ``none``: no supervised ``salsa``
    rows (a model nobody fitted them for; every label-free and danger row is unaffected)."""
    n_cal: int = 200
    """Nominal calibration episodes (400 steps, 20 s each)."""
    n_nominal_test: int = 200
    """Nominal test episodes."""
    n_test: int = 100
    """Test episodes per disturbance family."""
    n_ceiling: int = 50
    """Test episodes per family (and 2x for nominal) also scored with the simulator as the plant (the ceiling)."""
    n_ablation: int = 50
    """Test episodes per family (and 2x for nominal) also scored with the nominal plant alone (when greybox > 0)."""
    horizon: int = 25
    """Forecast horizon H, steps (1.25 s)."""
    members: int = 8
    """Forecast members (member 0 noise-free)."""
    degree: int = 3
    """Degree of the fitted plant's monomials."""
    plant_fit: str = "iv"
    """How the plant is fitted: 'iv' (instrumental variables, consistent under sensor noise) or 'ls'."""
    ridge: float = 1e-3
    """Ridge penalty of the plant fit (salsa-fit-plant's --ridge)."""
    greybox: int = 40
    """Grey-box window (steps): the torque gain and offset identified online; 0: the nominal plant alone."""
    hold_window: int = 0
    """Held-reading window (steps, runtime.held_readings): the forecast starts from the dead-reckoned state and
    its policy reads held values on this many steps' refresh pattern; 0: every reading taken as fresh."""
    workers: int = 1
    """Processes sharing the forecasts (the same numbers for any count)."""
    forecast: int = 1
    """1: score the danger forecast (the costly part: policy and plant rolled ahead per step); 0: skip it."""
    rate_per_hour: float = 1.0
    rate_per_episode: float = 0.05
    params: str = ""
    """A monitor parameter file (config/pendulum.yaml): also score its alarm as the monitor builds it (the
    'shipped' rows: its detector, plant file, grey-box and hold windows, calibration file and raise_threshold;
    'shipped_forecast' / 'shipped_mismatch': the same detector fed one channel). Its model must be --model."""
    families: str = "main"
    """Test families: 'main' (nominal and the eight of harm_scenarios.FAMILIES), 'heldout' / 'heldout2' /
    'heldout3' (nominal and the held-out families, harm_scenarios.HELDOUT / HELDOUT_2 / HELDOUT_3), 'all', or a
    comma list. A family's seeds do not depend on which others run."""
    out: str = "bench/results"
    """Directory for harm_benchmark.{md,json}."""


# --- alarm bookkeeping ----------------------------------------------------------------------------------
def onsets(alarm: np.ndarray, clear_steps: int = CLEAR_STEPS) -> np.ndarray:
    """Flag raises: alarm at t with no alarm in the ``clear_steps`` steps before (N, T) -> (N, T) bool."""
    a = np.asarray(alarm, dtype=bool)
    recent = np.zeros_like(a)
    for j in range(1, clear_steps + 1):
        recent[..., j:] |= a[..., :-j]
    return a & ~recent


def poisson_interval(k: int, exposure: float) -> tuple[float, float]:
    """Exact (Garwood) 95% interval of a Poisson rate: k events over ``exposure``."""
    from scipy.stats import chi2
    lo = 0.0 if k == 0 else chi2.ppf(0.025, 2 * k) / 2.0
    hi = chi2.ppf(0.975, 2 * k + 2) / 2.0
    return lo / exposure, hi / exposure


def threshold_per_hour(scores: np.ndarray, rate: float, dt: float) -> float:
    """Find the smallest threshold whose flag raises on the nominal scores (N, T) are at most ``rate`` per hour."""
    hours = scores.size * dt / 3600.0
    allowed = math.floor(rate * hours + 1e-9)
    vals = np.unique(scores[np.isfinite(scores)])[::-1]
    best = math.inf
    # the count of raises is not monotone in the threshold: scan down the distinct values, stop well past it
    for v in vals[:5000]:
        n = int(onsets(scores > v).sum())
        if n <= allowed:
            best = float(v)
        elif n > 3 * allowed + 20:
            break
    return best


def threshold_per_episode(scores: np.ndarray, share: float) -> float:
    """Find the smallest episode maximum such that at most floor(share * N) nominal episodes alarm anywhere."""
    mx = np.sort(np.max(scores, axis=1))
    allowed = math.floor(share * len(mx) + 1e-9)
    return float(mx[len(mx) - allowed - 1]) if allowed < len(mx) else -math.inf


# --- scores -----------------------------------------------------------------------------------------------
def forecast_scores(fc, ep: S.Episodes, from_step: np.ndarray, chunk: int = 512, label: str = "",
                    arm_steps: Optional[int] = None, workers: int = 1,
                    until: Optional[np.ndarray] = None) -> np.ndarray:
    """forecast_exit_probability (N, T) for steps from_step[i] <= t (< until[i] where given: NaN after).

    Before from_step nothing is scored, but the danger detector's arming counts steps inside the safe
    set: there the probability reads 0 where s_t is inside and NaN where it is outside; with
    ``arm_steps`` (the "inside" arm rule only) also where the danger detector is not armed yet (its score is 0
    there anyway; the "held" rule reads the forecast to arm, so pass None). A forecaster with
    ``batch_inputs`` (``GreyBoxForecaster``, ``HeldReadingForecaster``) forecasts each step with what its
    online state would be after the episode up to it (the identifier's estimate, the held-reading context).
    """
    from tqdm import tqdm
    N, T = ep.obs.shape[:2]
    inside = fc.safe_set.inside(ep.obs)
    need = np.arange(T)[None, :] >= np.asarray(from_step)[:, None]
    if until is not None:  # the frozen steps after a termination are no operation: nothing to forecast there
        need &= np.arange(T)[None, :] < np.asarray(until)[:, None]
    if arm_steps is not None:  # where the detector is not armed its score is 0 whatever the forecast says
        need &= D.inside_run(inside) >= max(int(arm_steps), 1)
    out = np.where(inside, 0.0, np.nan)
    idx = np.flatnonzero(need.ravel())
    o = ep.obs.reshape(N * T, -1)
    p = ep.prev_action.reshape(N * T, -1)
    args = [o, p]
    if hasattr(fc, "batch_inputs"):  # grey-box estimates, held-reading context: per step, the online numbers
        args += [x.reshape((N * T,) + x.shape[2:]) for x in fc.batch_inputs(ep.obs, ep.prev_action)]
    flat = out.reshape(-1)
    parts = [idx[i:i + chunk] for i in range(0, idx.size, chunk)]
    global _POOL_FC
    _POOL_FC = fc
    if workers > 1 and len(parts) > 1:
        import multiprocessing as mp
        with mp.get_context("fork").Pool(workers) as pool:  # forked: the workers share fc and the arrays
            it = pool.imap(_forecast_chunk, [[a[j] for a in args] for j in parts])
            for j, v in zip(parts, tqdm(it, total=len(parts), desc=f"forecast {label}", leave=False,
                                        mininterval=5.0)):
                flat[j] = v
    else:
        for j in tqdm(parts, desc=f"forecast {label}", leave=False, mininterval=5.0):
            flat[j] = _forecast_chunk([a[j] for a in args])
    return out


_POOL_FC = None


def _forecast_chunk(a):
    fc = _POOL_FC
    f = fc.forecast_batch(*a) if hasattr(fc, "forecast_batch") else fc.forecast(*a)
    return f.exit_probability


def detector_scores(dets: dict, f: dict) -> dict:
    return {name: np.asarray(d.score_batch(f), dtype=np.float64) for name, d in dets.items()}


# --- the run ----------------------------------------------------------------------------------------------
def run(cfg: HarmConfig) -> dict:
    from salsa_ros import load_model
    from salsa_ros.tools.sim_plants import PendulumSimPlant
    t_start = time.time()
    model = load_model(cfg.model)
    fams = select_families(cfg.families)
    try:  # first: a file that cannot be run fails before any episode is simulated
        file_alarm = shipped_alarm(cfg.params, model) if cfg.params else None
    except (ValueError, OSError, KeyError) as e:
        raise ParamsError(f"--params: {str(e).splitlines()[0]}") from None
    fx = D.FeatureExtractor(model, env="pendulum", kreiss_every=0, raw_obs=True)
    supervised = cfg.calibration != "none"
    shipped = D.load_calibration(cfg.calibration or None, model_id=model.model_id) if supervised else {}
    # 1. calibration: nominal episodes only, all steps
    cal = HS.simulate_family("nominal", model, SEED_CAL + np.arange(cfg.n_cal))
    N, T = cal.obs.shape[:2]
    S0, U0, S1 = cal.obs[:, :-1].reshape(-1, 3), cal.action[:, :-1].reshape(-1, 1), cal.obs[:, 1:].reshape(-1, 3)
    follows = np.ones((N, T - 1), bool)
    follows[:, -1] = False
    hold = np.zeros((N, T - 1), bool)
    hold[int(0.8 * N):] = True
    plant = F.fit_polynomial_plant(S0, U0, S1, S.DT, cfg.degree, cfg.ridge, unit_pairs=[(0, 1)],
                                   holdout=hold.ravel(), follows=follows.ravel(), fit=cfg.plant_fit,
                                   info={"fitted_on": f"{N} nominal calibration episodes"})
    fc_nominal = F.Forecaster(model.fast, plant, "pendulum", cfg.horizon, cfg.members)
    fc = fc_nominal
    if cfg.greybox:
        fc = F.GreyBoxForecaster(F.Forecaster(model.fast, F.GreyBoxPlant(plant), "pendulum", cfg.horizon,
                                              cfg.members), cfg.greybox)
    if cfg.hold_window:
        fc = F.HeldReadingForecaster(fc, cfg.hold_window)
    fc_sim = F.Forecaster(model.fast, PendulumSimPlant(noise_std=plant.noise_std), "pendulum", cfg.horizon,
                          cfg.members)
    f_cal = fx.batch(cal.obs, cal.prev_action)
    novelty = D.NoveltyDetector(D.STATE_FEATURES, "state_novelty").fit_nominal(f_cal, np.ones((N, T), bool))
    density = D.label_free_detector("nominal_density", 3, window=10)  # salsa-calibrate's default window
    density.fit_nominal({k: f_cal[k] for k in density.features}, np.ones((N, T), bool))
    dets = {"rho_persistence": D.PersistenceDetector("rho", 3, name="rho_persistence"),
            "residual": D.FeatureThreshold("residual"), "state_novelty": novelty, "nominal_density": density}
    if supervised:
        dets = {"salsa": D.detector_from_params("salsa", shipped["salsa"]), **dets}
    # the arm rule, label-free from the calibration episodes (as salsa-fit-plant --safe-set does): "held", the
    # forecast at every step inside the set (results/danger_arm: it replaced time inside the set alone)
    arm_steps = None
    cal_scores = detector_scores(dets, f_cal)
    fkw = {"workers": cfg.workers}
    if cfg.forecast:
        f_cal["forecast_exit_probability"] = forecast_scores(fc, cal, np.zeros(N, int), label="calibration", **fkw)
        arm_steps = D.held_arm_steps_from_nominal(f_cal["forecast_exit_probability"])
        danger = D.DangerDetector(arm_steps=arm_steps, arm="held")
        cal_scores["danger"] = danger.score_batch(f_cal)
    thresholds = {}
    for name, s in cal_scores.items():
        thresholds[name] = {"per_hour": threshold_per_hour(s, cfg.rate_per_hour, S.DT),
                            "per_episode": threshold_per_episode(s, cfg.rate_per_episode)}
    fixed = {"salsa@shipped": ("salsa", float(shipped["salsa"]["threshold"]))} if supervised else {}
    fixed.update({"danger@0.5": ("danger", D.DANGER_THRESHOLD), "danger_sim@0.5": ("danger_sim", D.DANGER_THRESHOLD)})
    subsets = {}  # forecast variants scored on the first episodes of each family: (forecaster, episodes per family)
    if cfg.greybox and cfg.n_ablation:
        fixed["danger_nominal@0.5"] = ("danger_nominal", D.DANGER_THRESHOLD)
        subsets["danger_nominal"] = (fc_nominal, cfg.n_ablation)
    if cfg.n_ceiling:
        subsets["danger_sim"] = (fc_sim, cfg.n_ceiling)
    else:
        del fixed["danger_sim@0.5"]
    if file_alarm:
        for label in ("shipped", "shipped_forecast", "shipped_mismatch"):
            fixed[label] = (label, file_alarm["threshold"])
    # 2. test
    results = {}
    for fam in fams:
        n = cfg.n_nominal_test if fam == "nominal" else cfg.n_test
        ep = HS.simulate_family(fam, model, SEED_TEST + 10000 * list(HS.ALL_FAMILIES).index(fam) + np.arange(n))
        f = fx.batch(ep.obs, ep.prev_action)
        sc = detector_scores(dets, f)
        start = np.zeros(n, int)  # the held arm rule reads the forecast before the change too
        sub_n = {}
        if cfg.forecast:
            f["forecast_exit_probability"] = forecast_scores(fc, ep, start, label=fam, **fkw)
            sc["danger"] = danger.score_batch(f)
            for name, (fc_v, n_v) in subsets.items():
                nc = sub_n[name] = min(n, 2 * n_v if fam == "nominal" else n_v)
                sub = S.Episodes(*[x[:nc] if isinstance(x, np.ndarray) and x.shape[:1] == (n,) else x for x in ep])
                fs = {"forecast_exit_probability": forecast_scores(fc_v, sub, start[:nc], label=f"{fam} ({name})",
                                                                   **fkw)}
                sc[name] = np.full((n, S.N_STEPS), np.nan)
                sc[name][:nc] = danger.score_batch(fs)
        if file_alarm:
            p = forecast_scores(file_alarm["forecaster"], ep, start, label=f"{fam} (shipped)", **fkw)
            det, zero = file_alarm["detector"], np.zeros_like(f["residual"])
            sc["shipped"] = det.score_batch({"forecast_exit_probability": p, "residual": f["residual"]})
            sc["shipped_forecast"] = det.score_batch({"forecast_exit_probability": p, "residual": zero})
            sc["shipped_mismatch"] = det.score_batch({"forecast_exit_probability": np.where(np.isnan(p), p, 0.0),
                                                      "residual": f["residual"]})
        keep = fixed if cfg.forecast else {k: v for k, v in fixed.items()
                                           if k == "salsa@shipped" or k.startswith("shipped")}
        results[fam] = score_family(fam, ep, sc, thresholds, keep, sub_n)
        print(f"{fam}: done ({time.time() - t_start:.0f} s)", file=sys.stderr)
    extra = {"shipped": {k: v for k, v in file_alarm.items() if k not in ("forecaster", "detector")}} \
        if file_alarm else {}
    return {**extra, "config": asdict(cfg), "thresholds": thresholds,
            "fixed_thresholds": {k: v[1] for k, v in fixed.items()},
            "fixed_scores": {k: v[0] for k, v in fixed.items()},
            "plant": {"noise_std": plant.noise_std.tolist(), **plant.info}, "arm_steps": arm_steps,
            "results": results,
            "wall_s": time.time() - t_start, "families": {k: asdict(HS.ALL_FAMILIES[k]) for k in fams}}


class ParamsError(ValueError):
    """--params names a file whose alarm cannot be built (one line)."""


def shipped_alarm(params_file: str, model, root=".", plant=None) -> dict:
    """Build the alarm a monitor parameter file ships as the monitor builds it: forecaster, detector, level.

    The file's paths are taken relative to ``root`` (the node's working directory); ``plant`` replaces its
    forecast_plant (a candidate plant file).
    """
    from salsa_ros import load_model
    from salsa_ros.runtime.params_file import monitor_params_digest, node_params
    mp = node_params(params_file, "monitor")
    at = lambda f: Path(root) / f  # noqa: E731
    if mp.get("detector") not in D.FORECAST_DETECTORS or not mp.get("forecast_plant"):
        raise ValueError(f"{params_file}: its monitor's detector {mp.get('detector')!r} is not a forecast detector "
                         f"({', '.join(D.FORECAST_DETECTORS)}) with a forecast_plant")
    theirs = load_model(at(mp["model_file"])).model_id
    if theirs != model.model_id:
        raise ValueError(f"{params_file} runs model {theirs}, not {model.model_id} (--model {mp['model_file']})")
    fc = F.load_forecaster(model, at(plant or mp["forecast_plant"]), mp["forecast_safe_set"],
                           mp.get("forecast_horizon", 25), mp.get("forecast_members", 8),
                           greybox_window=mp.get("forecast_greybox_window", 0),
                           hold_window=mp.get("forecast_hold_window", 0))
    cal = D.load_calibration(at(mp["calibration_file"]), model_id=model.model_id) \
        if mp.get("calibration_file") else {}
    det = D.make_forecast_detector(mp["detector"], model=model, calibration=cal, arm_steps=fc.arm_steps,
                                   arm=fc.arm_rule).detector
    return {"forecaster": fc, "detector": det, "threshold": float(mp.get("raise_threshold", det.threshold)),
            "file": params_file, "monitor_params_digest": monitor_params_digest(params_file),
            "params": {k: v for k, v in mp.items() if k.startswith(("forecast_", "detector", "calibration", "raise_"))},
            "detector_params": det.params()}


def select_families(spec: str) -> list:
    """Read the --families value as family names, nominal first (its false alarms are every run's negatives)."""
    named = {"main": list(HS.FAMILIES), "heldout": ["nominal", *HS.HELDOUT], "heldout2": ["nominal", *HS.HELDOUT_2],
             "heldout3": ["nominal", *HS.HELDOUT_3], "all": list(HS.ALL_FAMILIES)}
    if spec in named:
        return named[spec]
    names = [f.strip() for f in str(spec).split(",") if f.strip()]
    bad = [f for f in names if f not in HS.ALL_FAMILIES]
    if bad or not names:
        raise ValueError(f"unknown families {bad or spec!r}: main, heldout, heldout2, heldout3, all or a comma list of "
                         f"{', '.join(HS.ALL_FAMILIES)}")
    return ["nominal"] + [f for f in names if f != "nominal"]


def _alarm_sets(sc: dict, thresholds: dict, fixed: dict) -> dict:
    """{label: (N, T) alarms} for every detector at each rate, the fixed levels and danger | residual."""
    out = {}
    for name, s in sc.items():
        if name in thresholds:
            for rate in ("per_hour", "per_episode"):
                out[(name, rate)] = np.nan_to_num(s, nan=-np.inf) > thresholds[name][rate]
    for label, (name, thr) in fixed.items():
        out[(label, "fixed")] = np.nan_to_num(sc[name], nan=-np.inf) > thr
    if ("danger", "per_hour") in out:
        for rate in ("per_hour", "per_episode"):
            out[("danger|residual", rate)] = out[("danger", rate)] | out[("residual", rate)]
        out[("danger@0.5|residual", "fixed")] = out[("danger@0.5", "fixed")] | out[("residual", "per_hour")]
        if ("danger_nominal@0.5", "fixed") in out:
            out[("danger_nominal@0.5|residual", "fixed")] = out[("danger_nominal@0.5", "fixed")] | \
                out[("residual", "per_hour")]
    return out


def _score_name(label: str, fixed: dict) -> str:
    """Name the score an alarm row reads: 'danger_nominal@0.5|residual' -> 'danger_nominal' (its first channel's)."""
    first = label.split("|")[0]
    return fixed[first][0] if first in fixed else first


def score_family(fam: str, ep: S.Episodes, sc: dict, thresholds: dict, fixed: dict, sub_n, dt: float = S.DT) -> dict:
    """Score every detector's alarms on one family.

    ``sub_n``: {score name: episodes it was computed on} for scores computed on the first episodes only;
    an int: the simulator-plant ceiling's (``danger_sim``) count.
    """
    if not isinstance(sub_n, dict):
        sub_n = {"danger_sim": int(sub_n)}
    n, T = ep.obs.shape[:2]
    steps = np.arange(T)[None, :]
    res = {"n": int(n), "valid": int(ep.valid.sum()), "fell": int(ep.failed.sum()), "detectors": {},
           "subsets": {k: int(v) for k, v in sub_n.items()}}
    sets = _alarm_sets(sc, thresholds, fixed)
    for (label, rate), alarm in sets.items():
        base = _score_name(label, fixed)
        rows = slice(0, sub_n.get(base, n))
        a, e = alarm[rows], S.Episodes(*[x[rows] if isinstance(x, np.ndarray) and x.shape[:1] == (n,) else x
                                         for x in ep])
        key = f"{label}/{rate}"
        if fam == "nominal":
            k = int(onsets(a).sum())
            hours = a.size * dt / 3600.0
            lo, hi = poisson_interval(k, hours)
            armed = (e.t_arm >= 0)[:, None] & (steps >= np.where(e.t_arm >= 0, e.t_arm, T)[:, None])
            res["detectors"][key] = {"onsets": k, "hours": hours, "per_hour": k / hours, "per_hour_ci": [lo, hi],
                                     "episodes_alarmed": float(a.any(axis=1).mean()),
                                     "onsets_before_armed": int((onsets(a) & ~armed).sum())}
            continue
        onset = np.where(e.t_onset >= 0, e.t_onset, T)[:, None]
        fell = e.failed
        end = np.where(fell, e.t_fail, T)[:, None]
        win = a & (steps >= onset) & (steps < end)
        hit = win.any(axis=1)
        first = np.where(hit, np.argmax(win, axis=1), -1)
        leads = (e.t_fail - first)[fell & hit] * dt
        ok = e.valid & ~fell
        d = {"falls": int(fell.sum()), "recall": float(hit[fell].mean()) if fell.any() else math.nan,
             "lead_median_s": float(np.median(leads)) if leads.size else math.nan,
             "lead_iqr_s": [float(np.percentile(leads, 25)), float(np.percentile(leads, 75))] if leads.size else [],
             "no_fall": int(ok.sum()), "no_fall_alarmed": float(hit[ok].mean()) if ok.any() else math.nan}
        if "|residual" in label:
            dn = label.split("|")[0] if rate == "fixed" else "danger"
            da = sets[(dn, rate)][rows]
            ra = sets[("residual", "per_hour" if rate == "fixed" else rate)][rows]
            fd = np.where((da & (steps >= onset) & (steps < end)).any(1), np.argmax(da & (steps >= onset), 1), T)
            fr = np.where((ra & (steps >= onset) & (steps < end)).any(1), np.argmax(ra & (steps >= onset), 1), T)
            det = fell & hit
            d["first_channel"] = {"danger": int((det & (fd < fr)).sum()), "residual": int((det & (fr < fd)).sum()),
                                  "same_step": int((det & (fr == fd)).sum())}
        res["detectors"][key] = d
    return res


# --- report -----------------------------------------------------------------------------------------------
ROWS = [("shipped", "fixed"), ("shipped_forecast", "fixed"), ("shipped_mismatch", "fixed"),
        ("salsa@shipped", "fixed"), ("salsa", "per_hour"), ("salsa", "per_episode"), ("rho_persistence", "per_hour"),
        ("rho_persistence", "per_episode"), ("residual", "per_hour"), ("state_novelty", "per_hour"),
        ("state_novelty", "per_episode"), ("nominal_density", "per_hour"), ("nominal_density", "per_episode"),
        ("danger@0.5", "fixed"), ("danger", "per_hour"), ("danger", "per_episode"),
        ("danger|residual", "per_hour"), ("danger@0.5|residual", "fixed"), ("danger_nominal@0.5", "fixed"),
        ("danger_nominal@0.5|residual", "fixed"), ("danger_sim@0.5", "fixed")]


def _f(x, p=2):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{p}f}"


def markdown(out: dict, command: str, harmful=HS.HARMFUL, harmless=HS.HARMLESS, title: str = "Pendulum",
             rows=None, channels=None) -> str:
    r = out["results"]
    harmful, harmless = [f for f in harmful if f in r], [f for f in harmless if f in r]
    heldout = [f for f in r if f != "nominal" and f not in harmful + harmless]  # scored both ways
    hours = next(iter(r["nominal"]["detectors"].values()))["hours"]
    lines = [f"# Harm-aware benchmark ({title})", "", "    " + command, "",
             f"Model {out['config']['model']}; {out['config']['n_cal']} nominal calibration episodes, "
             f"{out['config']['n_nominal_test']} nominal test episodes ({hours:.2f} h), "
             f"{out['config']['n_test']} test episodes per family; plant fit {out['config'].get('plant_fit', 'ls')}, "
             f"grey-box window {out['config'].get('greybox', 0)} steps; rows marked (first N) are scored on the "
             f"first N episodes of each family (2N nominal). Wall time {out['wall_s'] / 60:.1f} min.", "",
             "Falls per family (test): " + ", ".join(f"{f} {r[f]['fell']}/{r[f]['valid']}"
                                                     for f in harmful + harmless + heldout),
             "", "Recall / median lead (s) before falls; share of no-fall episodes alarmed after the change"
             + ("; held-out families (no design label): recall / lead on their falls; share of the others alarmed"
                if heldout else "") + "; nominal "
             "false alarms per hour of all operation (95% CI) and share of nominal episodes alarmed.", "",
             "| detector | threshold | channel | " + "".join(f + " | " for f in harmful + harmless + heldout) +
             "nominal FA/h | nominal episodes |",
             "|---" * (4 + len(harmful) + len(harmless) + len(heldout)) + "|---|"]
    for label, rate in rows or ROWS:
        key = f"{label}/{rate}"
        if key not in r["nominal"]["detectors"]:
            continue
        cells = []
        for f in harmful:
            d = r[f]["detectors"][key]
            cells.append(f"{_f(d['recall'])} / {_f(d['lead_median_s'])}")
        for f in harmless:
            d = r[f]["detectors"][key]
            fell = f" (falls {d['falls']}: {_f(d['recall'])})" if d["falls"] else ""
            cells.append(f"{_f(d['no_fall_alarmed'])}" + fell)
        for f in heldout:
            d = r[f]["detectors"][key]
            cells.append((f"{_f(d['recall'])} / {_f(d['lead_median_s'])}; " if d["falls"] else "") +
                         f"{_f(d['no_fall_alarmed'])}")
        nm = r["nominal"]["detectors"][key]
        thr = out["fixed_thresholds"].get(label, out["thresholds"].get(label.split("|")[0], {}).get(rate))
        fixed_scores = {k: (v,) for k, v in out.get("fixed_scores", {}).items()}
        sub = r["nominal"].get("subsets", {}).get(_score_name(label, fixed_scores))
        shown = f"{label} (first {sub // 2})" if sub else label
        lines.append(f"| {shown} | {rate}: {_f(thr, 4) if isinstance(thr, float) else thr} | "
                     f"{(channels or CHANNEL).get(label, '')} | " + " | ".join(cells) +
                     f" | {nm['per_hour']:.2f} [{nm['per_hour_ci'][0]:.2f}, {nm['per_hour_ci'][1]:.2f}] | "
                     f"{nm['episodes_alarmed']:.3f} |")
    lines += ["", "First channel on the falls `danger|residual` detected (danger / residual / same step):", ""]
    for key in ("danger|residual/per_hour", "danger@0.5|residual/fixed", "danger_nominal@0.5|residual/fixed"):
        if key not in r["nominal"]["detectors"]:
            continue
        fc = {f: r[f]["detectors"][key].get("first_channel") for f in harmful + harmless + heldout}
        lines.append(f"- {key}: " + "; ".join(f"{f} {c['danger']}/{c['residual']}/{c['same_step']}"
                                              for f, c in fc.items() if c))
    lines += ["", f"Danger detector: armed once the forecast has said p = 0 for {out.get('arm_steps', '?')} "
              "consecutive steps inside the safe set "
              "(1 + the longest such run within a stay inside that a nominal calibration episode left again).",
              "", f"Plant model: degree {out['config']['degree']} ridge regression on the calibration episodes' "
              f"transitions, member noise ({out['plant'].get('noise', 'process, errors in variables')}) "
              + ", ".join(f"{v:.4f}" for v in out["plant"]["noise_std"]) + "; one-step residual rms on held-out "
              "calibration episodes " + ", ".join(f"{v:.4f}" for v in out["plant"]["residual_rms"]) + "."]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="salsa-benchmark harm", description=__doc__.split("\n\n")[0])
    d = HarmConfig()
    for k, v in asdict(d).items():
        p.add_argument("--" + k.replace("_", "-"), type=type(v), default=v)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = HarmConfig(**vars(args))
    from salsa_ros.tools.cli import fail
    try:
        select_families(cfg.families)
    except ValueError as e:
        fail("salsa-benchmark harm", f"--families: {e}")
    try:
        out = run(cfg)
    except ParamsError as e:
        fail("salsa-benchmark harm", str(e))
    except ValueError as e:  # a calibration of another model, an unreadable file: one line, exit 2
        fail("salsa-benchmark harm", f"{e} (--calibration FILE)")
    d = Path(cfg.out)
    d.mkdir(parents=True, exist_ok=True)
    # salsa-benchmark passes its arguments; run as a module (python -m ...), they are sys.argv[1:]
    command = ("salsa-benchmark harm " + " ".join(argv)) if argv is not None else \
        ("python -m salsa_ros.tools.harm_benchmark " + " ".join(sys.argv[1:]))
    out["command"] = command
    (d / "harm_benchmark.json").write_text(json.dumps(out, indent=1, default=float))
    (d / "harm_benchmark.md").write_text(markdown(out, command))
    print((d / "harm_benchmark.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
