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
