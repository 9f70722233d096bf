# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Early-warning metrics: event recall at a fixed false-alarm rate, lead times, per-step AUROC/AUPRC.

No point-adjusted scores (an event is not credited for steps it did not alarm
on). Conventions, with scores of shape (N, T) (episode, step):

* scoring window of episode i: steps [window_start[i], window_end[i]);
  window_end is the failure step for failed episodes, so no step at or after a
  failure is ever scored;
* an alarm at step t is ``score[t] > threshold``;
* the threshold at false-alarm rate f is set on nominal (fault-free, not
  failed) episodes: the smallest observed episode maximum such that at most
  floor(f * n) of the n episodes alarm anywhere in their window;
* an event (a failed episode) is detected when an alarm occurs in
  [onset, t_fail), onset = the fault onset (the window start when there is
  none); the lead time is t_fail minus the first such alarm step. An alarm
  before the onset is a false alarm of that episode and does not count as a
  detection;
* per-step labels for AUROC/AUPRC: 1 when a failure happens within the next H
  steps (t_fail - H <= t < t_fail), else 0, over all window steps.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


# --- ranking metrics --------------------------------------------------------------------------------------------
def _check_scores_labels(scores, labels):
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    if s.shape != y.shape:
        raise ValueError(f"scores and labels must have the same size, got {s.shape} and {y.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores contain NaN or Inf")
    return s, y


def auroc(scores, labels) -> float:
    """Area under the ROC curve (Mann-Whitney U with average ranks for ties); NaN with one class.

    Examples
    --------
    >>> auroc([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1]), auroc([1, 1, 1, 1], [0, 1, 0, 1])
    (1.0, 0.5)

    """
    from scipy.stats import rankdata
    s, y = _check_scores_labels(scores, labels)
    n1, n0 = int(y.sum()), int((~y).sum())
    if n1 == 0 or n0 == 0:
        return math.nan
    r = rankdata(s)
    return float((r[y].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


def roc_curve(scores, labels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fpr, tpr, thresholds) at each distinct score, from (0, 0) (threshold +inf) to (1, 1)."""
    s, y = _check_scores_labels(scores, labels)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]  # last index of each distinct value
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    P, Nn = max(int(y.sum()), 1), max(int((~y).sum()), 1)
    return np.r_[0.0, fp / Nn], np.r_[0.0, tp / P], np.r_[np.inf, s[last]]


def auprc(scores, labels) -> float:
    """Average precision sum_n (R_n - R_{n-1}) P_n over distinct thresholds; NaN without positives.

    A random score gives about the positive rate; a perfect one gives 1.
    """
    s, y = _check_scores_labels(scores, labels)
    if y.sum() == 0:
        return math.nan
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]
    tp = np.cumsum(y)[last]
    prec = tp / (last + 1)
    rec = tp / y.sum()
    return float(np.sum(np.diff(np.r_[0.0, rec]) * prec))


# --- windows and labels ---------------------------------------------------------------------------------------
def window_mask(shape, window_start, window_end) -> np.ndarray:
    """(N, T) True on the scored steps [window_start, window_end); rows with window_start < 0 are empty."""
    N, T = shape
    t = np.arange(T)[None, :]
    ws = np.asarray(window_start)[:, None]
    we = np.asarray(window_end)[:, None]
    return (ws >= 0) & (t >= ws) & (t < we)


def horizon_labels(shape, t_fail, horizon: int = 20, t_onset=None) -> np.ndarray:
    """(N, T) 1 where a failure occurs within the next ``horizon`` steps: t_fail - H <= t < t_fail.

    With ``t_onset`` ((N,), -1 for none) no step before an episode's onset is positive: the fault has
    not happened yet, so nothing observable can predict it there (an impulse that topples the
    pendulum in 5 steps would otherwise make 15 pre-onset steps "positive").
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    N, T = shape
    t = np.arange(T)[None, :]
    tf = np.asarray(t_fail)[:, None]
    lab = (tf >= 0) & (t >= tf - horizon) & (t < tf)
    if t_onset is not None:
        on = np.asarray(t_onset)[:, None]
        lab &= (on < 0) | (t >= on)
    return lab


# --- thresholds, recall, lead times ------------------------------------------------------------------------------
def episode_max(scores, window_start, window_end) -> np.ndarray:
    """Max score over each episode's window (-inf for empty windows)."""
    s = np.asarray(scores, dtype=np.float64)
    m = window_mask(s.shape, window_start, window_end)
    return np.where(m, s, -np.inf).max(axis=1)


def threshold_at_far(nominal_scores, window_start, window_end, far: float = 0.05) -> float:
    """Smallest threshold at which at most floor(far * n) nominal episodes alarm.

    Examples
    --------
    Twenty nominal episodes whose maxima are 1..20: at 5% one may alarm, so the
    threshold is the second largest maximum.

    >>> s = np.arange(1.0, 21.0)[:, None] * np.ones((1, 5))
    >>> threshold_at_far(s, np.zeros(20, int), np.full(20, 5), 0.05)
    19.0

    """
    if not 0.0 <= far < 1.0:
        raise ValueError(f"far must be in [0, 1), got {far}")
    mx = episode_max(nominal_scores, window_start, window_end)
    mx = np.sort(mx[np.isfinite(mx)])
    if mx.size == 0:
        raise ValueError("no nominal episode has a non-empty scoring window")
    k = int(math.floor(far * mx.size + 1e-9))  # episodes allowed to alarm
    return float(mx[mx.size - 1 - k])


class EventResult(NamedTuple):
    detected: np.ndarray
    """(N,) bool, for failed episodes: an alarm in [onset, t_fail)."""
    lead_steps: np.ndarray
    """(N,) t_fail - first alarm in [onset, t_fail); NaN where not detected or not failed."""
    early_alarm: np.ndarray
    """(N,) bool: an alarm in [window_start, onset) (a false alarm before the fault)."""
    failed: np.ndarray
    """(N,) bool: the episode has a failure inside its window."""


def events(scores, threshold: float, window_start, window_end, t_onset, t_fail) -> EventResult:
    """Event-level detection and lead time of each episode at one threshold."""
    s = np.asarray(scores, dtype=np.float64)
    N, T = s.shape
    ws = np.asarray(window_start)  # detection is scored up to t_fail; window_end matters only for false alarms
    on = np.where(np.asarray(t_onset) >= 0, np.maximum(t_onset, ws), ws)
    tf = np.asarray(t_fail)
    failed = (ws >= 0) & (tf >= 0)
    alarm = s > threshold
    t = np.arange(T)[None, :]
    after = alarm & (t >= on[:, None]) & (t < np.where(failed, tf, -1)[:, None])
    detected = after.any(axis=1) & failed
    first = np.where(detected, np.argmax(after, axis=1), -1)
    lead = np.where(detected, tf - first, np.nan).astype(np.float64)
    early = (alarm & (t >= ws[:, None]) & (t < on[:, None]) & (ws[:, None] >= 0)).any(axis=1)
    return EventResult(detected, lead, early, failed)


def false_alarms_per_hour(nominal_scores, threshold: float, window_start, window_end, dt: float) -> float:
    """Count alarm onsets per hour of scored nominal operation.

    Onsets are rising edges of score > threshold (one if already on at the window start).
    """
    s = np.asarray(nominal_scores, dtype=np.float64)
    m = window_mask(s.shape, window_start, window_end)
    a = (s > threshold) & m
    prev = np.zeros_like(a)
    prev[:, 1:] = a[:, :-1]
    onsets = int((a & ~prev).sum())
    hours = m.sum() * dt / 3600.0
    return math.nan if hours == 0 else onsets / hours


def lead_stats(lead_steps, dt: float) -> dict:
    """Median, p10, p90 of lead times in steps and seconds (NaN entries ignored)."""
    x = np.asarray(lead_steps, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "median_steps": math.nan, "p10_steps": math.nan, "p90_steps": math.nan,
                "median_s": math.nan, "p10_s": math.nan, "p90_s": math.nan}
    q = np.percentile(x, [50, 10, 90])
    return {"n": int(x.size), "median_steps": float(q[0]), "p10_steps": float(q[1]), "p90_steps": float(q[2]),
            "median_s": float(q[0] * dt), "p10_s": float(q[1] * dt), "p90_s": float(q[2] * dt)}


def step_metrics(scores, window_start, window_end, t_fail, horizon: int = 20, t_onset=None) -> dict:
    """Per-step AUROC and AUPRC of 'failure within the next H steps' over the scored steps.

    No positive before the onset; see horizon_labels.
    """
    s = np.asarray(scores, dtype=np.float64)
    m = window_mask(s.shape, window_start, window_end)
    y = horizon_labels(s.shape, t_fail, horizon, t_onset)
    sv, yv = s[m], y[m]
    return {"auroc": auroc(sv, yv), "auprc": auprc(sv, yv), "n_steps": int(m.sum()), "n_pos": int(yv.sum()),
            "horizon": int(horizon)}
