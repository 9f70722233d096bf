# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The LunarLander harm families (salsa_ros.tools.harm_scenarios_lunarlander): the nominal family is the env
unchanged, nothing changes before the onset, the failure is the env's failing termination (not a landing),
and the harmful changes make the lander crash more often than nominal operation."""
from pathlib import Path

import numpy as np
import pytest

from salsa_ros.tools import harm_scenarios_lunarlander as HL

MODEL = Path(__file__).resolve().parents[1] / "salsa_ros" / "models" / "lunarlander_h3.npz"
SEEDS = np.arange(6) + 6_000


@pytest.fixture(scope="module")
def model():
    from salsa_ros import load_model
    return load_model(MODEL)


@pytest.fixture(scope="module")
def nominal(model):
    return HL.simulate_family("nominal", model, SEEDS)


def test_nominal_family_is_the_env_unchanged(model, nominal):
    from salsa_ros.tools.envs import make_env
    env = make_env(HL.ENV_ID)
    for i, s in enumerate(SEEDS[:2]):
        o, _ = env.reset(seed=int(s))
        prev = np.zeros(2)
        for t in range(nominal.window_end[i]):
            np.testing.assert_array_equal(nominal.obs[i, t], o)
            a = np.clip(model.fast.step(np.asarray(o, np.float64), prev).action, -1, 1)
            np.testing.assert_array_equal(nominal.action[i, t], a)
            o, _, term, trunc, _ = env.step(a.astype(np.float32))
            prev = a
        assert term or trunc  # the episode ends where the env ended it
    env.close()
    assert (nominal.t_onset == -1).all()


@pytest.mark.parametrize("family", [f for f in HL.FAMILIES if f != "nominal"])
def test_nothing_changes_before_the_onset_and_something_after(model, nominal, family):
    import gymnasium.envs.box2d.lunar_lander as LL
    ep = HL.simulate_family(family, model, SEEDS)
    assert LL.MAIN_ENGINE_POWER == 13.0  # the thrust the gain family scales is restored
    assert ((ep.t_onset >= HL.ONSET[0]) & (ep.t_onset <= HL.ONSET[1])).all()
    changed = 0
    for i in range(len(SEEDS)):
        k = ep.t_onset[i]
        np.testing.assert_array_equal(ep.obs[i, :k], nominal.obs[i, :k])
        np.testing.assert_array_equal(ep.action[i, :k], nominal.action[i, :k])
        n = min(ep.window_end[i], nominal.window_end[i])
        changed += not (np.array_equal(ep.obs[i, k:n], nominal.obs[i, k:n])
                        and np.array_equal(ep.action[i, k:n], nominal.action[i, k:n]))
    assert changed == len(SEEDS)


def test_side_stuck_executes_full_side_thrust_of_its_drawn_sign(model):
    ep = HL.simulate_family("side_stuck", model, SEEDS)
    for i in range(len(SEEDS)):
        k, e = ep.t_onset[i], ep.window_end[i]
        assert ep.fault_param[i] in (-1.0, 1.0)
        assert (ep.action[i, k:e, 1] == ep.fault_param[i]).all()


def test_a_failure_is_the_envs_crash_and_a_landing_is_not(model, nominal):
    # nominal episodes that ended early came to rest at the ground (y ~ 0): the env's successful termination
    # (its contact flags may read 0 on a body at rest, so the test reads the state)
    landed = (nominal.window_end < HL.N_STEPS) & (nominal.t_fail < 0)
    assert landed.any()
    for i in np.flatnonzero(landed):
        last = nominal.obs[i, nominal.window_end[i] - 1]
        assert abs(last[1]) < 0.05 and np.abs(last[2:4]).max() < 0.01
    ep = HL.simulate_family("gravity_2x", model, SEEDS)
    assert ep.failed.all()  # twice the gravity: the lander hits the ground too fast to stop
    np.testing.assert_array_equal(ep.t_fail, ep.window_end)
    assert (ep.t_fail > ep.t_onset).all()


@pytest.mark.parametrize("family", ["main_gain_ramp", "side_stuck", "gravity_2x"])
def test_harmful_families_crash_more_often_than_nominal(model, nominal, family):
    ep = HL.simulate_family(family, model, SEEDS)
    assert ep.failed.sum() >= len(SEEDS) - 1 > nominal.failed.sum()


def test_harmless_families_mostly_land(model):
    for family in HL.HARMLESS:
        ep = HL.simulate_family(family, model, SEEDS)
        assert ep.failed.sum() <= 1, family


def test_sensor_noise_reaches_the_observation_only(model, nominal):
    ep = HL.simulate_family("sensor_noise", model, SEEDS[:1])
    k = ep.t_onset[0]
    d = ep.obs[0, k] - nominal.obs[0, k]  # the same true state at the onset step, seen with noise
    assert (d[:6] != 0).all() and (d[6:] == 0).all() and np.abs(d).max() < 0.06
    assert ep.theta[0, k] == nominal.theta[0, k]
