# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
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


# --- boundaries and ties (tests issue: cases written before running them) --------------------------------------
def test_roc_curve_known_points_with_a_tie():
    # scores 3 (pos), 2 (pos), 2 (neg), 1 (neg): distinct thresholds 3, 2, 1
    fpr, tpr, thr = M.roc_curve([3.0, 2.0, 2.0, 1.0], [1, 1, 0, 0])
    assert thr.tolist() == [math.inf, 3.0, 2.0, 1.0]
    assert tpr.tolist() == [0.0, 0.5, 1.0, 1.0]
    assert fpr.tolist() == [0.0, 0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="NaN or Inf"):
        M.roc_curve([np.inf, 1.0], [1, 0])


def test_auprc_with_a_tie_counts_the_tied_block_together():
    # thresholds 3, 2, 1: (recall, precision) = (0, 0), (1/2, 1/3) with both tied 2s at once, (1, 2/4)
    assert M.auprc([3.0, 2.0, 2.0, 1.0], [0, 1, 0, 1]) == pytest.approx(0.5 * (1 / 3) + 0.5 * 0.5)
    assert M.auprc([2.0, 2.0, 1.0], [1, 0, 1]) == pytest.approx(0.5 * 0.5 + 0.5 * 2 / 3)


def test_auroc_on_one_class_and_integer_labels():
    assert math.isnan(M.auroc([1.0, 2.0], [1, 1]))
    assert M.auroc([0.2, 0.1, 0.9], np.array([0, 0, 2])) == 1.0  # any non-zero label is positive
    with pytest.raises(ValueError, match="NaN or Inf"):
        M.auroc([-np.inf, 1.0], [0, 1])


def test_episode_max_of_an_empty_window_is_minus_inf():
    s = np.array([[1.0, 5.0, 2.0], [7.0, 8.0, 9.0], [4.0, 3.0, 6.0]])
    mx = M.episode_max(s, np.array([0, -1, 1]), np.array([2, 3, 1]))
    assert mx[0] == 5.0 and mx[1] == -np.inf and mx[2] == -np.inf  # excluded row; empty [1, 1)


def test_threshold_at_far_refuses_bad_rates_and_empty_windows_and_skips_excluded_episodes():
    s = np.arange(1.0, 11.0)[:, None] * np.ones((1, 4))
    ws, we = np.zeros(10, int), np.full(10, 4)
    for bad in (-0.01, 1.0):
        with pytest.raises(ValueError, match="far must be in"):
            M.threshold_at_far(s, ws, we, bad)
    with pytest.raises(ValueError, match="no nominal episode"):
        M.threshold_at_far(s, np.full(10, -1), we, 0.1)
    # episode 10 (max 10) excluded: 9 left, floor(0.2 * 9) = 1 may alarm -> second largest of 1..9
    ws2 = ws.copy()
    ws2[9] = -1
    assert M.threshold_at_far(s, ws2, we, 0.2) == 8.0
    assert M.threshold_at_far(s, ws, we, 0.1) == 9.0  # floor(0.1 * 10) = 1, despite 0.1 * 10 rounding


def test_events_at_the_boundaries():
    T = 40
    s = np.zeros((6, T))
    thr = 0.5
    s[0, 10] = 1.0   # alarm exactly at the onset: detected, lead = t_fail - onset
    s[1, 29] = 1.0   # alarm on the last step before the failure: lead 1
    s[2, 12] = 0.5   # equal to the threshold: no alarm
    s[3, 6] = 1.0    # onset 2 lies before the window start 5: clamped; alarm at 6 is a detection
    s[3, 3] = 1.0    # before the window: neither early nor a detection
    s[4, 10] = 1.0   # excluded episode (window start -1): nothing counts
    s[5, 8] = 1.0    # before onset 10 in a failed episode: early alarm only
    ws = np.array([0, 0, 0, 5, -1, 0])
    on = np.array([10, 10, 10, 2, 10, 10])
    tf = np.array([30, 30, 30, 30, 30, 30])
    ev = M.events(s, thr, ws, tf, on, tf)
    assert ev.detected.tolist() == [True, True, False, True, False, False]
    assert ev.lead_steps[0] == 20 and ev.lead_steps[1] == 1 and ev.lead_steps[3] == 24
    assert np.isnan(ev.lead_steps[[2, 4, 5]]).all()
    assert ev.early_alarm.tolist() == [False, False, False, False, False, True]
    assert ev.failed.tolist() == [True, True, True, True, False, True]


def test_false_alarms_per_hour_window_tie_and_empty():
    dt = 0.05
    s = np.zeros((2, 100))
    s[0, 10] = 1.0
    s[0, 50] = 0.5    # equal to the threshold: not an alarm
    s[0, 90] = 1.0    # outside the window [0, 80): not counted
    s[1, 0:3] = 1.0   # row 1's window starts at 2 while the score is on: one onset at the window start
    hours = (80 + 98) * dt / 3600.0
    assert M.false_alarms_per_hour(s, 0.5, [0, 2], [80, 100], dt) == pytest.approx(2 / hours)
    assert math.isnan(M.false_alarms_per_hour(s, 0.5, [-1, -1], [80, 100], dt))


def test_lead_stats_seconds_and_empty_input():
    st = M.lead_stats([4.0, np.nan, 8.0, np.inf, 6.0], 0.1)  # NaN and inf are not lead times
    assert st["n"] == 3 and st["median_steps"] == 6.0
    assert st["p10_steps"] == pytest.approx(4.4) and st["p90_steps"] == pytest.approx(7.6)
    assert st["median_s"] == pytest.approx(0.6) and st["p10_s"] == pytest.approx(0.44)
    assert st["p90_s"] == pytest.approx(0.76)
    empty = M.lead_stats([np.nan], 0.1)
    assert set(empty) == set(st) and empty["n"] == 0
    assert all(math.isnan(v) for k, v in empty.items() if k != "n")


def test_step_metrics_counts_and_onset():
    T = 30
    s = np.zeros((2, T))
    s[0, 18:20] = 1.0
    tf = np.array([20, -1])
    r = M.step_metrics(s, np.array([0, 5]), np.array([20, 30]), tf, horizon=5, t_onset=np.array([18, -1]))
    # positives: steps 18, 19 of episode 0 (onset 18 cuts 15..17); scored steps 20 + 25
    assert r["n_pos"] == 2 and r["n_steps"] == 45 and r["horizon"] == 5
    assert r["auroc"] == 1.0 and r["auprc"] == 1.0
    r2 = M.step_metrics(s, np.array([0, 5]), np.array([20, 30]), tf, horizon=5)
    assert r2["n_pos"] == 5 and r2["auroc"] == pytest.approx(0.5 + 0.5 * (2 / 5))


def test_window_start_alarm_is_early_and_a_failure_at_step_zero_is_a_failure():
    s = np.zeros((2, 20))
    s[0, 0] = 1.0  # at the window start, before the onset 5
    ev = M.events(s, 0.5, np.array([0, 0]), np.array([20, 0]), np.array([5, -1]), np.array([15, 0]))
    assert ev.early_alarm.tolist() == [True, False] and ev.failed.tolist() == [True, True]
    assert not ev.detected.any()
    assert M.horizon_labels((1, 5), [3], horizon=1)[0].tolist() == [0, 0, 1, 0, 0]  # H = 1 is valid


def test_one_positive_or_one_negative_is_enough():
    """With exactly one episode of a class the rates are out of 1, not undefined (nor out of 2)."""
    s = np.array([0.9, 0.4, 0.2])
    assert M.auroc(s, [1, 1, 0]) == 1.0 and M.auroc(s, [0, 1, 1]) == 0.0  # one negative
    assert M.auroc(s, [0, 1, 0]) == 0.5  # one positive, ranked between the negatives
    assert M.auprc(s, [0, 1, 0]) == pytest.approx(0.5)  # its precision when recalled: 1 of 2
    fpr, tpr, _ = M.roc_curve(s, [1, 0, 0])  # one positive
    assert tpr.tolist() == [0.0, 1.0, 1.0, 1.0] and fpr.tolist() == [0.0, 0.0, 0.5, 1.0]
    fpr, tpr, _ = M.roc_curve(s, [1, 1, 0])  # one negative
    assert fpr.tolist() == [0.0, 0.0, 0.0, 1.0] and tpr.tolist() == [0.0, 0.5, 1.0, 1.0]


def test_integer_and_boolean_scores_rank_like_floats():
    """Unsigned and boolean scores (a count, a binary detector) are ranked by value (negating them in their
    own dtype would wrap around or fail)."""
    fpr, tpr, thr = M.roc_curve(np.array([0, 1, 2, 3], np.uint8), [0, 0, 1, 1])
    assert thr.tolist() == [math.inf, 3.0, 2.0, 1.0, 0.0]
    assert tpr.tolist() == [0.0, 0.5, 1.0, 1.0, 1.0] and fpr.tolist() == [0.0, 0.0, 0.0, 0.5, 1.0]
    y = np.array([1, 0, 1, 0, 0], bool)
    assert M.auprc(y, y) == 1.0 and M.auprc(np.array([2, 200, 3], np.uint8), [0, 1, 0]) == 1.0


def test_one_class_and_empty_windows_give_nan_without_a_warning():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # NaN by the rule, not by a 0/0 that numpy warns about
        assert math.isnan(M.auroc([1.0, 2.0], [1, 1])) and math.isnan(M.auroc([1.0, 2.0], [0, 0]))
        assert math.isnan(M.false_alarms_per_hour(np.ones((2, 10)), 0.5, [-1, 3], [10, 3], 0.05))


def test_float32_scores_are_compared_with_the_threshold_in_float64():
    """float32(0.1) is 0.10000000149..., above the threshold 0.1: an alarm (float32 logs, float64 thresholds).

    In float32 the threshold would round to that same number and the alarm would vanish.
    """
    thr = 0.1
    assert float(np.float32(0.1)) > thr  # the premise of the case
    s = np.zeros((1, 20), np.float32)
    s[0, 12] = np.float32(0.1)
    ev = M.events(s, thr, np.array([0]), np.array([15]), np.array([10]), np.array([15]))
    assert ev.detected.tolist() == [True] and ev.lead_steps.tolist() == [3.0]
    assert M.false_alarms_per_hour(s, thr, [0], [20], 0.05) == pytest.approx(3600.0 / (20 * 0.05))
