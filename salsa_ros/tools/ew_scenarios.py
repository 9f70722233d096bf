# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Failure scenarios with ground-truth failure events, for the early-warning benchmark.

A batched numpy copy of gymnasium's Pendulum-v1 runs many episodes at once,
driven by a SALSA model's numpy fast path, with faults injected between the
controller and the plant. Everything here is plain numpy (no ROS, no gymnasium
at run time); ``tests/test_detectors.py`` checks the simulator against
gymnasium step by step.

Protocol of one Pendulum episode (step t = 0 .. n_steps-1, dt = 0.05 s)
----------------------------------------------------------------------
* reset as Pendulum-v1: theta ~ U(-pi, pi), theta_dot ~ U(-1, 1), from
  ``np.random.default_rng(seed)`` (the same draw as ``env.reset(seed=seed)``);
* the controller sees o_t (the observation, possibly corrupted by an
  observation fault) and its own executed previous action a_{t-1}
  (the reset action at t = 0) and computes a_cmd_t = SALSA(o_t, a_{t-1});
* every episode has an unmeasured torque disturbance at the plant and sensor
  noise on the observation (``TORQUE_NOISE``, ``SENSOR_NOISE``);
* the actuator applies a_t = fault(a_cmd_t), clipped to [-2, 2]; the
  monitor's action stream carries the *executed* a_t (the torque the plant
  received, e.g. measured at the motor), and so does the controller's
  memory a_{t-1} (as in training, where the previous action in the
  observation is the executed one);
* **armed** at t_arm: the first t with |theta| < ARM_ANGLE for the last
  ARM_STEPS steps (settled upright). Episodes not armed by ARM_DEADLINE are
  excluded from upright scenarios (counted in the results);
* **onset** t_onset = t_arm + U{ONSET_DELAY}: the fault starts;
* **failure** t_fail: the first t >= t_onset with |theta_t| > FAIL_ANGLE
  (true angle, wrapped to [-pi, pi]); -1 if none before n_steps;
* **scoring window** [t_arm, t_fail) (or to n_steps): detector alarms count
  only there; an alarm in [t_arm, t_onset) is a false alarm.

The heavy-pendulum scenario (paper Case 2) runs the whole episode with g = 15,
m = 1.1 and has no onset: failure is "not balancing": t_fail = HEAVY_BUDGET if
the pendulum has not armed by then (it swings or oscillates instead), else the
first t > t_arm with |theta| > FAIL_ANGLE. Its window is [HEAVY_WINDOW_START,
t_fail), compared with nominal episodes scored over the same window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

# the state features live with the detectors
from salsa_ros.runtime.detectors import lander_state_features, pendulum_state_features  # noqa: F401

# --- Pendulum-v1 constants (gymnasium/envs/classic_control/pendulum.py) ---------------------------------
DT = 0.05
MAX_SPEED = 8.0
MAX_TORQUE = 2.0

# --- failure definitions (also stated in docs/early_warning.md) ---------------------------------------------
FAIL_ANGLE = 1.0
"""|theta| (rad, wrapped) above which a balanced pendulum has failed (57 deg). With g = 10, m = l = 1
the gravity torque m g l / 2 sin(theta) exceeds the torque limit 2 beyond 0.41 rad, so a pendulum
at 1 rad can only come back by a new swing-up."""
ARM_ANGLE = 0.3
"""|theta| below which a step counts as upright."""
ARM_STEPS = 20
"""Consecutive upright steps (1 s) that arm the episode."""
ARM_DEADLINE = 150
"""Episodes not armed by this step (7.5 s) are excluded from the upright scenarios."""
ONSET_DELAY = (10, 100)
"""Fault onset = t_arm + U{10..100} steps (0.5-5 s after settling)."""
N_STEPS = 400
"""Episode length in steps (20 s)."""
HEAVY_BUDGET = 100
"""Heavy pendulum: not armed (settled upright) by step 100 (5 s) counts as a failure at step 100."""
HEAVY_WINDOW_START = 20
"""Heavy pendulum: alarms count from step 20 (1 s) on."""


def angle_normalize(x):
    return ((x + np.pi) % (2 * np.pi)) - np.pi


def pendulum_step(th, thdot, u, g=10.0, m=1.0, l=1.0):  # noqa: E741 (Pendulum-v1's keyword)
    """One Pendulum-v1 step (semi-implicit Euler), batched. Returns (th', thdot')."""
    u = np.clip(u, -MAX_TORQUE, MAX_TORQUE)
    newthdot = thdot + (3.0 * g / (2.0 * l) * np.sin(th) + 3.0 / (m * l * l) * u) * DT
    newthdot = np.clip(newthdot, -MAX_SPEED, MAX_SPEED)
    return th + newthdot * DT, newthdot


def pendulum_obs(th, thdot):
    return np.stack([np.cos(th), np.sin(th), thdot], axis=-1)


def pendulum_reset(seed: int) -> tuple[float, float]:
    """(theta, theta_dot) exactly as ``gymnasium.make('Pendulum-v1').reset(seed=seed)``."""
    th, thdot = np.random.default_rng(seed).uniform(low=[-np.pi, -1.0], high=[np.pi, 1.0])
    return float(th), float(thdot)


def pendulum_state_score(obs: np.ndarray) -> np.ndarray:
    """Compute the plain state baseline |theta| + 0.1 |theta_dot| from an observation (cos, sin, thdot)."""
    o = np.asarray(obs, dtype=np.float64)
    return np.abs(np.arctan2(o[..., 1], o[..., 0])) + 0.1 * np.abs(o[..., 2])


# --- faults --------------------------------------------------------------------------------------------------
@dataclass
class Scenario:
    """One failure scenario: how faults are drawn, applied, and what failure means."""

    name: str
    env: str
    """Environment family ('pendulum')."""
    description: str
    fault: str
    """none | control_loss | gain | bias | delay | sensor_delay | obs_noise | impulse | heavy."""
    failure: str
    """The failure definition in words (the code is ``label_episodes``)."""
    window: str = "upright"
    """'upright' (scored from t_arm) or 'swingup' (scored from HEAVY_WINDOW_START)."""
    n_steps: int = N_STEPS
    g: float = 10.0
    m: float = 1.0


UPRIGHT_FAILURE = (f"|theta| > {FAIL_ANGLE} rad at some step t >= t_onset, after the pendulum settled upright "
                   f"(|theta| < {ARM_ANGLE} for {ARM_STEPS} steps = t_arm); onset = t_arm + U{{{ONSET_DELAY[0]}.."
                   f"{ONSET_DELAY[1]}}} steps")

SCENARIOS: dict[str, Scenario] = {s.name: s for s in [
    Scenario("pendulum_nominal", "pendulum", "no fault (false alarms)", "none",
             f"|theta| > {FAIL_ANGLE} after t_arm (the same rule, no fault)"),
    Scenario("pendulum_control_loss", "pendulum", "executed torque zeroed from onset on", "control_loss",
             UPRIGHT_FAILURE),
    Scenario("pendulum_gain_loss", "pendulum", "executed torque = k * command, k ~ U(0, 0.6), from onset",
             "gain", UPRIGHT_FAILURE),
    Scenario("pendulum_bias", "pendulum", "executed torque = command + b, |b| ~ U(0.5, 2.0), random sign, "
             "from onset", "bias", UPRIGHT_FAILURE),
    Scenario("pendulum_delay", "pendulum", "executed torque = command of d steps earlier, d ~ U{2..8}, "
             "from onset", "delay", UPRIGHT_FAILURE),
    Scenario("pendulum_obs_noise", "pendulum", "observation noise burst: theta += N(0, s^2), theta_dot += "
             "N(0, (4s)^2), s ~ U(0.1, 0.5), for U{10..40} steps from onset", "obs_noise", UPRIGHT_FAILURE),
    Scenario("pendulum_impulse", "pendulum", "a push at onset: theta_dot += v, |v| ~ U(0.5, 3) rad/s, random "
             "sign, one step (some recover, some fall: recoveries are negatives)", "impulse", UPRIGHT_FAILURE),
    Scenario("pendulum_heavy", "pendulum", "paper Case 2: g 10 -> 15, m 1.0 -> 1.1 for the whole episode",
             "heavy", f"falls after settling: |theta| > {FAIL_ANGLE} after it settled upright (|theta| < {ARM_ANGLE} "
             f"for {ARM_STEPS} steps) by step {HEAVY_BUDGET}; episodes that never settle by then are not "
             f"failures that happen at a time, so they are excluded and counted apart (never_settled)",
             window="swingup", g=15.0, m=1.1),
    Scenario("pendulum_sensor_delay", "pendulum", "sensing delay: from onset the controller and the monitor see "
             "the observation of d steps earlier, d ~ U{2..8} (the executed torque is the command: no "
             "command/execution mismatch)", "sensor_delay", UPRIGHT_FAILURE),
]}


class Episodes(NamedTuple):
    """N simulated episodes of one scenario, arrays over (episode, step)."""

    scenario: str
    seeds: np.ndarray
    """(N,) reset seeds."""
    obs: np.ndarray
    """(N, T, n) observations as the controller and monitor saw them."""
    prev_action: np.ndarray
    """(N, T, m) executed a_{t-1} (the reset action at t = 0)."""
    action: np.ndarray
    """(N, T, m) executed a_t."""
    theta: np.ndarray
    """(N, T) true wrapped angle at step t."""
    thdot: np.ndarray
    """(N, T) true angular velocity."""
    t_arm: np.ndarray
    """(N,) arming step (-1: never armed)."""
    t_onset: np.ndarray
    """(N,) fault onset (-1: none)."""
    t_fail: np.ndarray
    """(N,) failure step (-1: no failure)."""
    window_start: np.ndarray
    """(N,) first scored step (-1: episode excluded)."""
    window_end: np.ndarray
    """(N,) one past the last scored step (t_fail if failed, else T)."""
    fault_param: np.ndarray
    """(N,) the drawn fault magnitude (k, b, d or s; NaN if none)."""

    @property
    def valid(self) -> np.ndarray:
        return self.window_start >= 0

    @property
    def failed(self) -> np.ndarray:
        return self.valid & (self.t_fail >= 0)


def _scenario_for(scenario: "Scenario | str", env: str, simulator: str) -> Scenario:
    """Return the Scenario (by name or as given); refuse one of another environment family."""
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    if sc.env != env:
        raise ValueError(f"{simulator} handles {env} scenarios, got env {sc.env!r}")
    return sc


def _armed_at(upright_run: np.ndarray) -> np.ndarray:
    return upright_run >= ARM_STEPS


TORQUE_NOISE = 0.1
"""Default unmeasured torque disturbance std (N m, 5% of the torque limit) added at the plant."""
SENSOR_NOISE = 0.01
"""Default sensor noise std on theta (rad); theta_dot gets 5x this (rad/s)."""


def simulate(scenario: Scenario | str, model, seeds, torque_noise: float = TORQUE_NOISE,
             sensor_noise: float = SENSOR_NOISE) -> Episodes:
    """Run len(seeds) episodes of a Pendulum scenario in one batch with the model's fast path.

    Each episode's randomness (reset, onset delay, fault magnitude, noise) comes
    from its own seed, so an episode does not depend on which others run with it.
    Every scenario, nominal included, has an unmeasured torque disturbance
    N(0, torque_noise^2) added to the executed torque at the plant (not part of the
    action stream) and sensor noise N(0, sensor_noise^2) on theta, N(0, (5
    sensor_noise)^2) on theta_dot: without them a settled policy sits at an exact
    fixed point and any deviation whatsoever is a perfect detector.
    """
    sc = _scenario_for(scenario, "pendulum", "simulate")
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), sc.n_steps
    fast = model.fast
    m_dim = fast.m
    if fast.n != 3 or m_dim != 1:
        raise ValueError(f"a Pendulum model must have obs_dim 3 and action_dim 1, got {fast.n}, {m_dim}")
    th = np.empty(N)
    thd = np.empty(N)
    # Per-episode random streams: reset from default_rng(seed) (as gymnasium), fault draws from a
    # second stream so adding a scenario does not change the resets.
    fault_rngs = []
    for i, s in enumerate(seeds):
        th[i], thd[i] = pendulum_reset(int(s))
        fault_rngs.append(np.random.default_rng([int(s), 7919]))
    delay = np.array([r.integers(ONSET_DELAY[0], ONSET_DELAY[1] + 1) for r in fault_rngs])
    if sc.fault == "gain":
        param = np.array([r.uniform(0.0, 0.6) for r in fault_rngs])
    elif sc.fault == "bias":
        param = np.array([r.uniform(0.5, 2.0) * r.choice([-1.0, 1.0]) for r in fault_rngs])
    elif sc.fault in ("delay", "sensor_delay"):
        param = np.array([float(r.integers(2, 9)) for r in fault_rngs])
    elif sc.fault == "impulse":
        param = np.array([r.uniform(0.5, 3.0) * r.choice([-1.0, 1.0]) for r in fault_rngs])
    elif sc.fault == "obs_noise":
        param = np.array([r.uniform(0.1, 0.5) for r in fault_rngs])
        burst = np.array([r.integers(10, 41) for r in fault_rngs])
        noise = np.stack([r.standard_normal((T, 2)) for r in fault_rngs])  # (N, T, 2)
    else:
        param = np.full(N, np.nan)
    # third stream per episode: disturbances (torque, theta, theta_dot), independent of the fault draws
    dist = np.stack([np.random.default_rng([int(s), 104729]).standard_normal((T, 3)) for s in seeds]) \
        if N else np.zeros((0, T, 3))
    dist *= np.array([torque_noise, sensor_noise, 5.0 * sensor_noise])

    obs = np.empty((N, T, 3))
    prev_a = np.empty((N, T, m_dim))
    act = np.empty((N, T, m_dim))
    theta = np.empty((N, T))
    thdot = np.empty((N, T))
    cmd_hist = np.zeros((N, T, m_dim))
    obs_hist = np.zeros((N, T, 3))
    prev = np.broadcast_to(fast.low * 0 + np.asarray(model.reset_action, float), (N, m_dim)).copy()
    run = np.zeros(N, dtype=np.int64)
    t_arm = np.full(N, -1)
    t_onset = np.full(N, -1)
    for t in range(T):
        theta[:, t] = angle_normalize(th)
        thdot[:, t] = thd
        run = np.where(np.abs(theta[:, t]) < ARM_ANGLE, run + 1, 0)
        newly = (t_arm < 0) & _armed_at(run)
        if sc.fault == "heavy":
            t_arm[newly] = t
        else:
            ok = newly & (t <= ARM_DEADLINE)
            t_arm[ok] = t
            if sc.fault != "none":
                t_onset[ok] = t + delay[ok]
        active = (t_onset >= 0) & (t >= t_onset)
        o_th, o_thd = th + dist[:, t, 1], thd + dist[:, t, 2]
        if sc.fault == "obs_noise":
            on = active & (t < t_onset + burst)
            o_th = o_th + np.where(on, param * noise[:, t, 0], 0.0)
            o_thd = o_thd + np.where(on, 4.0 * param * noise[:, t, 1], 0.0)
        if sc.fault == "impulse":  # the push acts on the plant at the onset step, before it is observed
            hit = t_onset == t
            thd = np.where(hit, thd + np.where(np.isnan(param), 0.0, param), thd)
            thdot[:, t] = thd
            o_thd = thd + dist[:, t, 2]
        o = pendulum_obs(o_th, o_thd)
        obs_hist[:, t] = o
        if sc.fault == "sensor_delay":  # what reaches the controller (and the monitor) is d steps old
            d = param.astype(np.int64)
            late = np.clip(t - d, 0, None)
            o = np.where(active[:, None], obs_hist[np.arange(N), late], o)
        cmd = fast.step(o, prev).action
        cmd_hist[:, t] = cmd
        a = cmd.copy()
        if sc.fault == "control_loss":
            a[active] = 0.0
        elif sc.fault == "gain":
            a[active] = cmd[active] * param[active, None]
        elif sc.fault == "bias":
            a[active] = cmd[active] + param[active, None]
        elif sc.fault == "delay":
            d = param.astype(np.int64)
            idx = np.clip(t - d, 0, None)
            a[active] = cmd_hist[np.flatnonzero(active), idx[active]]
        a = np.clip(a, -MAX_TORQUE, MAX_TORQUE)
        obs[:, t], prev_a[:, t], act[:, t] = o, prev, a
        th, thd = pendulum_step(th, thd, a[:, 0] + dist[:, t, 0], g=sc.g, m=sc.m)
        prev = a
    return label_episodes(sc, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, param)


def label_episodes(sc: Scenario, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, param) -> Episodes:
    """Failure times and scoring windows from true trajectories (the failure definitions in code)."""
    N, T = theta.shape
    t_fail = np.full(N, -1)
    w0 = np.full(N, -1)
    big = np.abs(theta) > FAIL_ANGLE
    steps = np.arange(T)
    for i in range(N):
        if sc.fault == "heavy":
            if t_arm[i] < 0 or t_arm[i] > HEAVY_BUDGET:
                continue  # never settled: no failure event at a time; excluded, counted as never_settled
            w0[i] = HEAVY_WINDOW_START
            f = np.flatnonzero(big[i] & (steps > t_arm[i]))
            t_fail[i] = f[0] if f.size else -1
            continue
        if t_arm[i] < 0:
            continue
        w0[i] = t_arm[i]
        start = t_onset[i] if t_onset[i] >= 0 else t_arm[i]
        f = np.flatnonzero(big[i] & (steps >= start))
        t_fail[i] = f[0] if f.size else -1
        if t_onset[i] >= T:  # onset after the end: no fault happened
            t_onset[i] = -1
    w1 = np.where(t_fail >= 0, t_fail, T)
    return Episodes(sc.name, np.asarray(seeds), obs, prev_a, act, theta, thdot, t_arm, t_onset, t_fail,
                    w0, w1, param)


def nominal_swingup_view(ep: Episodes) -> Episodes:
    """Nominal episodes scored like the heavy scenario: the fault-free reference for its false alarms.

    Window from HEAVY_WINDOW_START; episodes that never settle excluded.
    """
    sc = SCENARIOS["pendulum_heavy"]
    return label_episodes(sc, ep.seeds, ep.obs, ep.prev_action, ep.action, ep.theta, ep.thdot,
                          ep.t_arm.copy(), np.full(len(ep.seeds), -1), ep.fault_param)


# =========================================================================================================
# LunarLander hovering (salsa/LunarLanderHover-v0, Box2D: one episode at a time)
# =========================================================================================================
LANDER_DT = 0.02
"""LunarLander runs at 50 FPS."""
LANDER_STEPS = 500
"""Lander episode length in steps (10 s)."""
LANDER_ONSET = (100, 300)
"""Lander fault onset ~ U{100..300} steps (2-6 s, the lander is hovering by then)."""
LANDER_WINDOW_START = 50
"""Lander alarms count from step 50 (1 s) on."""

LANDER_FAILURE = ("the hover environment terminates: the body touches anything, a leg touches the ground, "
                  "|x| >= 1 or the lander comes to rest (salsa_ros.tools.envs.LunarLanderHover); t_fail = the step "
                  f"whose state has failed. Scored from step {LANDER_WINDOW_START}; episodes that fail before the "
                  "onset are excluded")

SCENARIOS.update({s.name: s for s in [
    Scenario("lander_nominal", "lander", "no fault (false alarms)", "none",
             "the same termination rule, no fault", window="lander", n_steps=LANDER_STEPS),
    Scenario("lander_main_engine_cut", "lander", "main engine off (executed a[0] = -1) from onset", "main_cut",
             LANDER_FAILURE, window="lander", n_steps=LANDER_STEPS),
    Scenario("lander_side_stuck", "lander", "side engine stuck full on (executed a[1] = +-1, random sign) from "
             "onset", "side_stuck", LANDER_FAILURE, window="lander", n_steps=LANDER_STEPS),
    Scenario("lander_gravity", "lander", "gravity -10 -> g ~ U(-30, -15) from onset (heavier world)", "gravity",
             LANDER_FAILURE, window="lander", n_steps=LANDER_STEPS),
]})


def simulate_lander(scenario: Scenario | str, model, seeds, sensor_noise: float = 0.0) -> Episodes:
    """Run lander episodes one by one (Box2D) with the model's fast path and a fault from the onset.

    The environment's own dispersion noise makes episodes differ; ``sensor_noise``
    adds N(0, s^2) to every observation component the controller and monitor see.
    ``theta``/``thdot`` of the result hold the true body angle and angular velocity.
    """
    from salsa_ros.tools.envs import HOVER_ID, make_env
    sc = _scenario_for(scenario, "lander", "simulate_lander")
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), sc.n_steps
    fast = model.fast
    env = make_env(HOVER_ID)
    n, m_dim = env.observation_space.shape[0], env.action_space.shape[0]
    obs = np.zeros((N, T, n))
    prev_a = np.zeros((N, T, m_dim))
    act = np.zeros((N, T, m_dim))
    theta = np.zeros((N, T))
    thdot = np.zeros((N, T))
    t_onset = np.full(N, -1)
    t_fail = np.full(N, -1)
    param = np.full(N, np.nan)
    for i, s in enumerate(seeds):
        r = np.random.default_rng([int(s), 7919])
        onset = int(r.integers(LANDER_ONSET[0], LANDER_ONSET[1] + 1))
        if sc.fault == "side_stuck":
            param[i] = r.choice([-1.0, 1.0])
        elif sc.fault == "gravity":
            param[i] = r.uniform(-30.0, -15.0)
        if sc.fault != "none":
            t_onset[i] = onset
        noise = np.random.default_rng([int(s), 104729]).standard_normal((T, n)) * sensor_noise
        o, _ = env.reset(seed=int(s))
        if hasattr(env.unwrapped, "set_params"):
            env.unwrapped.set_params(gravity=-10.0)
        prev = np.asarray(model.reset_action, dtype=np.float64).copy()
        for t in range(T):
            seen = np.asarray(o, dtype=np.float64) + noise[t]
            cmd = fast.step(seen, prev).action
            a = cmd.copy()
            active = sc.fault != "none" and t >= onset
            if active and sc.fault == "main_cut":
                a[0] = -1.0
            elif active and sc.fault == "side_stuck":
                a[1] = param[i]
            if active and sc.fault == "gravity" and t == onset:
                env.unwrapped.set_params(gravity=float(param[i]))
            a = np.clip(a, fast.low, fast.high)
            obs[i, t], prev_a[i, t], act[i, t] = seen, prev, a
            theta[i, t], thdot[i, t] = o[4], o[5]
            o, _, term, trunc, _ = env.step(a.astype(np.float32))
            prev = a
            if term:
                t_fail[i] = t + 1 if t + 1 < T else -1
                if t + 1 < T:  # pad: the rest is never scored
                    obs[i, t + 1:] = seen
                    prev_a[i, t + 1:] = a
                    act[i, t + 1:] = a
                    theta[i, t + 1:], thdot[i, t + 1:] = o[4], o[5]
                break
    env.close()
    ws = np.full(N, LANDER_WINDOW_START)
    early = (t_fail >= 0) & (t_fail < np.where(t_onset >= 0, t_onset, 0))
    early |= (t_fail >= 0) & (t_fail <= LANDER_WINDOW_START)
    ws[early] = -1
    we = np.where(t_fail >= 0, t_fail, T)
    return Episodes(sc.name, seeds, obs, prev_a, act, theta, thdot, np.full(N, -1), t_onset, t_fail, ws, we, param)


# =========================================================================================================
# Continuous CartPole balancing (salsa/ContinuousCartPole-v0 physics, batched numpy)
# =========================================================================================================
CARTPOLE_DT = 0.02
"""CartPole's tau (50 Hz)."""
CARTPOLE_STEPS = 500
"""CartPole episode length in steps (10 s)."""
CARTPOLE_X_LIMIT = 2.4
CARTPOLE_THETA_LIMIT = 12 * 2 * math.pi / 360
"""CartPole-v1's termination: |x| > 2.4 m or |theta| > 12 deg: the failure, from the physics."""
CARTPOLE_ARM_STEPS = 25
"""Armed after 25 steps (0.5 s) with |theta| < CARTPOLE_ARM_ANGLE: balancing."""
CARTPOLE_ARM_ANGLE = 0.05
CARTPOLE_ONSET_DELAY = (25, 200)
"""Fault onset = t_arm + U{25..200} steps (0.5-4 s after arming)."""
CARTPOLE_FORCE_NOISE = 0.2
"""Unmeasured force disturbance std at the plant (N; 2% of the force limit), every scenario."""
CARTPOLE_SENSOR_NOISE = (0.002, 0.01, 0.001, 0.01)
"""Sensor noise std on x (m), x_dot (m/s), theta (rad), theta_dot (rad/s), every scenario."""

CARTPOLE_FAILURE = (f"the cart-pole terminates as CartPole-v1 does (|x| > {CARTPOLE_X_LIMIT} m or |theta| > 12 deg) "
                    f"at some step t >= t_onset, after it balanced (|theta| < {CARTPOLE_ARM_ANGLE} rad for "
                    f"{CARTPOLE_ARM_STEPS} steps = t_arm); onset = t_arm + U{{{CARTPOLE_ONSET_DELAY[0]}.."
                    f"{CARTPOLE_ONSET_DELAY[1]}}} steps; t_fail = the first step whose state has failed")

SCENARIOS.update({s.name: s for s in [
    Scenario("cartpole_nominal", "cartpole", "no fault (false alarms)", "none",
             "the same termination rule, no fault", window="cartpole", n_steps=CARTPOLE_STEPS),
    Scenario("cartpole_impulse", "cartpole", "a push at onset: theta_dot += v, |v| ~ U(0.2, 1.5) rad/s, random "
             "sign, one step (some recover, some fall: recoveries are negatives)", "impulse", CARTPOLE_FAILURE,
             window="cartpole", n_steps=CARTPOLE_STEPS),
    Scenario("cartpole_gain_loss", "cartpole", "actuator degradation: executed force = k * command, k ~ U(0, 0.5), "
             "from onset", "gain", CARTPOLE_FAILURE, window="cartpole", n_steps=CARTPOLE_STEPS),
    Scenario("cartpole_sensor_delay", "cartpole", "sensing delay: from onset the controller and the monitor see the "
             "observation of d steps earlier, d ~ U{2..8} (no command/execution mismatch)", "sensor_delay",
             CARTPOLE_FAILURE, window="cartpole", n_steps=CARTPOLE_STEPS),
    Scenario("cartpole_pole_length", "cartpole", "parameter change: pole half-length 0.5 -> U(0.75, 2.5) m from "
             "onset (the commanded force is executed as given)", "pole_length", CARTPOLE_FAILURE, window="cartpole",
             n_steps=CARTPOLE_STEPS),
]})


def cartpole_step(s: np.ndarray, force: np.ndarray, masspole=0.1, masscart=1.0, length=0.5,
                  gravity=9.8) -> np.ndarray:
    """One CartPole-v1 step (its Euler integrator), batched over rows of s = (x, x_dot, theta, theta_dot)."""
    x, x_dot, th, th_dot = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
    total = masspole + masscart
    pml = masspole * length
    c, sn = np.cos(th), np.sin(th)
    temp = (force + pml * th_dot ** 2 * sn) / total
    thacc = (gravity * sn - c * temp) / (length * (4.0 / 3.0 - masspole * c ** 2 / total))
    xacc = temp - pml * thacc * c / total
    tau = CARTPOLE_DT
    return np.stack([x + tau * x_dot, x_dot + tau * xacc, th + tau * th_dot, th_dot + tau * thacc], axis=1)


def cartpole_reset(seed: int) -> np.ndarray:
    """(x, x_dot, theta, theta_dot) exactly as ``gymnasium`` CartPole's ``reset(seed=seed)``."""
    return np.random.default_rng(int(seed)).uniform(low=-0.05, high=0.05, size=(4,))


def simulate_cartpole(scenario: Scenario | str, model, seeds, force_noise: float = CARTPOLE_FORCE_NOISE,
                      sensor_noise=CARTPOLE_SENSOR_NOISE) -> Episodes:
    """Run len(seeds) CartPole episodes of a scenario in one batch with the model's fast path.

    As ``simulate`` for the pendulum: per-episode streams for the reset (as gymnasium),
    the fault draws and the disturbances; the executed force is what the action stream
    carries. After a failure the state is frozen (nothing past t_fail is scored).
    ``theta``/``thdot`` of the result hold the true pole angle and angular velocity.
    """
    sc = _scenario_for(scenario, "cartpole", "simulate_cartpole")
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), sc.n_steps
    fast = model.fast
    if fast.n != 4 or fast.m != 1:
        raise ValueError(f"a CartPole model must have obs_dim 4 and action_dim 1, got {fast.n}, {fast.m}")
    state = np.stack([cartpole_reset(int(s)) for s in seeds]) if N else np.zeros((0, 4))
    frs = [np.random.default_rng([int(s), 7919]) for s in seeds]
    delay = np.array([r.integers(CARTPOLE_ONSET_DELAY[0], CARTPOLE_ONSET_DELAY[1] + 1) for r in frs], dtype=np.int64)
    if sc.fault == "impulse":
        param = np.array([r.uniform(0.2, 1.5) * r.choice([-1.0, 1.0]) for r in frs])
    elif sc.fault == "gain":
        param = np.array([r.uniform(0.0, 0.5) for r in frs])
    elif sc.fault == "sensor_delay":
        param = np.array([float(r.integers(2, 9)) for r in frs])
    elif sc.fault == "pole_length":
        param = np.array([r.uniform(0.75, 2.5) for r in frs])
    else:
        param = np.full(N, np.nan)
    dist = np.stack([np.random.default_rng([int(s), 104729]).standard_normal((T, 5)) for s in seeds]) \
        if N else np.zeros((0, T, 5))
    dist *= np.array([force_noise, *sensor_noise])
    obs = np.empty((N, T, 4))
    prev_a = np.empty((N, T, 1))
    act = np.empty((N, T, 1))
    theta = np.empty((N, T))
    thdot = np.empty((N, T))
    obs_hist = np.zeros((N, T, 4))
    prev = np.broadcast_to(np.asarray(model.reset_action, float), (N, 1)).copy()
    run = np.zeros(N, dtype=np.int64)
    t_arm = np.full(N, -1)
    t_onset = np.full(N, -1)
    t_fail = np.full(N, -1)
    rows = np.arange(N)
    for t in range(T):
        alive = t_fail < 0
        run = np.where(np.abs(state[:, 2]) < CARTPOLE_ARM_ANGLE, run + 1, 0)
        newly = (t_arm < 0) & (run >= CARTPOLE_ARM_STEPS) & alive
        t_arm[newly] = t
        if sc.fault != "none":
            t_onset[newly] = t + delay[newly]
        active = (t_onset >= 0) & (t >= t_onset)
        if sc.fault == "impulse":  # the push acts on the plant at the onset step, before it is observed
            hit = (t_onset == t) & alive
            state[hit, 3] += param[hit]
        theta[:, t], thdot[:, t] = state[:, 2], state[:, 3]
        failed_now = alive & ((np.abs(state[:, 0]) > CARTPOLE_X_LIMIT) | (np.abs(state[:, 2]) > CARTPOLE_THETA_LIMIT))
        scored = failed_now & (t_arm >= 0) & (t >= np.where(t_onset >= 0, t_onset, t_arm))
        t_fail[failed_now] = np.where(scored[failed_now], t, T + t)  # T + t: failed before the window (excluded)
        alive = t_fail < 0
        o = state + dist[:, t, 1:]
        obs_hist[:, t] = o
        if sc.fault == "sensor_delay":
            late = np.clip(t - param.astype(np.int64), 0, None) if N else np.zeros(0, np.int64)
            o = np.where(active[:, None], obs_hist[rows, late], o)
        cmd = fast.step(o, prev).action
        a = cmd.copy()
        if sc.fault == "gain":
            a[active] = cmd[active] * param[active, None]
        a = np.clip(a, -1.0, 1.0)
        obs[:, t], prev_a[:, t], act[:, t] = o, prev, a
        length = np.where(active, param, 0.5) if sc.fault == "pole_length" else 0.5
        nxt = cartpole_step(state, a[:, 0] * 10.0 + dist[:, t, 0], length=length)
        state = np.where(alive[:, None], nxt, state)  # frozen after a failure
        prev = a
    return cartpole_episodes(sc.name, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, t_fail, param)


def cartpole_episodes(name, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, t_fail, param) -> Episodes:
    """Return a CartPole batch's Episodes from its per-step arrays and events (T = obs.shape[1] steps).

    ``t_fail`` is T where no termination came (then -1); an onset at or after T never happened (-1);
    the scoring window runs from the arming step to the termination (or the end).
    """
    T = obs.shape[1]
    pre_window = t_fail >= T
    ws = np.where((t_arm >= 0) & ~pre_window, t_arm, -1)
    t_fail = np.where(pre_window, -1, t_fail)
    t_onset = np.where(t_onset >= T, -1, t_onset)  # onset after the end: no fault happened
    we = np.where(t_fail >= 0, t_fail, T)
    return Episodes(name, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, t_fail, ws, we, param)
