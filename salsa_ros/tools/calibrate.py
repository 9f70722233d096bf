# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-calibrate: alarm thresholds from recordings of nominal operation, at the false-alarm rate you name.

Usage::

    salsa-calibrate MODEL RECORDING... --rate-per-hour R [--detector D] --out FILE
    salsa-calibrate MODEL RECORDING... --rate-per-episode P [--detector D] --out FILE
    python -m salsa_ros.tools.calibrate ...

A RECORDING is the monitor's own MCAP recording (``record_path``), a rosbag2 bag (mcap or sqlite3) that any
tool wrote (topics and fields as salsa-analyze takes them: ``--obs-topic``, ``--action-topic``, ...), or
logged arrays: ``.npz`` or ``.csv`` with configurable keys (``--obs-key``, ``--action-key``,
``--episode-key``; a 3-D ``obs`` array is (episode, step, dim)).

What it does, in order (docs/calibration.md has the file's schema and the rules):

1. Reads every recording, checks it against the model (model id where the recording names one, observation
   and action dimensions) and counts its gaps: steps missing from step tags, observations the monitor did
   not evaluate, steps without a recorded a_{t-1}.
2. Replays each episode through the monitor's own feature path (``runtime.detectors.FeatureExtractor``: one
   batched kernel pass with the executed actions, exactly the numbers ``MonitorDetector`` computes online).
3. Holds out whole episodes (or whole recordings), fits each detector label-free on the rest (nominal
   operation only: no failure examples; a fitted detector on FIT_SHARE of them, its threshold set on the
   others with that same fit), and sets its threshold so that the monitor's flag, run as the
   monitor runs it (``RiskFlag``: raise after ``raise_steps`` steps above, clear after ``clear_steps``
   below), raises at most the requested rate: alarm onsets per hour of operation (steps x dt), or the share
   of episodes with an alarm.
4. Counts the flag's onsets on the held-out part and reports the achieved rate with an exact 95% interval
   (Poisson for a rate per hour, Clopper-Pearson for a share of episodes).
5. Writes the calibration file (versioned, tied to the model id; ``load_calibration`` / ``make_detector``
   read it) and prints the monitor parameters that use it.

It refuses in one line (exit 2) when the data are too short to calibrate and test the rate asked (each
part must expect at least MIN_EXPECTED alarms at that rate), when a recording was made for another model
or has other dimensions, and when a recording cannot be read.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import math
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime import detectors as D
from salsa_ros.runtime.forecast import forecast_episodes
from salsa_ros.runtime.risk import RiskConfig

SCHEMA = "salsa_ros/calibration"
VERSION = 1
"""Version of the calibration file's schema (docs/calibration.md); ``load_calibration`` refuses newer ones."""
MIN_EXPECTED = 3
"""Each part (calibration and hold-out) must expect at least this many alarms at the requested rate. With
fewer, the threshold is an extrapolation beyond the data and no count on the hold-out could contradict the
rate (P(0 alarms | 3 expected) = 0.05: seeing none is evidence against the rate at the 5% level)."""
DEFAULT_DETECTOR = "nominal_density"
RESIDUAL_MIN_THRESHOLD = 1e-6
"""Lowest residual threshold (action units): below it the residual is rounding, and the flag must be able to
clear (a score of exactly 0 is never below a threshold of 0)."""
PARAM_RANGE = (-100.0, 100.0)
"""The monitor node's raise_threshold / clear_threshold parameter range."""
CHUNK_STEPS = 50_000
"""Padded steps replayed per kernel batch (memory, and the progress bar's unit)."""


class CalibrateError(ValueError):
    """A one-line reason why the calibration cannot be made."""


# =========================================================================================================
# reading recordings
# =========================================================================================================
@dataclass
class Episode:
    """One episode of nominal operation as the monitor saw it."""

    recording: int
    """Index of its recording."""
    name: str
    obs: np.ndarray
    """s_t, (T, n)."""
    prev: np.ndarray
    """Executed a_{t-1}, (T, m) (the model's reset action at the episode's first step)."""
    dt: Optional[float]
    extra: dict = field(default_factory=dict)
    """Per-step features recorded with the episode, (T,) each: forecast_exit_probability from the monitor's
    reports (the danger forecast as the monitor computed it)."""

    @property
    def steps(self) -> int:
        return int(self.obs.shape[0])


@dataclass
class Recording:
    path: str
    kind: str
    """mcap | bag | npz | csv."""
    episodes: list
    dt: Optional[float]
    dt_source: str
    model_id: Optional[str]
    gaps: dict = field(default_factory=dict)
    """missing_steps (step tags that never came), unevaluated (observations without a monitor report),
    missing_prev_action (steps after the first with no a_{t-1} recorded: the latest one stands in)."""

    @property
    def steps(self) -> int:
        return sum(e.steps for e in self.episodes)


def _fail_dims(path, what: str, got: int, want: int, model, flag: str) -> None:
    if got != want:
        raise CalibrateError(f"{path}: {what} vectors have {got} components, model {model.model_id} expects "
                             f"{want}; pick components with {flag}")


def _split_episodes(rec_i: int, path: str, obs, prev, ep, model, dt, extra=None) -> list:
    """Cut aligned per-step arrays into episodes where the episode index changes; a_{t-1} reset at each start."""
    T = obs.shape[0]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]]) if T else np.zeros(0, int)
    ends = np.r_[starts[1:], T]
    out = []
    reset = np.asarray(model.reset_action, dtype=np.float64)
    for a, b in zip(starts, ends):
        p = prev[a:b].copy()
        p[0] = reset
        label = f"{Path(path).name}#{int(ep[a])}" if ep[a] >= 0 else f"{Path(path).name}@{a}"
        out.append(Episode(rec_i, label, obs[a:b], p, dt, {k: v[a:b] for k, v in (extra or {}).items()}))
    return out


def _read_bag(rec_i: int, path: str, model, args) -> Recording:
    from salsa_ros.runtime.recordings import RecordingError, read_run  # mcap readers load only when needed
    try:
        run = read_run(path, obs_topic=args.obs_topic, action_topic=args.action_topic or None,
                       obs_field=args.obs_field, action_field=args.action_field, obs_index=args.obs_index,
                       action_index=args.action_index)
    except RecordingError as e:
        raise CalibrateError(str(e)) from None
    meta = run.metadata.get("salsa_run", {})
    mids = {str(meta["model_id"])} if meta.get("model_id") else set()
    mids |= {str(r["model_id"]) for r in run.reports if r.get("model_id")}
    if len(mids) > 1:
        raise CalibrateError(f"{path}: recorded with several models ({', '.join(sorted(mids))}); "
                             f"calibrate from the recordings of one model")
    _fail_dims(path, "observation", run.obs.shape[1], model.obs_dim, model, "--obs-index")
    if run.action.size:
        _fail_dims(path, "action", run.action.shape[1], model.action_dim, model, "--action-index")
    T, m = run.obs.shape[0], model.action_dim
    ep, st = run.episode.copy(), run.step
    tagged = bool(np.all(st >= 0))
    gaps = {"missing_steps": 0, "unevaluated": 0, "missing_prev_action": 0}
    if tagged:  # a_{t-1} by step tag, as the monitor pairs it: the action recorded with s_{t-1}'s tag
        same = np.r_[False, (ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1)]
        prev = run.prev_action.copy() if run.action.size else np.full((T, m), np.nan)
        if run.action.size:
            prev[same] = run.action[np.flatnonzero(same) - 1]
        first = np.r_[True, ep[1:] != ep[:-1]]
        jumps = np.r_[0, st[1:] - st[:-1] - 1]
        gaps["missing_steps"] = int(np.sum(np.where(first, st, np.maximum(jumps, 0))))
    else:
        prev = run.prev_action if run.action.size else np.full((T, m), np.nan)
    if run.reports:  # a monitor was recorded: observations it did not evaluate are gaps too
        gaps["unevaluated"] = int(np.sum(np.isnan(run.rho)))
    first = np.r_[True, ep[1:] != ep[:-1]]
    no_prev = np.isnan(prev).any(axis=1) & ~first
    gaps["missing_prev_action"] = int(no_prev.sum()) if run.action.size else 0
    prev = prev.copy()
    prev[np.isnan(prev).any(axis=1)] = np.asarray(model.reset_action, dtype=np.float64)  # as the monitor starts
    dt, src = _dt_from(args.dt, meta.get("dt"), "recording metadata")
    kind = "mcap" if Path(path).is_file() else "bag"
    extra = {}
    fep = [(r["stamp_ns"], r.get("forecast_exit_probability", math.nan)) for r in run.reports]
    if fep and any(v == v for _, v in fep):  # the monitor ran the danger forecast: keep it, per observation
        x = np.full(T, np.nan)
        idx = np.searchsorted(run.stamps_ns, [st for st, _ in fep], side="right") - 1
        ok = idx >= 0
        x[idx[ok]] = np.asarray([v for _, v in fep], dtype=np.float64)[ok]
        extra["forecast_exit_probability"] = x
    eps = _split_episodes(rec_i, path, run.obs, prev, ep, model, dt, extra)
    rec = Recording(path, kind, eps, dt, src, next(iter(mids)) if mids else None, gaps)
    if dt is None and len(run.stamps_ns) > 1:
        rec.gaps["stamp_spacing_s"] = float(np.median(np.diff(run.stamps_ns))) * 1e-9
    return rec


def _dt_from(cli, recorded, where: str):
    if cli is not None:
        return float(cli), "--dt"
    try:
        v = float(recorded) if recorded is not None else None
    except (TypeError, ValueError):
        v = None
    if v is not None and math.isfinite(v) and v > 0:
        return v, where
    return None, "unknown"


def _columns(header: Sequence[str], key: str) -> list:
    """Find the indices of the CSV columns named ``key`` or ``key_<i>`` / ``key<i>`` / ``key[<i>]``, in order of i."""
    import re
    if key in header:
        return [header.index(key)]
    pat = re.compile(rf"^{re.escape(key)}(?:_|\[)?(\d+)\]?$")
    hits = sorted((int(m.group(1)), j) for j, h in enumerate(header) if (m := pat.match(h)))
    return [j for _, j in hits]


def _read_arrays(rec_i: int, path: str, model, args) -> Recording:
    p = Path(path)
    if p.suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise CalibrateError(f"{path}: not a readable npz ({str(e).splitlines()[0]})") from None
    else:
        try:
            with open(p, newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as e:
            raise CalibrateError(f"{path}: cannot read CSV ({e})") from None
        if len(rows) < 2:
            raise CalibrateError(f"{path}: CSV needs a header row and at least one data row")
        header = [h.strip() for h in rows[0]]
        try:
            body = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=np.float64)
        except ValueError as e:
            raise CalibrateError(f"{path}: non-numeric CSV value ({e})") from None
        data = {}
        for key in {args.obs_key, args.action_key, args.prev_action_key, args.episode_key, "dt", "model_id"}:
            cols = _columns(header, key)
            if cols:
                data[key] = body[:, cols] if key not in (args.episode_key, "dt") else body[:, cols[0]]
        if "dt" in data:
            data["dt"] = data["dt"][0]
    if args.obs_key not in data:
        raise CalibrateError(f"{path}: no observations under key {args.obs_key!r} (keys: {sorted(data)}); "
                             f"name them with --obs-key")
    obs = np.asarray(data[args.obs_key], dtype=np.float64)
    act = data.get(args.action_key)
    prev = data.get(args.prev_action_key)
    n, m = model.obs_dim, model.action_dim
    if obs.ndim == 3:  # (episode, step, dim)
        N, T = obs.shape[:2]
        ep = np.repeat(np.arange(N), T)
        obs = obs.reshape(N * T, -1)
        if act is not None:
            act = np.asarray(act, dtype=np.float64).reshape(N * T, -1)
        if prev is not None:
            prev = np.asarray(prev, dtype=np.float64).reshape(N * T, -1)
    else:
        obs = obs.reshape(len(obs), -1) if obs.ndim != 2 else obs
        ep = data.get(args.episode_key)
        ep = np.zeros(len(obs), np.int64) if ep is None else np.asarray(ep).reshape(-1).astype(np.int64)
        if len(ep) != len(obs):
            raise CalibrateError(f"{path}: {args.episode_key!r} has {len(ep)} entries, observations {len(obs)}")
    if args.obs_index is not None:
        from salsa_ros.runtime.recordings import parse_index
        obs = obs[:, parse_index(args.obs_index)]
    _fail_dims(path, "observation", obs.shape[1], n, model, "--obs-index")
    if not np.isfinite(obs).all():
        raise CalibrateError(f"{path}: observation {int(np.flatnonzero(~np.isfinite(obs).all(1))[0])} has NaN or Inf")
    T = len(obs)
    first = np.r_[True, ep[1:] != ep[:-1]]
    if prev is None and act is not None:
        act = np.asarray(act, dtype=np.float64).reshape(len(act), -1)
        if args.action_index is not None:
            from salsa_ros.runtime.recordings import parse_index
            act = act[:, parse_index(args.action_index)]
        _fail_dims(path, "action", act.shape[1], m, model, "--action-index")
        if len(act) != T:
            raise CalibrateError(f"{path}: {args.action_key!r} has {len(act)} rows, observations {T}")
        prev = np.empty((T, m))
        prev[1:] = act[:-1]
    elif prev is not None:
        prev = np.asarray(prev, dtype=np.float64).reshape(T, -1)
        _fail_dims(path, "prev_action", prev.shape[1], m, model, "--action-index")
    else:
        raise CalibrateError(f"{path}: no actions under {args.action_key!r} or {args.prev_action_key!r}; the "
                             f"monitor's features need the executed actions (name them with --action-key)")
    prev = np.where(first[:, None], np.asarray(model.reset_action, dtype=np.float64), prev)
    missing = ~np.isfinite(prev).all(axis=1)
    prev = np.where(missing[:, None], np.asarray(model.reset_action, dtype=np.float64), prev)
    mid = data.get("model_id")
    mid = str(np.asarray(mid).reshape(-1)[0]) if mid is not None and np.asarray(mid).dtype.kind in "US" else None
    dt, src = _dt_from(args.dt, data.get("dt"), f"{p.suffix[1:]} 'dt'")
    extra = {}
    if "forecast_exit_probability" in data:
        extra["forecast_exit_probability"] = np.asarray(data["forecast_exit_probability"], np.float64).reshape(T)
    eps = _split_episodes(rec_i, path, obs, prev, ep, model, dt, extra)
    return Recording(path, p.suffix[1:], eps, dt, src, mid, {"missing_steps": 0, "unevaluated": 0,
                                                             "missing_prev_action": int(missing.sum())})


def read_recordings(paths: Sequence[str], model, args) -> list:
    """Read and check every recording (CalibrateError, one line, on the first that does not fit)."""
    recs = []
    for i, path in enumerate(paths):
        p = Path(path)
        if not p.exists():
            raise CalibrateError(f"recording not found: {path}")
        rec = _read_arrays(i, path, model, args) if p.suffix in (".npz", ".csv") else _read_bag(i, path, model, args)
        if rec.model_id is not None and rec.model_id != str(model.model_id):
            raise CalibrateError(f"{path} was recorded with model {rec.model_id}, not {model.model_id} (the "
                                 f"features and thresholds are the model's own); calibrate with that model or "
                                 f"record this one")
        if not rec.episodes:
            raise CalibrateError(f"{path}: no observations")
        recs.append(rec)
    return recs


# =========================================================================================================
# replay through the monitor's feature path
# =========================================================================================================
@dataclass
class Replay:
    """Features of every episode, padded into chunks of similar length."""

    chunks: list
    """[(episode indices (Nc,), lengths (Nc,), features {name: (Nc, Tc)})]."""
    n_episodes: int
    arm_steps: Optional[int] = None
    """The danger detector's arm_steps of the forecaster replayed (its plant file's), as the monitor takes it."""
    arm_rule: str = "inside"
    """The arm rule those arm_steps are for (the plant file's)."""

    def mask(self, c: int, episodes_keep: np.ndarray) -> np.ndarray:
        """Select the real steps of chunk c that belong to kept episodes: (Nc, Tc) bool."""
        idx, lens, f = self.chunks[c]
        Tc = next(iter(f.values())).shape[1]
        return (np.arange(Tc)[None, :] < lens[:, None]) & episodes_keep[idx][:, None]


def replay(model, episodes: list, progress: bool = True, forecaster=None, forecast_every: int = 1) -> Replay:
    """Run every episode through ``FeatureExtractor.batch``: the monitor's features, batched over episodes.

    With a ``forecaster`` (the monitor's danger forecast) its exit probability is computed too; else one
    recorded with the episodes (the monitor's reports) is carried along.
    """
    fx = D.FeatureExtractor(model, env="", kreiss_every=0, raw_obs=True)
    order = np.argsort([e.steps for e in episodes], kind="stable")
    groups, cur, cur_max = [], [], 0
    for i in order:  # shortest first: padding to the longest of a chunk wastes little
        T = episodes[i].steps
        if cur and max(cur_max, T) * (len(cur) + 1) > CHUNK_STEPS:
            groups.append(cur)
            cur, cur_max = [], 0
        cur.append(i)
        cur_max = max(cur_max, T)
    if cur:
        groups.append(cur)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=sum(e.steps for e in episodes), desc="replay", unit="step", file=sys.stderr,
                   mininterval=1.0, disable=None)
    chunks = []
    for g in groups:
        lens = np.array([episodes[i].steps for i in g])
        Tc = int(lens.max())
        obs = np.empty((len(g), Tc, model.obs_dim))
        prev = np.empty((len(g), Tc, model.action_dim))
        for r, i in enumerate(g):  # pad with the last row: features are causal, the padding is masked out
            e = episodes[i]
            obs[r, :e.steps], obs[r, e.steps:] = e.obs, e.obs[-1]
            prev[r, :e.steps], prev[r, e.steps:] = e.prev, e.prev[-1]
        f = fx.batch(obs, prev)
        if forecaster is not None:
            with np.errstate(all="ignore"):
                f["forecast_exit_probability"] = forecast_episodes(forecaster, obs, prev, forecast_every)
        else:
            for k in set.intersection(*(set(episodes[i].extra) for i in g)):
                x = np.full((len(g), Tc), np.nan)
                for r, i in enumerate(g):
                    x[r, :episodes[i].steps] = episodes[i].extra[k]
                f[k] = x
        chunks.append((np.asarray(g), lens, f))
        if bar is not None:
            bar.update(int(lens.sum()))
    if bar is not None:
        bar.close()
    return Replay(chunks, len(episodes), getattr(forecaster, "arm_steps", None),
                  getattr(forecaster, "arm_rule", "inside"))


# =========================================================================================================
# the flag as the monitor runs it
# =========================================================================================================
def flag_scores(det: D.Detector, f: dict) -> np.ndarray:
    """Return the per-step number the monitor's RiskFlag reads for ``det`` (monitor_core / MonitorDetector).

    rho_persistence: rho(I + A_t) itself (the flag's raise_steps is the persistence); any other detector: its
    score, which ``MonitorDetector`` feeds to a RiskFlag with the node's four risk parameters.
    """
    if isinstance(det, D.PersistenceDetector):
        return np.asarray(f[det.feature], dtype=np.float64)
    return det.score_batch(f)


def flag_onsets(scores: np.ndarray, valid: np.ndarray, cfg: RiskConfig) -> np.ndarray:
    """Alarm onsets per episode (row) of ``RiskFlag(cfg)`` over (N, T) scores, reset at each row's start.

    Exactly ``RiskFlag.update`` step by step, vectorised over rows: NaN (and invalid steps) count as
    neither above nor below and cannot raise or clear.
    """
    N, T = scores.shape
    above = np.zeros(N, np.int64)
    below = np.zeros(N, np.int64)
    at = np.zeros(N, bool)
    onsets = np.zeros(N, np.int64)
    for t in range(T):
        s = scores[:, t]
        ok = valid[:, t] & ~np.isnan(s)
        above = np.where(ok, np.where(s > cfg.raise_threshold, above + 1, 0), above)
        below = np.where(ok, np.where(s < cfg.clear_threshold, below + 1, 0), below)
        rise = ok & ~at & (above >= cfg.raise_steps)
        clear = ok & at & (below >= cfg.clear_steps)
        onsets += rise
        at = (at | rise) & ~clear
    return onsets


def risk_config(threshold: float, raise_steps: int, clear_steps: int) -> RiskConfig:
    """Return the monitor's risk parameters for a threshold (clear at the same level, after clear_steps)."""
    return RiskConfig(float(threshold), float(threshold), int(raise_steps), int(clear_steps))


@dataclass
class Scored:
    """Flag scores of one detector over the replay, with the raise condition's running minimum."""

    scores: list
    """Per chunk, (Nc, Tc) flag scores (NaN on padding)."""
    valid: list
    """Per chunk, (Nc, Tc) bool: real steps."""
    sustained: list
    """Per chunk, (Nc, Tc): min of the last raise_steps scores (> threshold there iff the flag's raise
    condition holds)."""
    episode_of: list
    """Per chunk, (Nc,) episode indices."""


def score_all(det: D.Detector, rp: Replay, raise_steps: int) -> Scored:
    S, V, R, E = [], [], [], []
    for c, (idx, lens, f) in enumerate(rp.chunks):
        s = flag_scores(det, f)
        v = rp.mask(c, np.ones(rp.n_episodes, bool))
        s = np.where(v, s, np.nan)
        S.append(s)
        V.append(v)
        r = D.running_min(np.where(v, s, -np.inf), raise_steps)
        r[:, :raise_steps - 1] = -np.inf  # the flag needs raise_steps steps: none raises before (the window is short)
        R.append(np.where(v, r, np.nan))
        E.append(idx)
    return Scored(S, V, R, E)


def count_onsets(sc: Scored, keep: np.ndarray, cfg: RiskConfig) -> np.ndarray:
    """Onsets per episode (length n_episodes; 0 for episodes not kept)."""
    out = np.zeros(len(keep), np.int64)
    for s, v, e in zip(sc.scores, sc.valid, sc.episode_of):
        rows = keep[e]
        if rows.any():
            out[e[rows]] = flag_onsets(s[rows], v[rows], cfg)
    return out


def episode_peaks(sc: Scored, n: int) -> np.ndarray:
    """Per episode, the largest sustained score: the flag raises in an episode iff this exceeds the threshold."""
    out = np.full(n, -np.inf)
    for r, e in zip(sc.sustained, sc.episode_of):
        with np.errstate(all="ignore"):
            out[e] = np.nanmax(np.where(np.isnan(r), -np.inf, r), axis=1)
    return out


def midpoints(values: np.ndarray) -> np.ndarray:
    """Thresholds between consecutive distinct finite values (and one just above the largest).

    A threshold equal to an observed score would put that step on the knife's edge: replayed online, a
    last-bit difference of the single-row kernel pass (vs the batched one) could flip it.
    """
    v = np.unique(values[np.isfinite(values)])
    if v.size == 0:
        return v
    top = v[-1] + max(abs(v[-1]) * 1e-9, 1e-12)
    return np.r_[(v[:-1] + v[1:]) / 2, top]


def threshold_per_episode(peaks: np.ndarray, share: float) -> float:
    """Smallest threshold at which at most floor(share x n) of these episodes raise the flag."""
    j = int(math.floor(share * len(peaks) + 1e-9))  # episodes allowed to raise
    m = midpoints(peaks)
    n_above = np.array([(peaks > t).sum() for t in m]) if len(m) < 5000 else None
    if n_above is None:  # many episodes: the same by sorting
        srt = np.sort(peaks)
        n_above = len(peaks) - np.searchsorted(srt, m, side="right")
    return float(m[np.flatnonzero(n_above <= j)[0]])


def threshold_per_hour(sc: Scored, keep: np.ndarray, cfg_of, rate: float, hours: float) -> float:
    """Smallest threshold (among the sustained scores) whose onsets on the kept episodes are <= rate x hours.

    Onsets fall as the threshold rises (up to hysteresis effects, which the final check absorbs): a
    bisection over the sorted candidates, then a walk up until the count is within the allowance.
    """
    vals = np.concatenate([r[keep[e]][~np.isnan(r[keep[e]])] for r, e in zip(sc.sustained, sc.episode_of)])
    cand = midpoints(vals)
    allowed = rate * hours
    n_of = lambda i: int(count_onsets(sc, keep, cfg_of(cand[i])).sum())  # noqa: E731
    lo, hi = 0, len(cand) - 1  # above the largest sustained score nothing raises: 0 onsets
    if n_of(lo) <= allowed:
        return float(cand[lo])
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if n_of(mid) <= allowed:
            hi = mid
        else:
            lo = mid
    return float(cand[hi])


# =========================================================================================================
# intervals
# =========================================================================================================
def poisson_interval(count: int, exposure: float, level: float = 0.95) -> tuple:
    """Exact (Garwood) interval for a Poisson rate: ``count`` events over ``exposure`` (e.g. hours)."""
    from scipy.stats import chi2
    a = 1.0 - level
    lo = 0.0 if count == 0 else chi2.ppf(a / 2, 2 * count) / 2
    hi = chi2.ppf(1 - a / 2, 2 * count + 2) / 2
    return float(lo / exposure), float(hi / exposure)


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple:
    """Exact binomial interval for a share k / n."""
    from scipy.stats import beta
    a = 1.0 - level
    lo = 0.0 if k == 0 else beta.ppf(a / 2, k, n - k + 1)
    hi = 1.0 if k == n else beta.ppf(1 - a / 2, k + 1, n - k)
    return float(lo), float(hi)


def predictive_interval(unit: str, rate: float, cal_exposure: float, hold_exposure: float,
                        level: float = 0.95) -> tuple:
    """Where the held-out rate falls (level of the time) if the calibration achieves ``rate`` exactly.

    The held-out count varies with two samples, not one: the hold-out's own (what the exact interval on the
    held-out rate covers) and the calibration's, whose threshold sets the true rate only up to its sampling
    noise. With the calibration's count at the requested rate, c = rate x exposure, the threshold's true rate
    is Beta(c + 1/2, n - c + 1/2) (a share of n episodes) or Gamma(c + 1/2, hours) (per hour), and the held-out
    count is beta-binomial or negative binomial around it. Returns (low, high) as rates.
    """
    from scipy.stats import betabinom, nbinom
    a = (1.0 - level) / 2
    c = rate * cal_exposure
    if unit == "episode":
        n = int(round(hold_exposure))
        d = betabinom(n, c + 0.5, cal_exposure - c + 0.5)
    else:
        d = nbinom(c + 0.5, cal_exposure / (cal_exposure + hold_exposure))
    return float(d.ppf(a) / hold_exposure), float(d.ppf(1 - a) / hold_exposure)


# =========================================================================================================
# calibration
# =========================================================================================================
FIT_SHARE = 0.25
"""Share of the calibration episodes a fitted detector (obs_novelty, nominal_density) is fitted on; its threshold
is set on the other calibration episodes, scored by that same fit: the detector the monitor runs. Scored by
other fits (out of fold), the episode peaks move with the fit (sd 0.01-0.04 for Pendulum's obs_novelty, where
the 90-99% quantiles of the peaks span 0.06), the threshold lands on the mixture's upper tail and the held-out
rate came out low (2.7% for 5% over 6 draws); scored in-sample, the fit's own episodes look less novel.
Fitted on one part and thresholded on another, threshold and held-out episodes are exchangeable given the fit
(split conformal): the held-out rate is the request up to sampling (4.8% +- 1.0% over 20 draws)."""


@dataclass
class Split:
    holdout: np.ndarray
    """(n_episodes,) bool: held-out episodes."""
    by: str
    seed: int
    fit: Optional[np.ndarray] = None
    """(n_episodes,) bool: the calibration episodes a fitted detector is fitted on (FIT_SHARE of them); the
    other calibration episodes set its threshold. None: every calibration episode sets the threshold."""
    fit_share: float = FIT_SHARE

    def threshold_part(self, fitted: bool) -> np.ndarray:
        """Return the episodes a threshold is set on: all calibration episodes, less the fit part if fitted."""
        cal = ~self.holdout
        return cal & ~self.fit if fitted and self.fit is not None else cal


def split_episodes(recs: list, episodes: list, fraction: float, by: str, seed: int,
                   fit_share: float = FIT_SHARE) -> Split:
    """Hold out whole episodes (or whole recordings), drawn with ``seed``; then draw the fit part of the rest."""
    rng = np.random.default_rng(seed)
    n = len(episodes)
    if by == "recording":
        R = len(recs)
        if R < 2:
            raise CalibrateError("--holdout-by recording needs at least 2 recordings; got 1 (hold out episodes "
                                 "instead: --holdout-by episode)")
        k = min(max(1, int(round(fraction * R))), R - 1)
        held = set(rng.permutation(R)[:k].tolist())
        h = np.array([e.recording in held for e in episodes])
    else:
        if n < 2:
            raise CalibrateError(f"the recordings hold {n} episode; holding out whole episodes needs at least 2 "
                                 f"(record more, or give episode boundaries with --episode-key / episode events)")
        k = min(max(1, int(round(fraction * n))), n - 1)
        h = np.zeros(n, bool)
        h[rng.permutation(n)[:k]] = True
    cal = np.flatnonzero(~h)  # the fit part by episode, with its own stream: the hold-out draw stays as it was
    fit = np.zeros(n, bool)
    if len(cal) >= 2:
        k_fit = min(max(1, int(round(fit_share * len(cal)))), len(cal) - 1)
        fit[np.random.default_rng([seed, 2]).permutation(cal)[:k_fit]] = True
    return Split(h, by, seed, fit, fit_share)


def _hours(episodes: list, keep: np.ndarray) -> float:
    return float(sum(e.steps * e.dt for e, k in zip(episodes, keep) if k)) / 3600.0


def check_enough(unit: str, rate: float, episodes: list, split: Split, fraction: float, fitted: bool = False) -> None:
    """Refuse (one line) when a part cannot expect MIN_EXPECTED alarms at the requested rate.

    The parts are the threshold's (the calibration episodes, less a fitted detector's fit part) and the hold-out.
    """
    thr, hold = split.threshold_part(fitted), split.holdout
    if fitted and split.fit is not None and not split.fit.any():
        raise CalibrateError(f"{int((~hold).sum())} calibration episode(s): a fitted detector needs at least 2 "
                             f"(one part to fit it, one to set its threshold); record more episodes")
    share = min(fraction, (1 - fraction) * ((1 - split.fit_share) if fitted else 1.0))  # of all, the smaller part
    fit_note = (f" (a fitted detector is fitted on another {100 * split.fit_share:g}% of the calibration episodes)"
                if fitted else "")
    if unit == "hour":
        hc, hh = _hours(episodes, thr), _hours(episodes, hold)
        need = MIN_EXPECTED / rate
        if min(hc, hh) < need:
            total = _hours(episodes, np.ones(len(episodes), bool))
            raise CalibrateError(
                f"{total * 60:.1f} min of nominal operation ({hc * 60:.1f} to set the threshold, {hh * 60:.1f} held "
                f"out) is too short to calibrate and test {rate:g} false alarm(s) per hour: each part must expect "
                f"{MIN_EXPECTED} alarms, so at least {need:.2f} h each, {need / share:.2f} h in all{fit_note}")
    else:
        nc, nh = int(thr.sum()), int(hold.sum())
        need = int(math.ceil(MIN_EXPECTED / rate - 1e-9))
        if min(nc, nh) < need:
            raise CalibrateError(
                f"{len(episodes)} episodes ({nc} to set the threshold, {nh} held out) are too few to calibrate and "
                f"test {rate:g} of episodes with an alarm: each part must expect {MIN_EXPECTED} alarmed episodes, "
                f"so at least {need} episodes each, {int(math.ceil(need / share - 1e-9))} in all{fit_note}")


def fit_detector(name: str, model, rp: Replay, cal: np.ndarray, window: int) -> D.Detector:
    det = D.label_free_detector(name, model.obs_dim, window=window, arm_steps=rp.arm_steps, arm=rp.arm_rule)
    if isinstance(det, D.DensityDetector):
        feats = {k: np.concatenate([f[k][rp.mask(c, cal)] for c, (_, _, f) in enumerate(rp.chunks)])
                 for k in det.features}
        det.fit_nominal(feats, np.ones(len(next(iter(feats.values()))), bool))
    return det


def calibrate_detector(name: str, model, episodes: list, rp: Replay, split: Split, unit: str, rate: float,
                       raise_steps: int, clear_steps: int, window: int) -> dict:
    """Fit one detector, set its threshold, measure it on the held-out episodes.

    A fitted detector is fitted on the split's fit part and thresholded on the other calibration episodes with
    that same fit (FIT_SHARE); any other on all calibration episodes.
    """
    fitted = name in D.LABEL_FREE_DETECTORS
    cal, hold = split.threshold_part(fitted), split.holdout
    det = fit_detector(name, model, rp, split.fit if fitted else cal, window)
    sc = score_all(det, rp, raise_steps)
    cfg_of = lambda thr: risk_config(thr, raise_steps, clear_steps)  # noqa: E731
    if unit == "episode":
        thr = threshold_per_episode(episode_peaks(sc, len(episodes))[cal], rate)
    else:
        thr = threshold_per_hour(sc, cal, cfg_of, rate, _hours(episodes, cal))
    if name == "residual":
        thr = max(thr, RESIDUAL_MIN_THRESHOLD)
    if not math.isfinite(thr):
        raise CalibrateError(f"detector {name}: no finite threshold (every score is NaN or infinite)")
    cfg = cfg_of(thr)
    onsets = count_onsets(sc, hold | cal, cfg)
    spread = np.concatenate([r[np.isfinite(r)] for r in sc.sustained])
    det.threshold = thr
    if isinstance(det, D.PersistenceDetector):
        det.k, det.window, det.clear_steps, det.clear_margin = raise_steps, raise_steps, clear_steps, 0.0
    out = {"detector": det, "config": cfg, "onsets": onsets}
    if fitted:
        out["fit"] = {"episodes": int(split.fit.sum()),
                      "steps": int(sum(e.steps for e, k in zip(episodes, split.fit) if k))}
    if spread.size and spread.min() == spread.max():
        out["note"] = (f"its score is {spread.min():g} on every nominal step: no threshold gives the requested rate; "
                       f"above it nothing alarms")
    for part, keep in (("calibration", cal), ("holdout", hold)):
        n_alarm_eps = int((onsets[keep] > 0).sum())
        n = int(keep.sum())
        count = int(onsets[keep].sum())
        hours = _hours(episodes, keep) if all(e.dt for e in episodes) else math.nan
        r = {"episodes": n, "steps": int(sum(e.steps for e, k in zip(episodes, keep) if k)),
             "hours": hours, "onsets": count, "episodes_alarmed": n_alarm_eps,
             "per_hour": count / hours if hours and math.isfinite(hours) else math.nan,
             "per_episode": n_alarm_eps / n}
        if math.isfinite(hours):
            r["per_hour_ci95"] = list(poisson_interval(count, hours))
        r["per_episode_ci95"] = list(clopper_pearson(n_alarm_eps, n))
        out[part] = r
    c, h = out["calibration"], out["holdout"]
    expo = ("episodes", "episodes") if unit == "episode" else ("hours", "hours")
    lo, hi = predictive_interval(unit, rate, c[expo[0]], h[expo[1]])
    got = h["per_episode"] if unit == "episode" else h["per_hour"]
    h["expected95_if_calibrated"] = [lo, hi]
    h["consistent_with_request"] = None if "note" in out else bool(lo <= got <= hi)  # a constant score: no rate
    return out


# =========================================================================================================
# the file and the parameters
# =========================================================================================================
def calibration_doc(model, model_path: str, recs: list, split: Split, unit: str, rate: float, results: dict,
                    raise_steps: int, clear_steps: int, command: str) -> dict:
    dets = {}
    for name, r in results.items():
        p = r["detector"].params()
        p.update({"raise_steps": raise_steps, "clear_threshold": r["config"].clear_threshold,
                  "clear_steps": clear_steps,
                  "achieved": {"calibration": r["calibration"], "holdout": r["holdout"]}})
        if "fit" in r:
            p["fitted_on"] = r["fit"]
        if "note" in r:
            p["note"] = r["note"]
        if isinstance(r["detector"], D.PersistenceDetector):
            p["k"] = raise_steps
        dets[name] = p
    from salsa_ros.tools.ew_benchmark import _jsonable  # NaN -> null, numpy -> Python
    return _jsonable({
        "schema": SCHEMA, "version": VERSION, "model_id": str(model.model_id), "model_file": str(model_path),
        "created_by": "salsa-calibrate", "created": datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"), "command": command,
        "rate": {"unit": "per_hour" if unit == "hour" else "per_episode", "requested": rate},
        "flag": {"raise_steps": raise_steps, "clear_steps": clear_steps,
                 "clear_threshold": "equal to the threshold"},
        "split": {"holdout_by": split.by, "seed": split.seed, "holdout_episodes": int(split.holdout.sum()),
                  "calibration_episodes": int((~split.holdout).sum()), "fit_share": split.fit_share,
                  "fit_episodes": int(split.fit.sum())},
        "recordings": [{"path": r.path, "kind": r.kind, "episodes": len(r.episodes), "steps": r.steps,
                        "dt": r.dt, "dt_source": r.dt_source, "gaps": r.gaps} for r in recs],
        "recommended_detector": next(iter(results)),
        "detectors": dets,
    })


def monitor_parameters(name: str, cfg: RiskConfig, model_path: str, out: str) -> dict:
    return {"model_file": str(model_path), "calibration_file": str(out), "detector": name,
            "raise_threshold": float(cfg.raise_threshold), "clear_threshold": float(cfg.clear_threshold),
            "raise_steps": int(cfg.raise_steps), "clear_steps": int(cfg.clear_steps)}


def parameter_text(params: dict) -> str:
    """Format the -p line and the params-file snippet for the monitor."""
    lit = lambda v: repr(v) if isinstance(v, float) else str(v)  # noqa: E731  (repr: the exact float back)
    line = "ros2 run salsa_ros monitor --ros-args " + " ".join(
        f"-p {k}:={shlex.quote(lit(v))}" for k, v in params.items())
    yaml = "/**/monitor:\n  ros__parameters:\n" + "".join(f"    {k}: {lit(v)}\n" for k, v in params.items())
    return line + "\n\nor in a params file:\n\n" + yaml


def _fmt_rate(unit: str, r: dict) -> str:
    if unit == "hour":
        lo, hi = r["per_hour_ci95"]
        return f"{r['onsets']} onsets in {r['hours']:.2f} h = {r['per_hour']:.2f}/h [95% {lo:.2f}, {hi:.2f}]"
    lo, hi = r["per_episode_ci95"]
    return (f"{r['episodes_alarmed']} of {r['episodes']} episodes = {100 * r['per_episode']:.1f}% "
            f"[95% {100 * lo:.1f}, {100 * hi:.1f}]")


# =========================================================================================================
# command line
# =========================================================================================================
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="salsa-calibrate", description="Fit the monitor's detectors label-free to recordings of nominal "
        "operation and set their thresholds at the false-alarm rate you name (docs/calibration.md).")
    p.add_argument("model", help="SALSA model file (.npz)")
    p.add_argument("recordings", nargs="+", help="MCAP files, rosbag2 bag directories, .npz or .csv logs of "
                   "nominal operation")
    rate = p.add_mutually_exclusive_group(required=True)
    rate.add_argument("--rate-per-hour", type=float, help="false alarms (flag onsets) per hour of operation")
    rate.add_argument("--rate-per-episode", type=float, help="share of nominal episodes with an alarm (0-1)")
    p.add_argument("--detector", default=DEFAULT_DETECTOR,
                   help=f"comma-separated, or 'all': {', '.join(D.CALIBRATABLE)} (default {DEFAULT_DETECTOR}; "
                        f"the first is the one the printed parameters use)")
    p.add_argument("--out", required=True, help="calibration file to write (.yaml)")
    p.add_argument("--raise-steps", type=int, default=3, help="flag raise_steps (default 3)")
    p.add_argument("--clear-steps", type=int, default=5, help="flag clear_steps (default 5)")
    p.add_argument("--window", type=int, default=10, help="nominal_density: steps its distance is averaged over")
    p.add_argument("--holdout", type=float, default=0.5, help="share of episodes (or recordings) held out to "
                   "measure the achieved rate (default 0.5)")
    p.add_argument("--holdout-by", choices=("episode", "recording"), default="episode")
    p.add_argument("--fit-share", type=float, default=FIT_SHARE, help="obs_novelty / nominal_density: share of "
                   f"the calibration episodes the density is fitted on; the rest set its threshold (default "
                   f"{FIT_SHARE:g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the hold-out draw")
    p.add_argument("--dt", type=float, default=None, help="seconds per step (default: from the recording)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("bags (as salsa-analyze)")
    g.add_argument("--obs-topic", default="/salsa/observation")
    g.add_argument("--action-topic", default="/salsa/action",
                   help="the executed actions (the sim's or the actuators' feedback where there is one)")
    g.add_argument("--obs-field", default="data")
    g.add_argument("--action-field", default="data")
    g.add_argument("--obs-index", default=None, help="components of the observation: '0,1,2' or '0:3'")
    g.add_argument("--action-index", default=None)
    fc = p.add_argument_group("danger forecast (detector danger; else the forecast the monitor recorded is used)")
    fc.add_argument("--forecast-plant", default="", help="plant model file (salsa-fit-plant), as the monitor's "
                    "forecast_plant")
    fc.add_argument("--forecast-safe-set", default="", help="as the monitor's forecast_safe_set")
    fc.add_argument("--forecast-horizon", type=int, default=25)
    fc.add_argument("--forecast-members", type=int, default=8)
    fc.add_argument("--forecast-every", type=int, default=1)
    fc.add_argument("--forecast-greybox-window", type=int, default=0,
                    help="as the monitor's forecast_greybox_window (0: the nominal plant alone)")
    fc.add_argument("--forecast-hold-window", type=int, default=0,
                    help="as the monitor's forecast_hold_window (held sensor readings; 0: every reading fresh)")
    a = p.add_argument_group("logged arrays (.npz / .csv)")
    a.add_argument("--obs-key", default="obs")
    a.add_argument("--action-key", default="action", help="a_t, the action taken at s_t")
    a.add_argument("--prev-action-key", default="prev_action", help="a_{t-1} (instead of --action-key)")
    a.add_argument("--episode-key", default="episode", help="episode index per step (absent: one episode)")
    return p


def _check_args(args) -> tuple:
    if args.rate_per_hour is not None:
        unit, rate = "hour", args.rate_per_hour
        if not (math.isfinite(rate) and rate > 0):
            raise CalibrateError(f"--rate-per-hour must be > 0, got {rate:g}")
    else:
        unit, rate = "episode", args.rate_per_episode
        if not (0 < rate < 1):
            raise CalibrateError(f"--rate-per-episode must be in (0, 1), got {rate:g}")
    every = [n for n in D.CALIBRATABLE if n not in D.FORECAST_DETECTORS or args.forecast_plant]  # with a plant
    names = every if args.detector == "all" else [s.strip() for s in args.detector.split(",") if s]
    bad = [n for n in names if n not in D.CALIBRATABLE]
    if bad or not names:
        raise CalibrateError(f"cannot calibrate detector {', '.join(bad) or '(none)'} from recordings; "
                             f"label-free detectors: {', '.join(D.CALIBRATABLE)}")
    for k in ("raise_steps", "clear_steps", "window"):
        if getattr(args, k) < 1:
            raise CalibrateError(f"--{k.replace('_', '-')} must be >= 1, got {getattr(args, k)}")
    if not 0 < args.holdout < 1:
        raise CalibrateError(f"--holdout must be in (0, 1), got {args.holdout:g}")
    if not 0 < args.fit_share < 1:
        raise CalibrateError(f"--fit-share must be in (0, 1), got {args.fit_share:g}")
    if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0):
        raise CalibrateError(f"--dt must be a positive number of seconds, got {args.dt:g}")
    return unit, rate, names


def run(argv: Sequence[str] | None = None, out=sys.stdout) -> dict:
    """Parse, calibrate, write; returns the calibration document. Raises CalibrateError."""
    args = build_parser().parse_args(argv)
    unit, rate, names = _check_args(args)
    from salsa_ros import ModelFileError, load_model
    try:
        model = load_model(args.model)
    except (ModelFileError, OSError, ValueError) as e:
        raise CalibrateError(f"cannot load model {args.model}: {str(e).splitlines()[0]}") from None
    recs = read_recordings(args.recordings, model, args)
    episodes = [e for r in recs for e in r.episodes]
    if unit == "hour":
        for r in recs:
            if r.dt is None:
                hint = (f" (its stamps are {r.gaps['stamp_spacing_s']:.4g} s apart, the pace of the recording, "
                        f"which in a lockstep sim is not the plant's step)") if "stamp_spacing_s" in r.gaps else ""
                raise CalibrateError(f"{r.path} does not record its step time; pass --dt SECONDS (the "
                                     f"environment's step){hint}")
    split = split_episodes(recs, episodes, args.holdout, args.holdout_by, args.seed, args.fit_share)
    check_enough(unit, rate, episodes, split, args.holdout, any(n in D.LABEL_FREE_DETECTORS for n in names))
    total_steps = sum(r.steps for r in recs)
    for r in recs:
        g = r.gaps
        lost = g["missing_steps"] + g["unevaluated"]
        msg = (f"{r.path}: {len(r.episodes)} episodes, {r.steps} steps"
               + (f" ({r.steps * r.dt / 60:.1f} min at dt {r.dt:g} s from {r.dt_source})" if r.dt else "")
               + f"; gaps: {g['missing_steps']} steps missing, {g['unevaluated']} not evaluated, "
                 f"{g['missing_prev_action']} without a_(t-1)")
        print(msg, file=out)
        if lost > 0.01 * (r.steps + lost):
            print(f"warning: {r.path} lost {100 * lost / (r.steps + lost):.1f}% of its steps; the monitor that "
                  f"recorded it was not seeing every observation, and thresholds fitted to it inherit that",
                  file=sys.stderr)
    forecaster = None
    if any(n in D.FORECAST_DETECTORS for n in names):
        if args.forecast_plant:
            from salsa_ros.runtime.forecast import load_forecaster
            if not args.forecast_safe_set:
                raise CalibrateError("--forecast-plant needs --forecast-safe-set (as the monitor's forecast_safe_set)")
            try:
                forecaster = load_forecaster(model, args.forecast_plant, args.forecast_safe_set,
                                             args.forecast_horizon, args.forecast_members,
                                             greybox_window=args.forecast_greybox_window,
                                             hold_window=args.forecast_hold_window)
            except (ValueError, OSError) as e:
                raise CalibrateError(f"danger forecast: {str(e).splitlines()[0]}") from None
        elif not all("forecast_exit_probability" in e.extra for e in episodes):
            raise CalibrateError("detectors danger and danger_residual read the danger forecast: pass "
                                 "--forecast-plant FILE --forecast-safe-set SPEC (as the monitor's), or recordings "
                                 "of a monitor that ran it (their reports carry forecast_exit_probability)")
    rp = replay(model, episodes, progress=not args.no_progress, forecaster=forecaster,
                forecast_every=args.forecast_every)
    results = {}
    for name in names:
        try:
            results[name] = calibrate_detector(name, model, episodes, rp, split, unit, rate, args.raise_steps,
                                               args.clear_steps, args.window)
        except ValueError as e:
            raise CalibrateError(f"detector {name}: {e}") from None
    command = "salsa-calibrate " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    doc = calibration_doc(model, args.model, recs, split, unit, rate, results, args.raise_steps,
                          args.clear_steps, command)
    import yaml
    outp = Path(args.out)
    try:
        outp.parent.mkdir(parents=True, exist_ok=True)
        with open(outp, "w") as fh:
            fh.write(f"# Detector calibration for model {model.model_id}, written by salsa-calibrate "
                     f"(schema {SCHEMA} v{VERSION}: docs/calibration.md).\n# {command}\n")
            yaml.safe_dump(doc, fh, sort_keys=False, width=120)
    except OSError as e:
        raise CalibrateError(f"cannot write {outp}: {e.strerror}") from None
    req = f"{rate:g}/h" if unit == "hour" else f"{100 * rate:g}% of episodes"
    print(f"\n{total_steps} steps in {len(episodes)} episodes; hold-out {int(split.holdout.sum())} "
          f"{'episodes' if split.by == 'episode' else 'episodes (whole recordings)'}; requested {req}", file=out)
    if any("fit" in r for r in results.values()):
        print(f"fitted detectors: fitted on {int(split.fit.sum())} calibration episodes, thresholded on the other "
              f"{int(split.threshold_part(True).sum())} (--fit-share {split.fit_share:g})", file=out)
    for name, r in results.items():
        thr = r["config"].raise_threshold
        lo, hi = r["holdout"]["expected95_if_calibrated"]
        band = f"{lo:.2f}-{hi:.2f}/h" if unit == "hour" else f"{100 * lo:.1f}-{100 * hi:.1f}%"
        ok = r["holdout"]["consistent_with_request"]
        verdict = (f"{'within' if ok else 'OUTSIDE'} the {band} a calibration at the request gives 95% of the time"
                   if ok is not None else "no rate to compare (constant score)")
        print(f"  {name:16s} threshold {thr:.6g}: held out {_fmt_rate(unit, r['holdout'])}, {verdict}; "
              f"calibration {_fmt_rate(unit, r['calibration'])}", file=out)
        if "note" in r:
            print(f"  {'':16s} note: {r['note']}", file=out)
        if not PARAM_RANGE[0] <= thr <= PARAM_RANGE[1]:
            print(f"warning: {name}'s threshold {thr:g} is outside the monitor's raise_threshold range "
                  f"{list(PARAM_RANGE)}", file=sys.stderr)
    first = next(iter(results))
    print(f"\nwrote {outp}; run the monitor with it ({first}):\n", file=out)
    params = monitor_parameters(first, results[first]["config"], args.model, str(outp))
    if first in D.FORECAST_DETECTORS and args.forecast_plant:
        params.update({"forecast_plant": args.forecast_plant, "forecast_safe_set": args.forecast_safe_set,
                       "forecast_horizon": args.forecast_horizon, "forecast_members": args.forecast_members,
                       "forecast_every": args.forecast_every,
                       "forecast_greybox_window": args.forecast_greybox_window,
                       "forecast_hold_window": args.forecast_hold_window})
    print(parameter_text(params), file=out)
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    try:
        run(argv)
    except CalibrateError as e:
        print(f"salsa-calibrate: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
