# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark: its families (salsa_ros.tools.harm_scenarios) and its alarm bookkeeping."""
import math

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_benchmark as HB
from salsa_ros.tools import harm_scenarios as HS

MODEL = "salsa_ros/models/pendulum_h3.npz"
SEEDS = np.arange(500, 506)


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL)


def test_the_family_list_is_the_committed_one():
    assert HS.HARMFUL == ("gain_ramp", "angle_bias_ramp", "mass_2_5", "freeze_4of5")
    assert HS.HARMLESS == ("friction", "freeze_3of5", "mass_1_6", "benign_push")


def test_plant_step_without_changes_is_pendulum_v1_to_the_bit():
    r = np.random.default_rng(0)
    th, thd, u = r.uniform(-4, 4, 500), r.uniform(-9, 9, 500), r.uniform(-3, 3, 500)
    a, b = HS.plant_step(th, thd, u), S.pendulum_step(th, thd, u)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    slow = HS.plant_step(th, thd, u, friction=0.5)[1]
    # friction adds -3 / m * c * theta_dot * dt to the new speed, except where the speed limit clips it
    free = (np.abs(b[1]) < S.MAX_SPEED) & (np.abs(slow) < S.MAX_SPEED)
    assert free.sum() > 300
    assert np.allclose((slow - b[1])[free], (-3.0 * 0.5 * thd * S.DT)[free], atol=1e-12)


def test_nominal_family_is_the_early_warning_benchmarks_nominal(model):
    a = HS.simulate_family("nominal", model, SEEDS)
    b = S.simulate("pendulum_nominal", model, SEEDS)
    for k in ("obs", "prev_action", "action", "theta", "t_arm", "t_fail", "window_start"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


def test_families_do_what_they_say(model):
    frz = HS.simulate_family("freeze_4of5", model, SEEDS)
    for i in np.flatnonzero(frz.t_onset >= 0):
        t0, end = frz.t_onset[i], (frz.t_fail[i] if frz.t_fail[i] >= 0 else S.N_STEPS)
        same = [np.array_equal(frz.obs[i, t], frz.obs[i, t - 1]) for t in range(t0 + 1, end)]
        assert same == [(t - t0) % 5 != 0 for t in range(t0 + 1, end)]
    gain = HS.simulate_family("gain_ramp", model, SEEDS)
    i = int(np.flatnonzero(gain.t_onset >= 0)[0])
    t = int(gain.t_onset[i]) + 50
    assert t < gain.t_fail[i] or gain.t_fail[i] < 0
    cmd = model.fast.step(gain.obs[i, t][None], gain.prev_action[i, t][None]).action[0]
    assert gain.action[i, t] == pytest.approx(np.clip(0.6 * cmd, -2, 2))
    bias = HS.simulate_family("angle_bias_ramp", model, SEEDS)
    for i in np.flatnonzero(bias.t_onset >= 0):
        t0 = int(bias.t_onset[i])
        seen = np.arctan2(bias.obs[i, t0:t0 + 40, 1], bias.obs[i, t0:t0 + 40, 0])
        ramp = bias.fault_param[i] * np.arange(40) / HS.RAMP_STEPS
        assert abs(bias.fault_param[i]) == 0.4
        assert np.abs(S.angle_normalize(seen - bias.theta[i, t0:t0 + 40]) - ramp).max() < 5 * S.SENSOR_NOISE
    heavy = HS.simulate_family("mass_2_5", model, SEEDS)
    assert heavy.failed.sum() >= 5  # 2.5x the mass: the torque limit cannot hold it


def test_onsets_merge_alarms_closer_than_the_clear_steps():
    a = np.array([[0, 1, 1, 0, 0, 0, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 0, 1]], bool)
    assert np.flatnonzero(HB.onsets(a, 5)[0]).tolist() == [1, 8, 17]
    assert np.flatnonzero(HB.onsets(a, 1)[0]).tolist() == [1, 8, 10, 17]


def test_thresholds_at_a_rate():
    dt = 360.0  # 10 steps per hour
    s = np.zeros((1, 20))
    s[0, [2, 9, 16]] = [5.0, 4.0, 3.0]
    assert HB.threshold_per_hour(s, 1.0, dt) == 3.0       # 2 hours: 2 raises allowed (5 and 4)
    assert HB.threshold_per_hour(s, 0.5, dt) == 4.0
    assert HB.threshold_per_hour(s, 0.1, dt) == 5.0       # none allowed
    mx = np.arange(1.0, 21.0)[:, None] * np.ones((1, 3))
    assert HB.threshold_per_episode(mx, 0.05) == 19.0     # 1 of 20 episodes may alarm
    assert HB.threshold_per_episode(mx, 0.0) == 20.0


def test_poisson_interval():
    lo, hi = HB.poisson_interval(0, 2.0)
    assert lo == 0.0 and hi == pytest.approx(3.6889 / 2.0, rel=1e-4)
    lo, hi = HB.poisson_interval(10, 1.0)
    assert lo == pytest.approx(4.7954, rel=1e-4) and hi == pytest.approx(18.3904, rel=1e-4)
    assert not math.isnan(lo)


def test_another_model_needs_its_own_calibration_and_gets_it_with_calibration(tmp_path, capsys):
    """`--model` of another model: the shipped calibration is refused in one line; `--calibration` is read."""
    import json

    import yaml
    other = "tests/fixtures/pendulum_h3_v1.npz"
    small = ["--model", other, "--forecast", "0", "--n-cal", "6", "--n-nominal-test", "3", "--n-test", "1",
             "--n-ceiling", "0", "--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as e:
        HB.main(small)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not 6757dd0a0057" in err and "--calibration" in err
    doc = yaml.safe_load(open("config/early_warning.yaml"))
    doc["model_id"] = load_model(other).model_id
    doc["detectors"]["salsa"]["threshold"] = 0.123  # a value only this file has
    cal = tmp_path / "cal.yaml"
    cal.write_text(yaml.safe_dump(doc))
    assert HB.main(small + ["--calibration", str(cal)]) == 0
    out = json.loads((tmp_path / "out" / "harm_benchmark.json").read_text())
    assert out["config"]["model"] == other and out["fixed_thresholds"]["salsa@shipped"] == 0.123
    assert set(out["results"]) == set(HS.FAMILIES)


def test_calibration_none_leaves_out_the_supervised_rows_and_nothing_else(tmp_path):
    """`--calibration none` (a model no early-warning run fitted): no salsa rows; the label-free rows are there."""
    import json
    other = "tests/fixtures/pendulum_h3_v1.npz"
    assert HB.main(["--model", other, "--forecast", "0", "--n-cal", "6", "--n-nominal-test", "3", "--n-test", "1",
                    "--n-ceiling", "0", "--calibration", "none", "--out", str(tmp_path / "out")]) == 0
    out = json.loads((tmp_path / "out" / "harm_benchmark.json").read_text())
    keys = set(out["results"]["nominal"]["detectors"])
    assert not any(k.startswith("salsa") for k in keys) and "salsa@shipped" not in out["fixed_thresholds"]
    assert {"rho_persistence/per_hour", "residual/per_hour", "state_novelty/per_hour",
            "nominal_density/per_hour"} <= keys
    md = (tmp_path / "out" / "harm_benchmark.md").read_text()
    assert "| salsa" not in md and "| rho_persistence |" in md


def test_heldout_sensor_families_do_what_they_say(model):
    """The held-out sensor families: their hold patterns, the delay's age, and seeds independent of the selection."""
    assert HS.HELDOUT == ("freeze_random_50", "freeze_random_80", "freeze_2of3", "freeze_burst_8of25", "delay_2")
    assert list(HS.ALL_FAMILIES)[:len(HS.FAMILIES)] == list(HS.FAMILIES)  # the main families keep their seeds
    for fam, pattern in (("freeze_2of3", lambda k: k % 3 != 0), ("freeze_burst_8of25", lambda k: k % 25 >= 17)):
        ep = HS.simulate_family(fam, model, SEEDS)
        for i in np.flatnonzero(ep.t_onset >= 0):
            t0, end = ep.t_onset[i], (ep.t_fail[i] if ep.t_fail[i] >= 0 else S.N_STEPS)
            same = [np.array_equal(ep.obs[i, t], ep.obs[i, t - 1]) for t in range(t0 + 1, end)]
            assert same == [pattern(t - t0) for t in range(t0 + 1, end)], fam
    shares = []
    for fam, p in (("freeze_random_50", 0.5), ("freeze_random_80", 0.8)):
        ep = HS.simulate_family(fam, model, np.arange(600, 640))
        rep = [np.array_equal(ep.obs[i, t], ep.obs[i, t - 1]) for i in np.flatnonzero(ep.t_onset >= 0)
               for t in range(ep.t_onset[i] + 1, ep.t_fail[i] if ep.t_fail[i] >= 0 else S.N_STEPS)]
        shares.append(np.mean(rep))
        assert abs(np.mean(rep) - p) < 0.05 and len(rep) > 500, fam
    late = HS.simulate_family("delay_2", model, SEEDS)
    for i in np.flatnonzero(late.t_onset >= 0):
        t0 = int(late.t_onset[i])
        # s_t0 and s_t0+1 are the readings taken at t0 - 2 and t0 - 1, which the policy saw then
        assert np.array_equal(late.obs[i, t0], late.obs[i, t0 - 2])
        assert np.array_equal(late.obs[i, t0 + 1], late.obs[i, t0 - 1])
        assert not (late.obs[i, t0 + 1:] == late.obs[i, t0:-1]).all(-1).any()  # never a repeated reading


def test_third_heldout_set_ramps_steps_and_keeps_the_other_seeds(model):
    """HELDOUT_3: a ramp of its own length, a step at the onset, heavier masses; the earlier families' seeds stay."""
    assert HS.HELDOUT_3 == ("angle_bias_ramp_slow", "angle_bias_ramp_0_25", "angle_bias_step_0_15", "mass_2_0",
                            "mass_3_0", "delay_3")
    n_before = len(HS.FAMILIES) + len(HS.HELDOUT) + len(HS.HELDOUT_2)
    assert list(HS.ALL_FAMILIES)[n_before:] == list(HS.HELDOUT_3)   # appended: the others keep their seed index
    assert HB.select_families("heldout3") == ["nominal", *HS.HELDOUT_3]
    for fam, size, steps in (("angle_bias_ramp_slow", 0.4, 200), ("angle_bias_step_0_15", 0.15, 1)):
        ep = HS.simulate_family(fam, model, SEEDS)
        for i in np.flatnonzero(ep.t_onset >= 0):
            t0 = int(ep.t_onset[i])
            k = np.arange(-3, 40)
            seen = np.arctan2(ep.obs[i, t0 + k, 1], ep.obs[i, t0 + k, 0])
            # the bias the sensor adds at onset + k: 0 before, size * k / steps on a ramp, all of it on a step
            want = ep.fault_param[i] * np.clip((k + (steps == 1)) / steps, 0.0, 1.0)
            assert abs(ep.fault_param[i]) == size
            assert np.abs(S.angle_normalize(seen - ep.theta[i, t0 + k]) - want).max() < 5 * S.SENSOR_NOISE, fam
    heavy = HS.simulate_family("mass_3_0", model, SEEDS)
    assert heavy.failed.sum() >= 5                                  # 3x the mass: as 2.5x, the torque cannot hold it


def test_families_option_selects_and_refuses_in_one_line(capsys):
    assert HB.select_families("main") == list(HS.FAMILIES)
    assert HB.select_families("heldout") == ["nominal", *HS.HELDOUT]
    assert HB.select_families("delay_2,freeze_4of5") == ["nominal", "delay_2", "freeze_4of5"]
    with pytest.raises(SystemExit) as e:
        HB.main(["--families", "freeze_9of5", "--forecast", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "freeze_9of5" in err


def test_params_scores_the_shipped_alarm_as_the_monitor_builds_it(tmp_path, capsys):
    """`--params FILE`: the file's detector, plant and levels; the mismatch ablation carries the gain ramp."""
    import json
    prev = "salsa_ros/models/pendulum_prev_h3.npz"
    with pytest.raises(SystemExit) as e:  # the file runs another model than --model: one line
        HB.main(["--params", "config/pendulum.yaml", "--forecast", "0", "--n-cal", "6"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--params" in err and "d93f395aec02" in err
    assert HB.main(["--model", prev, "--params", "config/pendulum.yaml", "--calibration", "none", "--forecast", "0",
                    "--n-cal", "6", "--n-nominal-test", "2", "--n-test", "3", "--n-ceiling", "0",
                    "--families", "gain_ramp", "--out", str(tmp_path)]) == 0
    out = json.loads((tmp_path / "harm_benchmark.json").read_text())
    # the file's level (0.375) and its calibration's p_threshold and arm rule (held, 3 steps: the IV plant's)
    assert out["shipped"]["threshold"] == 0.375 and out["shipped"]["detector_params"]["p_threshold"] == 0.5
    assert out["shipped"]["detector_params"]["arm"] == "held" and out["shipped"]["detector_params"]["arm_steps"] == 3
    assert out["shipped"]["params"]["forecast_greybox_window"] == 40
    g = out["results"]["gain_ramp"]["detectors"]
    assert g["shipped/fixed"]["falls"] == 3 and g["shipped/fixed"]["recall"] == 1.0
    # the executed torque differs from the command from the ramp's first step: the mismatch warns first
    assert g["shipped_mismatch/fixed"]["recall"] == 1.0
    assert g["shipped/fixed"]["lead_median_s"] == g["shipped_mismatch/fixed"]["lead_median_s"] > 3.0
    assert "| shipped | fixed: 0.3750 |" in (tmp_path / "harm_benchmark.md").read_text()


def test_the_recorded_command_is_the_one_that_ran(tmp_path):
    """Run as a module, the command written into the results keeps every argument (it dropped the first)."""
    import json
    import subprocess
    import sys
    args = ["--model", "tests/fixtures/pendulum_h3_v1.npz", "--calibration", "none", "--forecast", "0", "--n-cal", "6",
            "--n-nominal-test", "2", "--n-test", "1", "--n-ceiling", "0", "--families", "mass_2_5",
            "--out", str(tmp_path)]
    subprocess.run([sys.executable, "-m", "salsa_ros.tools.harm_benchmark", *args], check=True, capture_output=True)
    cmd = json.loads((tmp_path / "harm_benchmark.json").read_text())["command"]
    assert cmd == "python -m salsa_ros.tools.harm_benchmark " + " ".join(args)
    assert HB.main(args) == 0
    assert json.loads((tmp_path / "harm_benchmark.json").read_text())["command"] == "salsa-benchmark harm " + \
        " ".join(args)
