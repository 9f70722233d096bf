# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The salsa/ environments: API conformance, physics, and the hovering reward."""
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.utils.env_checker import check_env

from salsa_ros.tools.envs import (CARTPOLE_ID, HOVER_ID, PENDULUM_ID, engine_powers, hover_reward, hover_shaping,
                                  make_env, register_envs, set_env_params)

ALL_IDS = [PENDULUM_ID, CARTPOLE_ID, HOVER_ID]


def test_register_is_idempotent():
    assert register_envs() == ALL_IDS
    assert register_envs() == ALL_IDS
    for env_id in ALL_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env(env_id):
    env = make_env(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pendulum's asymmetric [-2, 2] box is a known warning
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollouts_are_reproducible(env_id):
    def rollout():
        env = make_env(env_id)
        env.reset(seed=3)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(40):
            a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
            o, r, te, tr, _ = env.step(a)
            out.append(np.r_[o, r])
            if te or tr:
                break
        return np.array(out)
    np.testing.assert_array_equal(rollout(), rollout())


# --- Pendulum -------------------------------------------------------------------
def _pendulum_expected(th, thdot, u, g, m, length, dt=0.05):
    newthdot = np.clip(thdot + (3 * g / (2 * length) * math.sin(th) + 3.0 / (m * length ** 2) * u) * dt, -8, 8)
    return th + newthdot * dt, newthdot


@pytest.mark.parametrize("g,m,length", [(10.0, 1.0, 1.0), (15.0, 1.1, 1.0), (9.81, 1.4, 0.8)])
def test_pendulum_one_step_matches_equation(g, m, length):
    env = make_env(PENDULUM_ID, g=g, m=m, l=length)
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.7, -1.3])
    obs, *_ = env.step(np.array([1.5], dtype=np.float32))
    th, thdot = _pendulum_expected(0.7, -1.3, 1.5, g, m, length)
    np.testing.assert_allclose(env.unwrapped.state, [th, thdot], rtol=1e-6)  # gymnasium mixes float32
    np.testing.assert_allclose(obs, [math.cos(th), math.sin(th), thdot], rtol=1e-6)


def test_pendulum_default_matches_stock_and_runtime_change_takes_effect():
    ours, stock = make_env(PENDULUM_ID), gym.make("Pendulum-v1")
    o1, _ = ours.reset(seed=5)
    o2, _ = stock.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(10):
        a = np.array([0.3], dtype=np.float32)
        np.testing.assert_array_equal(ours.step(a)[0], stock.step(a)[0])
    assert ours.spec.max_episode_steps == 200
    # change gravity and mass mid-episode (the sim node's fault injection)
    assert ours.unwrapped.set_params(g=15.0, m=1.1) == {"g": 15.0, "m": 1.1, "l": 1.0}
    th, thdot = ours.unwrapped.state
    ours.step(np.array([0.3], dtype=np.float32))
    np.testing.assert_allclose(ours.unwrapped.state, _pendulum_expected(th, thdot, 0.3, 15.0, 1.1, 1.0), rtol=1e-6)
    with pytest.raises(ValueError, match="'m'"):
        ours.unwrapped.set_params(m=-1.0)


def test_stock_pendulum_accepts_mass_and_set_env_params():
    env = make_env("Pendulum-v1", g=12.0, m=1.3)
    assert (env.unwrapped.g, env.unwrapped.m) == (12.0, 1.3)
    assert set_env_params(env, g=9.0) == {"g": 9.0}
    with pytest.raises(ValueError, match="no parameter"):
        set_env_params(env, gravity=1.0)


def test_pendulum_episode_truncates_at_200():
    env = make_env(PENDULUM_ID)
    env.reset(seed=0)
    for t in range(200):
        _, _, te, tr, _ = env.step(np.zeros(1, dtype=np.float32))
        assert not te and tr == (t == 199)


# --- CartPole --------------------------------------------------------------------
@pytest.mark.parametrize("a", [1.0, -1.0, 0.37, -0.8, 0.0])
def test_cartpole_force_is_action_times_force_mag(a):
    ours = make_env(CARTPOLE_ID).unwrapped
    stock = CartPoleEnv()
    ours.reset(seed=1)
    stock.reset(seed=1)
    stock.force_mag = abs(a) * ours.force_mag  # stock applies +-force_mag for action 1 / 0
    for _ in range(5):
        o1, r1, *_ = ours.step(np.array([a], dtype=np.float32))
        o2, r2, *_ = stock.step(1 if a >= 0 else 0)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-7)
        assert r1 == r2 == 1.0


def test_cartpole_one_step_velocity_change_is_analytic():
    env = make_env(CARTPOLE_ID).unwrapped
    env.reset(seed=0)
    # At rest and upright: x_acc = (F / M) (1 + (m_p / M) / (4/3 - m_p / M)), M = m_c + m_p;
    # theta_acc = -(F / M) / (l (4/3 - m_p / M)). Euler updates the velocities by tau * acc.
    M, mp, length = 1.1, 0.1, 0.5
    for a, force in ((0.5, 5.0), (-0.25, -2.5), (3.0, 10.0)):   # 3.0 is clipped to 1
        env.state = np.zeros(4)
        obs, *_ = env.step(np.array([a], dtype=np.float32))
        xacc = force / M * (1 + (mp / M) / (4 / 3 - mp / M))
        thetaacc = -force / M / (length * (4 / 3 - mp / M))
        np.testing.assert_allclose(obs, [0, env.tau * xacc, 0, env.tau * thetaacc], rtol=1e-6, atol=1e-9)


def test_cartpole_set_params_updates_derived_masses():
    env = make_env(CARTPOLE_ID).unwrapped
    p = env.set_params(masspole=0.3, length=0.7)
    assert p["masspole"] == 0.3 and env.total_mass == pytest.approx(1.3)
    assert env.polemass_length == pytest.approx(0.21)
    with pytest.raises(ValueError, match="no parameter"):
        env.set_params(mass=1.0)


def test_hover_set_gravity_changes_the_running_world():
    env = make_env(HOVER_ID)
    env.reset(seed=0)
    assert env.unwrapped.set_params(gravity=-5.0)["gravity"] == -5.0
    assert tuple(env.unwrapped.world.gravity) == (0.0, -5.0)
    with pytest.raises(ValueError, match="gravity"):
        env.unwrapped.set_params(gravity=3.0)


def test_cartpole_truncates_at_1000_with_return_1000():
    env = make_env(CARTPOLE_ID)
    env.reset(seed=0)
    env.unwrapped.x_threshold = env.unwrapped.theta_threshold_radians = np.inf  # nothing can fail
    total, t = 0.0, 0
    while True:
        _, r, te, tr, _ = env.step(np.zeros(1, dtype=np.float32))
        total, t = total + r, t + 1
        if te or tr:
            break
    assert (t, total, te, tr) == (1000, 1000.0, False, True)


def test_cartpole_terminates_as_v1():
    env = make_env(CARTPOLE_ID)
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.0, 0.0, 0.25, 0.0])  # past 12 degrees already
    _, r, te, tr, _ = env.step(np.zeros(1, dtype=np.float32))
    assert te and not tr and r == 1.0


# --- LunarLander hovering --------------------------------------------------------------
def test_hover_reward_function_on_crafted_observations():
    obs0 = np.array([0.3, 0.6, 0, 0, 0, 0, 0, 0])   # distance 0.5 from (0, 0.2)
    obs1 = np.array([0.0, 0.2, 0, 0, 0, 0, 0, 0])   # on target
    assert hover_shaping(0.3, 0.6) == pytest.approx(-50.0)
    r, s = hover_reward(None, obs0, [0.0, 0.0], failed=False)
    assert (r, s) == (pytest.approx(0.2), pytest.approx(-50.0))   # first step: survival bonus only
    r, s = hover_reward(-50.0, obs1, [0.0, 0.0], failed=False)
    assert (r, s) == (pytest.approx(50.2), pytest.approx(0.0))
    r, _ = hover_reward(-50.0, obs1, [0.6, -0.8], failed=False)   # main 0.8, side 0.8
    assert r == pytest.approx(50.0 + 0.2 - 0.30 * 0.8 - 0.03 * 0.8)
    r, _ = hover_reward(-50.0, obs1, [0.6, -0.8], failed=True)
    assert r == -300.0
    assert engine_powers([-0.5, 0.4]) == (0.0, 0.0)
    assert engine_powers([2.0, -3.0]) == (1.0, 1.0)


def _place(env, x_obs, y_obs):
    """Move the lander and its legs so its observation reads (x_obs, y_obs), at rest."""
    from gymnasium.envs.box2d.lunar_lander import LEG_DOWN, SCALE, VIEWPORT_H, VIEWPORT_W
    u = env.unwrapped
    px = x_obs * (VIEWPORT_W / SCALE / 2) + VIEWPORT_W / SCALE / 2
    py = y_obs * (VIEWPORT_H / SCALE / 2) + u.helipad_y + LEG_DOWN / SCALE
    dx, dy = px - u.lander.position[0], py - u.lander.position[1]
    for body in [u.lander, *u.legs]:
        body.position = (body.position[0] + dx, body.position[1] + dy)
        body.linearVelocity = (0.0, 0.0)
        body.angularVelocity = 0.0
    u.lander.angle = 0.0


def _stock_shaping(o):
    return (-100 * np.sqrt(o[0] ** 2 + o[1] ** 2) - 100 * np.sqrt(o[2] ** 2 + o[3] ** 2)
            - 100 * abs(o[4]) + 10 * o[6] + 10 * o[7])


def test_hover_shaping_survival_and_fuel_match_appendix_and_stock():
    hover = make_env(HOVER_ID)
    stock = gym.make("LunarLander-v3", continuous=True)
    o_h, _ = hover.reset(seed=7)
    o_s, _ = stock.reset(seed=7)
    np.testing.assert_array_equal(o_h, o_s)
    for env in (hover, stock):
        _place(env, 0.25, 0.9)
    a0 = np.zeros(2, dtype=np.float32)
    o_h, *_ = hover.step(a0)   # re-bases both shaping potentials at the crafted state
    o_s, *_ = stock.step(a0)
    np.testing.assert_allclose(o_h[:2], [0.25, 0.9], atol=0.01)
    for action in ([0.6, -0.8], [0.0, 0.0], [1.0, 0.7], [-0.3, 0.2], [0.1, 0.55]):
        a = np.array(action, dtype=np.float32)
        o1_h, r_h, te_h, _, _ = hover.step(a)
        o1_s, r_s, te_s, _, _ = stock.step(a)
        np.testing.assert_array_equal(o1_h, o1_s)   # same physics, same dispersion noise
        assert not te_h and not te_s
        m_power, s_power = engine_powers(a)
        fuel = 0.30 * m_power + 0.03 * s_power
        shaping_diff = hover_shaping(o1_h[0], o1_h[1]) - hover_shaping(o_h[0], o_h[1])
        assert r_h == pytest.approx(shaping_diff + 0.2 - fuel, abs=1e-4)
        stock_fuel = _stock_shaping(o1_s) - _stock_shaping(o_s) - r_s
        assert stock_fuel == pytest.approx(fuel, abs=1e-3)   # fuel penalties unchanged
        o_h, o_s = o1_h, o1_s


def test_hover_touching_ground_is_terminal_minus_300_without_landing_bonus():
    env = make_env(HOVER_ID)
    env.reset(seed=0)
    rewards = []
    for _ in range(1000):   # engines off: the lander falls and touches the ground
        _, r, te, tr, info = env.step(np.zeros(2, dtype=np.float32))
        rewards.append(r)
        if te or tr:
            break
    assert te and not tr and rewards[-1] == -300.0
    assert info["ground_contact"] or info["crashed"]
    assert max(rewards[:-1]) < 5.0   # no leg-contact or landing bonus before it


def test_hover_out_of_bounds_is_terminal_minus_300():
    env = make_env(HOVER_ID)
    env.reset(seed=0)
    _place(env, 1.05, 0.8)
    _, r, te, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert te and r == -300.0 and info["out_of_bounds"]


def test_hover_time_limit_is_1000():
    assert make_env(HOVER_ID).spec.max_episode_steps == 1000
