# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The cart-pole early-warning scenarios: physics equal to the environment's, faults and labels as documented.

Seeds are fixed in advance (0..39); every check is against something computed independently here
(gymnasium's ContinuousCartPole, the true trajectory of a fault-free twin episode, the kernel's command).
"""
import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.tools import ew_scenarios as S

SEEDS = np.arange(40)


@pytest.fixture(scope="module")
def cartpole():
    return load_model("salsa_ros/models/cartpole_h3.npz")


@pytest.mark.parametrize("seed", [0, 7])
def test_batched_cartpole_matches_the_environment(seed):
    from salsa_ros.tools.envs import CARTPOLE_ID, make_env
    env = make_env(CARTPOLE_ID)
    o, _ = env.reset(seed=seed)
    s = S.cartpole_reset(seed)[None]
    np.testing.assert_allclose(s[0], o, atol=1e-7)  # the env returns float32
    s = np.array(env.unwrapped.state, dtype=np.float64)[None]
    rng = np.random.default_rng(seed)
    for t in range(60):
        a = np.float32(rng.uniform(-1, 1))
        env.unwrapped.state = s[0].copy()
        _, _, term, _, _ = env.step(np.array([a]))
        s = S.cartpole_step(s, np.array([float(a) * 10.0]))
        np.testing.assert_allclose(s[0], np.asarray(env.unwrapped.state, dtype=np.float64), rtol=0, atol=1e-6)
        assert term == bool(abs(s[0, 0]) > S.CARTPOLE_X_LIMIT or abs(s[0, 2]) > S.CARTPOLE_THETA_LIMIT)
        if term:
            break


def test_failures_are_the_first_terminating_state_after_the_onset(cartpole):
    ep = S.simulate_cartpole("cartpole_impulse", cartpole, SEEDS)
    assert ep.failed.any() and (ep.valid & ~ep.failed).any()  # falls and recoveries both happen
    for i in np.flatnonzero(ep.valid):
        on, tf = ep.t_onset[i], ep.t_fail[i]
        assert ep.window_start[i] == ep.t_arm[i] and on >= ep.t_arm[i] + S.CARTPOLE_ONSET_DELAY[0]
        over = np.abs(ep.theta[i]) > S.CARTPOLE_THETA_LIMIT
        if tf >= 0:
            assert tf >= on and ep.window_end[i] == tf
            # the first step from the onset on whose state has failed (|x| may be the cause instead)
            assert not over[on:tf].any()
        else:
            assert not over[ep.t_arm[i]:].any() and ep.window_end[i] == S.CARTPOLE_STEPS


def test_impulse_is_a_jump_of_theta_dot_at_the_onset_against_a_fault_free_twin(cartpole):
    imp = S.simulate_cartpole("cartpole_impulse", cartpole, SEEDS)
    nom = S.simulate_cartpole("cartpole_nominal", cartpole, SEEDS)
    for i in np.flatnonzero(imp.valid)[:10]:
        on = imp.t_onset[i]
        np.testing.assert_array_equal(imp.theta[i, :on], nom.theta[i, :on])  # the same episode until the push
        assert imp.thdot[i, on] - nom.thdot[i, on] == pytest.approx(imp.fault_param[i], abs=1e-12)
        assert 0.2 <= abs(imp.fault_param[i]) <= 1.5


def test_sensor_delay_shows_the_state_of_d_steps_earlier(cartpole):
    ep = S.simulate_cartpole("cartpole_sensor_delay", cartpole, SEEDS, force_noise=0.0, sensor_noise=(0, 0, 0, 0))
    for i in np.flatnonzero(ep.valid)[:10]:
        on, d = ep.t_onset[i], int(ep.fault_param[i])
        end = ep.window_end[i]
        assert 2 <= d <= 8
        np.testing.assert_allclose(ep.obs[i, on:end, 2], ep.theta[i, on - d:end - d], atol=0)
        np.testing.assert_allclose(ep.obs[i, :on, 2], ep.theta[i, :on], atol=0)


def test_gain_loss_executes_k_times_the_command(cartpole):
    ep = S.simulate_cartpole("cartpole_gain_loss", cartpole, SEEDS)
    for i in np.flatnonzero(ep.valid)[:10]:
        on, end, k = ep.t_onset[i], ep.window_end[i], ep.fault_param[i]
        cmd = cartpole.fast.step(ep.obs[i, :end], ep.prev_action[i, :end]).action
        np.testing.assert_allclose(ep.action[i, :on], cmd[:on], atol=1e-12)
        np.testing.assert_allclose(ep.action[i, on:end], np.clip(k * cmd[on:end], -1, 1), atol=1e-12)
        np.testing.assert_array_equal(ep.prev_action[i, 1:end], ep.action[i, :end - 1])  # executed a_{t-1}


def test_refuses_other_families_and_models(cartpole):
    with pytest.raises(ValueError, match="cartpole scenarios"):
        S.simulate_cartpole("pendulum_nominal", cartpole, SEEDS[:2])
    with pytest.raises(ValueError, match="obs_dim 4"):
        S.simulate_cartpole("cartpole_nominal", load_model("salsa_ros/models/pendulum_h3.npz"), SEEDS[:2])
