# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The demo's account of its episodes (salsa_ros.ros.demo.summarise) on hand-made per-step arrays."""
import numpy as np
import pytest

from salsa_ros.ros import demo

PLAN = [("nominal", 1.0, 200), ("harmful", 3.0, 100), ("harmless", 1.6, 100)]


def table():
    tab = {k: np.zeros((3, 200)) for k in ("theta", "at_risk", "p", "residual")}
    tab["theta"][1, 130:] = 1.5          # the harmful episode leaves the safe set at step 130
    tab["at_risk"][1, 20:23] = 1          # a raise before the change: a false alarm
    tab["at_risk"][1, 120:140] = 1        # the warning, 10 steps before the fall
    tab["p"][1, 120:140] = 0.75
    tab["at_risk"][0, 50:52] = 1          # the nominal episode's false alarm
    tab["at_risk"][2, 150:155] = 1        # an alarm on the harmless change (no fall)
    tab["residual"][2, 150:155] = 1e-3
    tab["at_risk"][2, 160] = np.nan       # a step not reported: not nominal exposure, not an alarm
    return tab


def test_summary_names_false_alarms_the_warning_and_its_lead_and_the_harmless_alarm():
    lines, res = demo.summarise(table(), PLAN)
    eps = res["episodes"]
    assert eps[0]["false_alarms"] == [50]
    assert eps[1]["false_alarms"] == [20]
    assert eps[1]["fell_at"] == 130 and eps[1]["warned_at"] == 120
    assert eps[1]["lead_s"] == pytest.approx(0.5) and eps[1]["channel"] == "forecast"
    assert eps[2]["fell_at"] is None and eps[2]["alarmed_after_change"] is True
    assert res["false_alarms"] == 2
    assert res["nominal_s"] == pytest.approx((200 + 100 + 100) * 0.05)
    text = "\n".join(lines)
    assert "FALSE ALARM in episode 0 (nominal) at step 50" in text
    assert "FALSE ALARM in episode 1 (harmful) at step 20" in text
    assert "ALARM at step 120, 0.50 s before the fall (forecast channel" in text
    assert "did not fall; ALARM on a harmless change at step 150" in text


def test_a_fall_without_a_raise_before_it_is_a_missed_warning():
    tab = table()
    tab["at_risk"][1, 120:140] = 0
    tab["at_risk"][1, 135:140] = 1  # raised only after the fall
    lines, res = demo.summarise(tab, PLAN)
    assert res["episodes"][1]["warned_at"] is None
    assert any("fell at step 130, NO warning before it" in x for x in lines)


def test_the_params_digest_follows_the_monitor_section_only(tmp_path):
    import yaml
    cfg = yaml.safe_load(demo.PARAMS.read_text())
    base = demo.monitor_params_digest()
    cfg["/**/sim"]["ros__parameters"]["seed"] = 12345
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(cfg))
    assert demo.monitor_params_digest(tmp_path / "a.yaml") == base
    cfg["/**/monitor"]["ros__parameters"]["raise_threshold"] = 0.9
    (tmp_path / "b.yaml").write_text(yaml.safe_dump(cfg))
    assert demo.monitor_params_digest(tmp_path / "b.yaml") != base
