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


def test_the_measured_rates_say_when_they_were_made_for_another_model_or_other_parameters(tmp_path):
    """shipped_rates marks the live file measured with other monitor parameters and the harm-aware file measured
    on another model than the parameter file's; with matching files there is no marker."""
    import json
    res = tmp_path / "results"
    res.mkdir()
    live = {"monitor_params_digest": demo.monitor_params_digest(), "runs": [
        {"label": "nominal", "onsets": 0, "hours": 4.0, "episodes": 1440, "evaluated_share": 1.0, "per_hour": 0.0,
         "per_hour_ci": [0.0, 0.92], "fault": ""}]}
    harm = {"config": {"model": str(demo.shipped_model())}, "families": {"gain_ramp": {"expected": "harmful"}},
            "results": {f: {"detectors": {"danger@0.5|residual/fixed": {
                "onsets": 0, "hours": 1.11, "per_hour_ci": [0.0, 3.3], "recall": 1.0, "lead_median_s": 5.25,
                "no_fall_alarmed": 0.0}}} for f in ("nominal", "gain_ramp")}}
    (res / "live_harm.json").write_text(json.dumps(live))
    (res / "harm_benchmark.json").write_text(json.dumps(harm))
    text = "\n".join(demo.shipped_rates(res))
    assert "0 false alarm(s) in 4.00 h" in text and "gain_ramp 1.00/5.25 s" in text
    assert "other monitor parameters" not in text and "not config/pendulum.yaml's model" not in text
    live["monitor_params_digest"] = "0" * 12
    harm["config"]["model"] = "salsa_ros/models/some_other_model.npz"
    (res / "live_harm.json").write_text(json.dumps(live))
    (res / "harm_benchmark.json").write_text(json.dumps(harm))
    text = "\n".join(demo.shipped_rates(res))
    assert "other monitor parameters" in text and "measured on some_other_model.npz" in text


def test_the_harm_figures_are_the_parameter_files_own_alarm_where_the_run_scored_it(tmp_path):
    """A harm_benchmark.json with --params rows: the demo prints the 'shipped' row, marked when the file changed."""
    import json
    res = tmp_path / "results"
    res.mkdir()
    row = lambda lead: {"onsets": 1, "hours": 1.11, "per_hour_ci": [0.02, 5.0], "recall": 1.0,  # noqa: E731
                        "lead_median_s": lead, "no_fall_alarmed": 0.0}
    harm = {"config": {"model": str(demo.shipped_model())}, "families": {"mass_2_5": {"expected": "harmful"}},
            "shipped": {"monitor_params_digest": demo.monitor_params_digest()},
            "results": {f: {"detectors": {"danger@0.5|residual/fixed": row(0.35), "shipped/fixed": row(0.45)}}
                        for f in ("nominal", "mass_2_5")}}
    (res / "harm_benchmark.json").write_text(json.dumps(harm))
    text = "\n".join(demo.shipped_rates(res))
    assert "(shipped/fixed)" in text and "mass_2_5 1.00/0.45 s" in text and "other monitor parameters" not in text
    harm["shipped"]["monitor_params_digest"] = "0" * 12
    (res / "harm_benchmark.json").write_text(json.dumps(harm))
    assert "other monitor parameters" in "\n".join(demo.shipped_rates(res))
