# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The CartPole harm families (salsa_ros.tools.harm_scenarios_cartpole): the nominal family is the early-warning
benchmark's nominal CartPole, nothing changes before the onset, and each change is the one the table names."""
from pathlib import Path

import numpy as np
import pytest

from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools import harm_scenarios_cartpole as HC

MODEL = Path(__file__).resolve().parents[1] / "salsa_ros" / "models" / "cartpole_h3.npz"
SEEDS = np.arange(6) + 5_000


@pytest.fixture(scope="module")
def model():
    from salsa_ros import load_model
    return load_model(MODEL)


@pytest.fixture(scope="module")
def nominal(model):
    return HC.simulate_family("nominal", model, SEEDS)


def test_nominal_family_is_the_early_warning_nominal_cartpole(model, nominal):
    ref = S.simulate_cartpole("cartpole_nominal", model, SEEDS)
    np.testing.assert_array_equal(nominal.obs, ref.obs)
    np.testing.assert_array_equal(nominal.action, ref.action)
    np.testing.assert_array_equal(nominal.t_fail, ref.t_fail)
    assert (nominal.t_onset == -1).all()


@pytest.mark.parametrize("family", [f for f in HC.FAMILIES if f != "nominal"])
def test_nothing_changes_before_the_onset_and_something_after(model, nominal, family):
    ep = HC.simulate_family(family, model, SEEDS)
    np.testing.assert_array_equal(ep.t_arm, nominal.t_arm)
    assert (ep.t_onset >= ep.t_arm + S.CARTPOLE_ONSET_DELAY[0]).all()
    for i, t0 in enumerate(ep.t_onset):
        np.testing.assert_array_equal(ep.obs[i, :t0], nominal.obs[i, :t0])
        assert not np.array_equal(ep.obs[i, t0:t0 + 30], nominal.obs[i, t0:t0 + 30]), family


def test_the_delay_shows_the_observation_of_d_steps_earlier(model, nominal):
    for fam, d in (("sensor_delay_8", 8), ("sensor_delay_1", 1)):
        ep = HC.simulate_family(fam, model, SEEDS)
        for i, t0 in enumerate(ep.t_onset):  # at the onset the past is the nominal one
            np.testing.assert_array_equal(ep.obs[i, t0], nominal.obs[i, t0 - d])


def test_pushes_and_bias_draw_their_stated_ranges(model, nominal):
    push = HC.simulate_family("big_push", model, SEEDS)
    assert ((np.abs(push.fault_param) >= 1.5) & (np.abs(push.fault_param) <= 2.5)).all()
    benign = HC.simulate_family("benign_push", model, SEEDS)
    assert ((np.abs(benign.fault_param) >= 0.05) & (np.abs(benign.fault_param) <= 0.3)).all()
    bias = HC.simulate_family("angle_bias_ramp", model, SEEDS)
    assert set(np.abs(bias.fault_param).round(12)) == {0.1}
    # the push is in the true state at the onset step: theta_dot there is the nominal one plus the drawn v
    for i, t0 in enumerate(push.t_onset):
        assert push.thdot[i, t0] - nominal.thdot[i, t0] == pytest.approx(push.fault_param[i], abs=1e-12)
