# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-benchmark harm-lunarlander: seeds disjoint from the other benchmarks', the engine-power plant's input,
and the bookkeeping of a small run (exposure = the steps of operation, failures = the env's crashes)."""
from dataclasses import asdict

import numpy as np
import pytest

from salsa_ros.tools import harm_benchmark as HB
from salsa_ros.tools import harm_benchmark_cartpole as HBC
from salsa_ros.tools import harm_benchmark_lunarlander as HBL
from salsa_ros.tools import harm_scenarios as HS
from salsa_ros.tools import harm_scenarios_cartpole as HC
from salsa_ros.tools import harm_scenarios_lunarlander as HL


def _seed_ranges(seed_cal, seed_test, families, cfg):
    c = asdict(cfg)
    out = [range(seed_cal, seed_cal + c["n_cal"])]
    for i, fam in enumerate(families):
        n = c["n_nominal_test"] if fam == "nominal" else c["n_test"]
        assert n <= 10000  # a family's seeds stay below the next family's
        out.append(range(seed_test + 10000 * i, seed_test + 10000 * i + n))
    return out


def test_seeds_are_disjoint_from_the_pendulum_and_cartpole_benchmarks():
    big = HBL.LunarLanderHarmConfig(n_cal=5000, n_nominal_test=5000)
    lunar = _seed_ranges(HBL.SEED_CAL, HBL.SEED_TEST, HL.FAMILIES, big)
    others = (_seed_ranges(HB.SEED_CAL, HB.SEED_TEST, HS.FAMILIES, HB.HarmConfig(n_cal=90000))
              + _seed_ranges(HBC.SEED_CAL, HBC.SEED_TEST, HC.FAMILIES, HBC.CartPoleHarmConfig(n_cal=90000))
              + [range(7_400_000, 7_410_000)])  # harm_scenarios_cartpole's recordings
    seen = set()
    for r in lunar:
        assert not seen & set(r)
        seen |= set(r)
    for r in others:
        assert not seen & set(r)


def test_engine_power_plant_sees_the_envs_actuator_map():
    from salsa_ros.tools.envs import engine_power_batch, engine_powers
    a = np.array([[-0.5, 0.4], [0.0, -0.5], [1e-9, 0.51], [0.6, -0.7], [2.0, -3.0]])
    p = engine_power_batch(a)
    np.testing.assert_allclose(p, [[0, 0], [0, 0], [0.5, 0.51], [0.8, -0.7], [1.0, -1.0]])
    for row, q in zip(a, p):
        assert engine_powers(row) == pytest.approx((q[0], abs(q[1])))


@pytest.fixture(scope="module")
def small():
    cfg = HBL.LunarLanderHarmConfig(n_cal=6, n_nominal_test=4, n_test=2, horizon=10, members=2)
    return cfg, HBL.run(cfg)


def test_small_run_scores_every_family_over_its_operation(small):
    cfg, out = small
    from salsa_ros import load_model
    model = load_model(cfg.model)
    assert set(out["results"]) == set(HL.FAMILIES)
    assert out["fixed_thresholds"]["rho_persistence@shipped"] == 1.30
    assert out["safe_set"] == "obs[0] in [-1, 1]; obs[4] in [-0.8, 0.8]; linear(0, 1, 0, 1, 0, 0, 0, 0) in [-0.4, inf]"
    nom = HL.simulate_family("nominal", model, HBL.SEED_TEST + np.arange(cfg.n_nominal_test))
    hours = HL.operation_mask(nom).sum() * HL.DT / 3600.0
    assert hours < nom.obs.shape[0] * HL.N_STEPS * HL.DT / 3600.0 / 1.5  # the landings end operation early
    for key in ("rho_persistence@shipped/fixed", "danger@0.5/fixed", "state_novelty/per_hour"):
        d = out["results"]["nominal"]["detectors"][key]
        assert d["hours"] == pytest.approx(hours)
        assert d["per_hour"] == pytest.approx(d["onsets"] / hours)
    for fam in HL.HARMFUL + HL.HARMLESS:  # the failures counted are the family's crashes after its onset
        ep = HL.simulate_family(fam, model, HBL.SEED_TEST + 10000 * list(HL.FAMILIES).index(fam)
                                + np.arange(cfg.n_test))
        assert out["results"][fam]["fell"] == int(ep.failed.sum())
        d = out["results"][fam]["detectors"]["danger@0.5/fixed"]
        assert set(d) >= {"recall", "lead_median_s", "no_fall_alarmed", "falls"}
    assert out["results"]["gravity_2x"]["fell"] == cfg.n_test


def test_small_run_arms_the_danger_detector_at_once_when_no_nominal_episode_leaves_the_set(small):
    # a landing ends operation inside the set: that is no exit, so the arm rule stays 1 (an exit counted at
    # every landing would make it the longest nominal episode, several hundred steps, and never arm)
    cfg, out = small
    from salsa_ros import load_model
    from salsa_ros.runtime import forecast as F
    cal = HL.simulate_family("nominal", load_model(cfg.model), HBL.SEED_CAL + np.arange(cfg.n_cal))
    op = HL.operation_mask(cal)
    assert (F.parse_safe_set(HBL.SAFE_SET).inside(cal.obs) | ~op).all()
    assert (cal.window_end < HL.N_STEPS).any()
    assert out["arm_steps"] == 1


def test_plant_report_has_the_raw_action_fit_and_the_step_spread(small):
    _, out = small
    p = out["plant"]
    assert len(p["raw_action_residual_rms"]) == len(p["step_change_std"]) == len(p["residual_rms"]) == 8
    assert p["noise"] == "residual"
