# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-benchmark harm-cartpole: its exposure (steps before a termination), its bookkeeping on a small run, and
the CartPole simulator as the forecast's plant."""
import numpy as np
import pytest

from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_benchmark_cartpole as HBC
from salsa_ros.tools import harm_scenarios_cartpole as HC


def test_alive_mask_stops_at_the_termination():
    z = np.zeros(2)
    ep = S.Episodes("x", z, np.zeros((2, 6, 4)), z, z, z, z, z, z, np.array([-1, 3]), z, z, z)
    np.testing.assert_array_equal(HBC.alive_mask(ep), [[1, 1, 1, 1, 1, 1], [1, 1, 1, 0, 0, 0]])


@pytest.fixture(scope="module")
def small():
    cfg = HBC.CartPoleHarmConfig(n_cal=4, n_nominal_test=4, n_test=3, n_ceiling=0, forecast=0)
    return cfg, HBC.run(cfg)


def test_small_run_scores_every_family_over_the_operation_before_termination(small):
    cfg, out = small
    from salsa_ros import load_model
    model = load_model(cfg.model)
    assert set(out["results"]) == set(HC.FAMILIES)
    nom = HC.simulate_family("nominal", model, HBC.SEED_TEST + np.arange(cfg.n_nominal_test))
    hours = HBC.alive_mask(nom).sum() * HC.DT / 3600.0
    d = out["results"]["nominal"]["detectors"]["rho_persistence@shipped/fixed"]
    assert d["hours"] == pytest.approx(hours)
    assert d["per_hour"] == pytest.approx(d["onsets"] / hours)
    assert out["fixed_thresholds"]["rho_persistence@shipped"] == 1.0685
    for fam in HC.FAMILIES:  # the falls counted are the family's terminations after its onset
        ep = HC.simulate_family(fam, model, HBC.SEED_TEST + 10000 * list(HC.FAMILIES).index(fam)
                                + np.arange(cfg.n_nominal_test if fam == "nominal" else cfg.n_test))
        assert out["results"][fam]["fell"] == int(ep.failed.sum())


def test_cartpole_sim_plant_is_the_physics_and_forecasts_a_fall_it_cannot_catch():
    from salsa_ros import load_model
    from salsa_ros.runtime import forecast as F
    from salsa_ros.tools.sim_plants import CartPoleSimPlant
    plant = CartPoleSimPlant()
    s = np.array([[0.1, -0.2, 0.03, 0.4], [0.0, 0.0, 0.0, 0.0]])
    a = np.array([[0.5], [-2.0]])  # beyond the limit: clipped to -1 (-10 N)
    np.testing.assert_array_equal(plant.step(s, a), S.cartpole_step(s, np.array([5.0, -10.0])))
    model = load_model(HBC.DEFAULT_MODEL)
    fc = F.Forecaster(model.fast, plant, "cartpole", 40, 2)
    obs = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.15, 3.0]])  # at rest; leaning 8.6 deg and falling fast
    p = fc.forecast(obs, np.zeros((2, 1))).exit_probability
    assert p[0] == 0.0 and p[1] == 1.0


def test_a_salsa_calibrate_file_is_scored_at_its_own_thresholds(tmp_path):
    import yaml
    from salsa_ros import load_model
    from salsa_ros.runtime import detectors as D
    from salsa_ros.tools import harm_benchmark as HB
    from salsa_ros.tools.calibrate import main as calibrate
    model = load_model(HBC.DEFAULT_MODEL)
    rec = tmp_path / "nominal.npz"
    HC.write_nominal_recording(rec, model, 7_500_000 + np.arange(240))  # seeds of neither calibration nor test
    cal = tmp_path / "cal.yaml"
    assert calibrate([HBC.DEFAULT_MODEL, str(rec), "--rate-per-episode", "0.05", "--detector", "obs_novelty",
                      "--raise-steps", "1", "--out", str(cal), "--no-progress"]) == 0
    p = yaml.safe_load(cal.read_text())["detectors"]["obs_novelty"]
    cfg = HBC.CartPoleHarmConfig(n_cal=4, n_nominal_test=6, n_test=2, n_ceiling=0, forecast=0, calibration=str(cal))
    out = HBC.run(cfg)
    assert out["fixed_thresholds"]["obs_novelty@calibrated"] == p["threshold"]
    nom = HC.simulate_family("nominal", model, HBC.SEED_TEST + np.arange(6))
    f = D.FeatureExtractor(model, env="cartpole", kreiss_every=0, raw_obs=True).batch(nom.obs, nom.prev_action)
    score = D.detector_from_params("obs_novelty", p).score_batch(f)
    want = int(HB.onsets((score > p["threshold"]) & HBC.alive_mask(nom)).sum())
    assert out["results"]["nominal"]["detectors"]["obs_novelty@calibrated/fixed"]["onsets"] == want
    # and before the falls of a harmful family: the lead of the first alarm after the onset, as the file's detector
    fi = list(HC.FAMILIES).index("angle_bias_ramp")
    ep = HC.simulate_family("angle_bias_ramp", model, HBC.SEED_TEST + 10000 * fi + np.arange(2))
    f = D.FeatureExtractor(model, env="cartpole", kreiss_every=0, raw_obs=True).batch(ep.obs, ep.prev_action)
    alarm = D.detector_from_params("obs_novelty", p).score_batch(f) > p["threshold"]
    leads = [(ep.t_fail[i] - (ep.t_onset[i] + np.argmax(alarm[i, ep.t_onset[i]:ep.t_fail[i]]))) * HC.DT
             for i in range(2) if ep.t_fail[i] >= 0 and alarm[i, ep.t_onset[i]:ep.t_fail[i]].any()]
    assert leads, "the bias ramp ran the cart off the track unnoticed"
    d = out["results"]["angle_bias_ramp"]["detectors"]["obs_novelty@calibrated/fixed"]
    assert d["lead_median_s"] == pytest.approx(float(np.median(leads)))
