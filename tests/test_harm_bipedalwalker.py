# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The BipedalWalker harm families and benchmark: nothing changes before the onset, each change is the one its
table names, a harmful change makes the walker fall more often than nominal operation, seeds disjoint from the
other harm benchmarks', and a small run's exposure is the operation before the env's termination."""
import numpy as np
import pytest

from salsa_ros.tools import harm_benchmark_bipedalwalker as HBW
from salsa_ros.tools import harm_benchmark_lunarlander as HBL
from salsa_ros.tools import harm_scenarios_bipedalwalker as HW

SEEDS = np.arange(4) + 6_100


@pytest.fixture(scope="module")
def model():
    from salsa_ros import load_model
    return load_model(HBW.DEFAULT_MODEL)


@pytest.fixture(scope="module")
def nominal(model):
    return HW.simulate_family("nominal", model, SEEDS)


@pytest.mark.parametrize("family", [f for f in HW.FAMILIES if f != "nominal"])
def test_nothing_changes_before_the_onset_and_something_after(model, nominal, family):
    ep = HW.simulate_family(family, model, SEEDS)
    assert ((ep.t_onset >= HW.ONSET[0]) & (ep.t_onset <= HW.ONSET[1])).all()
    for i in range(len(SEEDS)):
        k = ep.t_onset[i]
        np.testing.assert_array_equal(ep.obs[i, :k], nominal.obs[i, :k])
        n = min(ep.window_end[i], nominal.window_end[i])
        assert not np.array_equal(ep.obs[i, k:n], nominal.obs[i, k:n])


def test_the_actuator_faults_are_in_the_executed_action(model):
    stuck = HW.simulate_family("knee_stuck", model, SEEDS[:2])
    gain = HW.simulate_family("leg_gain_0_3", model, SEEDS[:2])
    for i in range(2):
        k, e = stuck.t_onset[i], stuck.window_end[i]
        assert (stuck.action[i, k:e, 1] == 1.0).all()
        k, e = gain.t_onset[i], gain.window_end[i]
        assert np.abs(gain.action[i, k:e, :2]).max() <= 0.3 + 1e-12  # 0.3 x a command within [-1, 1]
        assert np.abs(gain.action[i, k:e, 2:]).max() > 0.3              # the other leg untouched


def test_sensor_noise_spares_the_contacts_and_the_lidar(model, nominal):
    ep = HW.simulate_family("sensor_noise", model, SEEDS[:1])
    k = ep.t_onset[0]
    d = ep.obs[0, k] - nominal.obs[0, k]
    assert (d[HW.NOISED] != 0).all()
    assert (np.delete(d, HW.NOISED) == 0).all()


@pytest.mark.parametrize("family", ["leg_gain_0_3", "hull_mass_3x", "freeze_9of10"])
def test_harmful_families_fall_more_often_than_nominal(model, nominal, family):
    ep = HW.simulate_family(family, model, SEEDS)
    assert ep.failed.sum() >= len(SEEDS) - 1 > nominal.failed.sum()
    # reaching the end of the terrain is a termination, not a failure
    assert ((nominal.window_end < HW.N_STEPS) & (nominal.t_fail < 0)).any()


def test_seeds_are_disjoint_from_the_lunarlander_benchmark_and_each_other():
    cal = set(range(HBW.SEED_CAL, HBW.SEED_CAL + 10000))
    test = {HBW.SEED_TEST + 10000 * i + j for i in range(len(HW.FAMILIES)) for j in range(10000)}
    assert not cal & test
    lunar = set(range(HBL.SEED_CAL, HBL.SEED_TEST + 10000 * 10))
    assert not (cal | test) & lunar


def test_small_run_counts_the_operation_before_the_termination(model):
    cfg = HBW.BipedalWalkerHarmConfig(n_cal=3, n_nominal_test=2, n_test=1)
    out = HBW.run(cfg)
    assert set(out["results"]) == set(HW.FAMILIES)
    assert out["fixed_thresholds"]["rho_persistence@shipped"] == 1.14
    nom = HW.simulate_family("nominal", model, HBW.SEED_TEST + np.arange(2))
    hours = HW.operation_mask(nom).sum() * HW.DT / 3600.0
    d = out["results"]["nominal"]["detectors"]["state_novelty/per_hour"]
    assert d["hours"] == pytest.approx(hours)
    assert not any(k.startswith("danger") for k in out["results"]["nominal"]["detectors"])  # forecast off
    fi = list(HW.FAMILIES).index("hull_mass_3x")
    ep = HW.simulate_family("hull_mass_3x", model, HBW.SEED_TEST + 10000 * fi + np.arange(1))
    assert out["results"]["hull_mass_3x"]["fell"] == int(ep.failed.sum())
