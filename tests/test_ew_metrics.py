"""Early-warning metrics on crafted cases with known answers."""
import math

import numpy as np
import pytest

from salsa_ros.tools import ew_metrics as M


def _pairwise_auroc(s, y):
    pos, neg = s[y], s[~y]
    d = pos[:, None] - neg[None, :]
    return ((d > 0).sum() + 0.5 * (d == 0).sum()) / d.size


def test_auroc_perfect_inverted_constant():
    s = np.arange(10.0)
    y = s >= 5
    assert M.auroc(s, y) == 1.0
    assert M.auroc(-s, y) == 0.0
    assert M.auroc(np.ones(10), y) == 0.5
    assert math.isnan(M.auroc(s, np.zeros(10)))


def test_auroc_random_is_half_and_matches_pairwise_with_ties(rng):
    s = rng.standard_normal(20000)
    y = rng.random(20000) < 0.1
    assert abs(M.auroc(s, y) - 0.5) < 0.03
    s2 = rng.integers(0, 5, 300).astype(float)  # many ties
    y2 = rng.random(300) < 0.3
    assert M.auroc(s2, y2) == pytest.approx(_pairwise_auroc(s2, y2), abs=1e-12)


def test_roc_curve_area_equals_auroc(rng):
    s = rng.integers(0, 8, 500).astype(float) + rng.random(500) * (rng.random(500) < 0.5)
    y = rng.random(500) < 0.4
    fpr, tpr, thr = M.roc_curve(s, y)
    assert fpr[0] == 0 and tpr[0] == 0 and fpr[-1] == 1 and tpr[-1] == 1
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
    assert np.trapezoid(tpr, fpr) == pytest.approx(M.auroc(s, y), abs=1e-12)


def test_auprc_known_values(rng):
    y = np.array([1, 0, 1, 0, 0], bool)
    assert M.auprc(np.array([5, 4, 3, 2, 1.0]), y) == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)
    assert M.auprc(y.astype(float), y) == 1.0
    big = rng.random(50000) < 0.05
    assert abs(M.auprc(rng.random(50000), big) - 0.05) < 0.01
    assert math.isnan(M.auprc([1.0, 2.0], [0, 0]))


def test_scores_validated():
    with pytest.raises(ValueError, match="same size"):
        M.auroc([1.0, 2.0], [1])
    with pytest.raises(ValueError, match="NaN"):
        M.auroc([np.nan, 1.0], [0, 1])


def test_threshold_at_far_allows_floor_far_n_episodes():
    n = 40
    s = np.zeros((n, 10))
    s[np.arange(n), 3] = np.arange(1.0, n + 1)  # episode maxima 1..40
    ws, we = np.zeros(n, int), np.full(n, 10)
    thr = M.threshold_at_far(s, ws, we, 0.05)
    assert thr == 38.0  # 2 = floor(0.05 * 40) episodes above
    assert (M.episode_max(s, ws, we) > thr).sum() == 2
    assert M.threshold_at_far(s, ws, we, 0.0) == 40.0
    # steps outside the window do not count
    s[0, 8] = 1e9
    assert M.threshold_at_far(s, ws, np.where(np.arange(n) == 0, 5, 10), 0.05) == 38.0


def test_events_detection_lead_and_early_alarm():
    T = 50
    s = np.zeros((4, T))
    s[0, 15] = 1.0  # after onset 10, before failure 30: lead 15
    s[1, 5] = 1.0   # only before the onset: a false alarm, not a detection
    s[2, 30] = 1.0  # at the failure step: too late
    s[3, 20] = 1.0  # no failure in this episode
    ws = np.array([0, 0, 0, 0])
    tf = np.array([30, 30, 30, -1])
    we = np.where(tf >= 0, tf, T)
    on = np.array([10, 10, 10, 10])
    ev = M.events(s, 0.5, ws, we, on, tf)
    assert ev.detected.tolist() == [True, False, False, False]
    assert ev.lead_steps[0] == 15 and np.isnan(ev.lead_steps[1:]).all()
    assert ev.early_alarm.tolist() == [False, True, False, False]
    assert ev.failed.tolist() == [True, True, True, False]
    # no onset: the window start is the onset
    ev2 = M.events(s[:1], 0.5, ws[:1], we[:1], np.array([-1]), tf[:1])
    assert ev2.lead_steps[0] == 15


def test_false_alarms_per_hour_counts_rising_edges():
    dt = 0.05
    T = 72000  # one hour
    s = np.zeros((1, T))
    s[0, 100:110] = 1.0  # one alarm, 10 steps long
    s[0, 500] = 1.0      # a second one
    assert M.false_alarms_per_hour(s, 0.5, [0], [T], dt) == pytest.approx(2.0)
    s[0, 0] = 1.0        # on at the window start counts as one more
    assert M.false_alarms_per_hour(s, 0.5, [0], [T], dt) == pytest.approx(3.0)


def test_lead_stats_and_labels():
    st = M.lead_stats([10, 20, 30, np.nan], 0.05)
    assert st["n"] == 3 and st["median_steps"] == 20 and st["median_s"] == pytest.approx(1.0)
    assert st["p10_steps"] == pytest.approx(12.0) and st["p90_steps"] == pytest.approx(28.0)
    assert M.lead_stats([], 0.05)["n"] == 0
    y = M.horizon_labels((2, 10), [6, -1], horizon=3)
    assert y[0].tolist() == [0, 0, 0, 1, 1, 1, 0, 0, 0, 0] and not y[1].any()
    with pytest.raises(ValueError):
        M.horizon_labels((1, 5), [2], horizon=0)


def test_step_metrics_on_a_perfect_warning():
    T = 60
    tf = np.array([40, -1])
    s = np.zeros((2, T))
    s[0, 20:40] = 1.0  # exactly the 20 steps before the failure
    r = M.step_metrics(s, np.array([0, 0]), np.where(tf >= 0, tf, T), tf, horizon=20)
    assert r["auroc"] == 1.0 and r["auprc"] == 1.0 and r["n_pos"] == 20 and r["n_steps"] == 100


def test_horizon_labels_never_precede_the_onset():
    # failure at 12, H = 10, onset at 8: positives are 8..11 only (2..7 would predict a fault not yet there)
    y = M.horizon_labels((2, 20), [12, 12], horizon=10, t_onset=[8, -1])
    assert np.flatnonzero(y[0]).tolist() == [8, 9, 10, 11]
    assert np.flatnonzero(y[1]).tolist() == list(range(2, 12))  # no onset given: the plain horizon
    # an onset at the failure step leaves no positive
    assert not M.horizon_labels((1, 20), [12], horizon=10, t_onset=[12]).any()
