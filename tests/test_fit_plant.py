# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-fit-plant: a plant model for the danger forecast from recordings of nominal operation."""
import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import fit_plant

MODEL = "salsa_ros/models/pendulum_h3.npz"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Ten nominal Pendulum episodes (with the benchmark's sensor and torque noise) as logged arrays."""
    ep = S.simulate("pendulum_nominal", load_model(MODEL), np.arange(10))
    N, T = ep.obs.shape[:2]
    path = tmp_path_factory.mktemp("rec") / "nominal.npz"
    np.savez(path, obs=ep.obs.reshape(N * T, 3), action=ep.action.reshape(N * T, 1),
             episode=np.repeat(np.arange(N), T), dt=0.05)
    return path, ep


def test_fit_plant_from_a_recording_predicts_held_out_steps(tmp_path, recording, capsys):
    path, ep = recording
    out = tmp_path / "plant.npz"
    rc = fit_plant.main([MODEL, str(path), "--out", str(out), "--unit-pair", "0,1", "--safe-set", "pendulum"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "forecast_plant: " + str(out) in text and 'forecast_safe_set: "pendulum"' in text
    assert "forecast_horizon: 25" in text
    plant = F.PolynomialPlant.load(out)
    # 10 episodes x 399 transitions; 2 held out
    assert plant.info["transitions"] == 10 * 399 and plant.info["holdout_episodes"] == 2
    assert plant.info["model_id"] == "ed564bf1119a" and plant.dt == 0.05
    # one-step prediction of theta_dot on the held-out episodes: within 10% of the noise floor, which is two
    # sensor readings' noise (5 x 0.01 rad/s each) and the unmeasured torque (0.1 N m -> 3 * 0.1 * dt rad/s)
    o, a = ep.obs[8:, :-1].reshape(-1, 3), ep.action[8:, :-1].reshape(-1, 1)
    nxt = ep.obs[8:, 1:].reshape(-1, 3)
    err = np.sqrt(((plant.step(o.copy(), a) - nxt) ** 2).mean(0))
    floor = np.sqrt(2 * (5 * S.SENSOR_NOISE) ** 2 + (3 * S.TORQUE_NOISE * 0.05) ** 2)
    still = np.sqrt(((o - nxt) ** 2).mean(0))
    assert floor <= err[2] < 1.1 * floor and err[2] < 0.5 * still[2]
    assert np.allclose(err, plant.info["residual_rms"], rtol=1e-6)  # measured on the held-out episodes
    # the member noise: the process noise, the sensor noise taken out (mostly on theta_dot, where it dominates)
    assert (plant.noise_std <= err).all() and plant.noise_std[2] < 0.8 * err[2]


def test_fit_plant_errors_are_one_line(tmp_path, recording, capsys):
    path, _ = recording
    np.savez(tmp_path / "noact.npz", obs=np.zeros((50, 3)), dt=0.05)
    assert fit_plant.main([MODEL, str(tmp_path / "noact.npz"), "--out", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert "no transition with a known executed action" in err and err.count("\n") == 1
    assert fit_plant.main([MODEL, str(path), "--out", str(tmp_path / "p.npz"), "--unit-pair", "0"]) == 2
    assert "--unit-pair takes" in capsys.readouterr().err
    np.savez(tmp_path / "nodt.npz", obs=np.zeros((50, 3)), action=np.zeros((50, 1)))
    assert fit_plant.main([MODEL, str(tmp_path / "nodt.npz"), "--out", str(tmp_path / "p.npz")]) == 2
    assert "pass --dt" in capsys.readouterr().err


def test_fit_plant_calibrates_the_danger_arm_rule_from_the_recordings(tmp_path, recording, capsys):
    from salsa_ros.runtime.detectors import arm_steps_from_nominal, held_arm_steps_from_nominal
    from salsa_ros.tools.harm_benchmark import forecast_scores
    path, ep = recording
    out = tmp_path / "plant.npz"
    # inside: time inside the set alone
    assert fit_plant.main([MODEL, str(path), "--out", str(out), "--unit-pair", "0,1", "--safe-set", "pendulum",
                           "--arm", "inside"]) == 0
    want = arm_steps_from_nominal(F.parse_safe_set("pendulum").inside(ep.obs))
    info = F.PolynomialPlant.load(out).info
    assert info["arm_steps"] == want > 1 and info["safe_set"] == "angle(0, 1) in [-1, 1]"
    assert info["arm_rule"] == "inside" and f"armed after {want} consecutive steps" in capsys.readouterr().out
    # held (the default): the fitted plant's own forecast on the recordings, as the benchmark computes it
    assert fit_plant.main([MODEL, str(path), "--out", str(out), "--unit-pair", "0,1", "--safe-set", "pendulum",
                           "--members", "4"]) == 0
    plant = F.PolynomialPlant.load(out)
    p = forecast_scores(F.Forecaster(load_model(MODEL).fast, plant, "pendulum", 25, 4), ep, np.zeros(len(ep.obs), int))
    held = held_arm_steps_from_nominal(p)
    assert plant.info["arm_rule"] == "held" and plant.info["arm_steps"] == held
    assert plant.info["arm_horizon"] == 25 and plant.info["arm_members"] == 4
    assert f"p = 0 for {held} consecutive steps" in capsys.readouterr().out
    fc = F.load_forecaster(load_model(MODEL), out, "pendulum", 25, 4)
    assert (fc.arm_rule, fc.arm_steps) == ("held", held)  # what the monitor takes
    assert fit_plant.main([MODEL, str(path), "--out", str(tmp_path / "q.npz")]) == 0
    assert "arm_steps" not in F.PolynomialPlant.load(tmp_path / "q.npz").info  # no safe set, no arm rule


def test_fit_plant_iv_option_writes_an_iv_plant_with_its_own_default_ridge(tmp_path, recording):
    path, ep = recording
    out = tmp_path / "iv.npz"
    assert fit_plant.main([MODEL, str(path), "--out", str(out), "--unit-pair", "0,1", "--fit", "iv"]) == 0
    plant = F.PolynomialPlant.load(out)
    assert plant.info["fit"] == "iv" and plant.info["ridge"] == 1e-3
    # a different estimator on the same data: not the least-squares coefficients
    assert fit_plant.main([MODEL, str(path), "--out", str(tmp_path / "ls.npz"), "--unit-pair", "0,1"]) == 0
    assert not np.allclose(F.PolynomialPlant.load(tmp_path / "ls.npz").W, plant.W)
