# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Persistence/hysteresis risk flag."""
import math

import pytest

from salsa_ros.runtime.risk import RISK_ALARM, RISK_OK, RISK_WARN, RiskConfig, RiskFlag


def test_raises_after_n_consecutive_and_clears_with_hysteresis():
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=0.9, raise_steps=3, clear_steps=2))
    seq = [1.1, 1.1, 0.5, 1.1, 1.1, 1.1, 0.95, 0.95, 0.85, 0.95, 0.85, 0.85]
    want = [False, False, False, False, False, True, True, True, True, True, True, False]
    assert f.run(seq) == want
    assert f.raised_count == 1


def test_levels_and_nan():
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=1.0, raise_steps=2, clear_steps=1))
    assert f.level == RISK_OK
    f.update(1.5)
    assert f.level == RISK_WARN and not f.at_risk
    f.update(math.nan)  # NaN neither raises nor clears, nor breaks the run
    f.update(1.5)
    assert f.level == RISK_ALARM and f.at_risk
    f.update(math.nan)
    assert f.at_risk
    f.update(0.5)
    assert not f.at_risk


def test_validation_and_reconfigure():
    with pytest.raises(ValueError, match="clear_threshold"):
        RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=1.2))
    with pytest.raises(ValueError, match="raise_steps"):
        RiskFlag(RiskConfig(raise_steps=0))
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=1.0, raise_steps=1, clear_steps=1))
    f.update(1.2)
    assert f.at_risk
    f.reconfigure(RiskConfig(raise_threshold=2.0, clear_threshold=1.5, raise_steps=1, clear_steps=1))
    assert f.at_risk  # state kept across a threshold change
    f.update(1.7)
    assert f.at_risk
    f.update(1.2)
    assert not f.at_risk


def test_a_score_equal_to_a_threshold_counts_for_neither_side():
    """Strict comparisons: equal to raise_threshold does not raise, equal to clear_threshold does not clear."""
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=0.5, raise_steps=2, clear_steps=2))
    # a tie breaks the run above: 1.1, 1.0, 1.1 is never two consecutive steps above 1.0
    assert f.run([1.1, 1.0, 1.1]) == [False, False, False]
    assert f.level == RISK_WARN
    assert f.run([1.1]) == [True]
    # a tie at the clear threshold breaks the run below the same way
    assert f.run([0.4, 0.5, 0.4]) == [True, True, True]
    assert f.run([0.4]) == [False]
    assert f.raised_count == 1


def test_equal_thresholds_and_one_step_are_valid_and_raise_on_the_first_step_above():
    f = RiskFlag(RiskConfig(raise_threshold=2.0, clear_threshold=2.0, raise_steps=1, clear_steps=1))
    assert f.run([2.0, 2.0 + 1e-12, 2.0, 2.0 - 1e-12]) == [False, True, True, False]


def test_reconfigure_refuses_an_invalid_config_and_keeps_the_old_one():
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=1.0, raise_steps=1, clear_steps=1))
    old = f.config
    with pytest.raises(ValueError, match="clear_threshold"):
        f.reconfigure(RiskConfig(raise_threshold=1.0, clear_threshold=2.0))
    with pytest.raises(ValueError, match="raise_threshold must be finite"):
        f.reconfigure(RiskConfig(raise_threshold=math.inf, clear_threshold=0.0))
    with pytest.raises(ValueError, match="clear_steps"):
        f.reconfigure(RiskConfig(clear_steps=0))
    assert f.config is old


def test_reset_forgets_the_flag_the_runs_and_the_count():
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=1.0, raise_steps=2, clear_steps=3))
    f.run([2.0, 2.0, 2.0])
    assert f.at_risk and f.raised_count == 1
    f.reset()
    assert not f.at_risk and f.raised_count == 0 and f.level == RISK_OK
    assert f.run([2.0]) == [False]  # the run above starts again from zero
    f.reset()
    f.run([2.0, 2.0, 0.0, 0.0])
    f.reset()
    assert f.run([2.0, 2.0]) == [False, True]


def test_raised_count_counts_every_raise():
    f = RiskFlag(RiskConfig(raise_threshold=1.0, clear_threshold=0.5, raise_steps=2, clear_steps=1))
    seq = [2.0, 2.0, 0.0, 2.0, 2.0, 2.0, 0.0, 2.0, 0.0, 2.0, 2.0]
    assert f.run(seq) == [False, True, False, False, True, True, False, False, False, False, True]
    assert f.raised_count == 3  # raised at steps 1, 4 and 10; staying raised (step 5) is not a new raise
