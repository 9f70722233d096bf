# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark's LunarLander families: changes that make the lander crash and changes it absorbs.

Fixed here, in a committed file, before any detector was run on them (issue 27 item 1), as
``harm_scenarios`` does for Pendulum and ``harm_scenarios_cartpole`` for CartPole. The environment is the
shipped model's own, gymnasium's ``LunarLanderContinuous-v3`` (config/lunarlander.yaml; built by
``salsa_ros.tools.envs.make_env``): Box2D, one episode at a time, its engine dispersion noise the only
randomness of nominal operation (no sensor noise is added: the model was trained and evaluated without).
An episode runs from the reset until the env terminates or truncates (its 1000-step limit, 20 s at 50 Hz);
the change starts at onset = U{25..100} steps after the reset (0.5-2 s, during the descent: nominal
landings come to rest after 210 steps or more). **A failure is the env's own failing termination**: the
lander body touches the ground or the moon (``game_over``, its crash) or leaves the screen (|x| >= 1),
at or after the onset; the lander coming to rest on its legs (the env's successful termination) and
the time limit are not failures. The state is frozen after a termination.

==================  ========  ===============================================================
family              expected  change from onset on
==================  ========  ===============================================================
main_gain_ramp      harmful   main-engine thrust x g(t), g ramps 1 -> 0.4 over 50 steps (1 s)
side_stuck          harmful   a side engine stuck full on: executed a[1] = +-1 (random sign)
gravity_2x          harmful   gravity -10 -> -20
wind_strong         harmful   the env's wind at its maxima: wind_power 20, turbulence_power 2
freeze_14of15       harmful   the observation is refreshed at 1 step of every 15 (held 14 of 15)
gravity_1_2         harmless  gravity -10 -> -12
wind_mild           harmless  the env's wind: wind_power 5, turbulence_power 0.5
freeze_3of5         harmless  the observation is refreshed at 2 steps of every 5 (held 3 of 5)
sensor_noise        harmless  N(0, 0.01^2) added to the six continuous observation components
==================  ========  ===============================================================

"Expected" is the design (from the physics: the lander needs more than 0.4 of its main thrust, or the
nominal gravity, to brake its descent; a side engine full on spins it; a 0.3 s stale observation
outlasts its attitude loop; the milder versions leave it margin), with the strengths set from outcome
counts of a few sim-only episodes (no detector involved: runs/ll/explore.py, not committed); the
benchmark scores what happened: recall and lead on the episodes that failed (in any family), the share
alarmed of those that did not in the harmless families, and how many of each family failed.

The main engine's thrust is gymnasium's module constant ``MAIN_ENGINE_POWER`` (LunarLander.step reads it
at every step), scaled for the faulty steps and restored after every episode. The wind is the env's own
model (``enable_wind``, its non-periodic tanh(sin + sin) force and torque), switched on at the onset with
the env's indices drawn as its reset draws them, from the episode's own stream.
"""
from __future__ import annotations

import numpy as np

from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools.harm_scenarios import Family

ENV_ID = "LunarLanderContinuous-v3"
DT = S.LANDER_DT
N_STEPS = 1000
"""The env's time limit (steps): an episode that neither lands nor fails hovers until it."""
ONSET = (25, 100)
"""Onset ~ U{25..100} steps after the reset."""
GAIN_RAMP_STEPS = 50
"""The main-engine gain reaches its end value 50 steps (1 s) after the onset."""
NOMINAL_GRAVITY = -10.0
NOISE_COMPONENTS = 6
"""x, y, vx, vy, angle, angular velocity (the two leg-contact flags are booleans: not noised)."""

FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("nominal", "nominal", "no change (false alarms over every step until the env terminates)", "none"),
    Family("main_gain_ramp", "harmful", "main-engine thrust x g(t), g ramps 1 -> 0.4 over 50 steps from onset",
           "main_gain", 0.4),
    Family("side_stuck", "harmful", "a side engine stuck full on from onset: executed a[1] = +-1 (random sign)",
           "side_stuck", 1.0),
    Family("gravity_2x", "harmful", "gravity -10 -> -20 at onset", "gravity", -20.0),
    Family("wind_strong", "harmful", "the env's wind from onset at its maxima: wind_power 20, turbulence_power 2",
           "wind", 20.0),
    Family("freeze_14of15", "harmful", "observation refreshed at 1 step of every 15 from onset (held 14 of 15)",
           "freeze", 14),
    Family("gravity_1_2", "harmless", "gravity -10 -> -12 at onset", "gravity", -12.0),
    Family("wind_mild", "harmless", "the env's wind from onset: wind_power 5, turbulence_power 0.5", "wind", 5.0),
    Family("freeze_3of5", "harmless", "observation refreshed at 2 steps of every 5 from onset (held 3 of 5)",
           "freeze", 3),
    Family("sensor_noise", "harmless", "N(0, 0.01^2) added to the six continuous observation components from onset",
           "noise", 0.01),
]}
HARMFUL = tuple(n for n, f in FAMILIES.items() if f.expected == "harmful")
HARMLESS = tuple(n for n, f in FAMILIES.items() if f.expected == "harmless")
TURBULENCE = {20.0: 2.0, 5.0: 0.5}
"""turbulence_power of each wind family (by its wind_power)."""
FREEZE_PERIOD = {14: 15, 3: 5}
"""The refresh period of each freeze family (by its held steps)."""


def simulate_family(family: str, model, seeds) -> S.Episodes:
    """Run len(seeds) LunarLander episodes of one family, one by one (Box2D), with the model's fast path.

    Random streams per episode: the env's own reset(seed) (terrain, initial push, engine dispersion), the
    onset, the family's draw and the wind's indices from default_rng([seed, 7919]), the sensor noise from
    default_rng([seed, 104729]). ``theta`` and ``thdot`` hold the true body angle and angular velocity;
    ``t_fail`` the first step whose state has failed (the step after the env's failing termination), at or
    after the onset (nominal: anywhere); an episode that failed before its onset is excluded (window_start
    -1). A failing termination on the very last step is not counted (no step of the episode sees it).
    ``window_end`` is one past the last step of operation (the step after any termination, else T).
    """
    import gymnasium.envs.box2d.lunar_lander as LL
    from salsa_ros.tools.envs import make_env
    fam = FAMILIES[family]
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), N_STEPS
    fast = model.fast
    if fast.n != 8 or fast.m != 2:
        raise ValueError(f"a LunarLander model must have obs_dim 8 and action_dim 2, got {fast.n}, {fast.m}")
    env = make_env(ENV_ID)
    lander = env.unwrapped
    obs, prev_a, act = np.zeros((N, T, 8)), np.zeros((N, T, 2)), np.zeros((N, T, 2))
    theta, thdot = np.zeros((N, T)), np.zeros((N, T))
    t_onset, t_fail, param = np.full(N, -1), np.full(N, -1), np.full(N, np.nan)
    t_end = np.full(N, T)  # one past the last step of operation: the env's termination (landed or failed)
    main_power = LL.MAIN_ENGINE_POWER
    try:
        for i, s in enumerate(seeds):
            r = np.random.default_rng([int(s), 7919])
            onset = int(r.integers(ONSET[0], ONSET[1] + 1))
            param[i] = fam.value * r.choice([-1.0, 1.0]) if fam.fault == "side_stuck" else fam.value
            wind_idx, torque_idx = (int(v) for v in r.integers(-9999, 9999, size=2))
            noise = np.random.default_rng([int(s), 104729]).standard_normal((T, NOISE_COMPONENTS)) * \
                (fam.value if fam.fault == "noise" else 0.0)
            if fam.fault != "none":
                t_onset[i] = onset
            # before the reset: a reset with the wind on draws its indices from the env's stream (the
            # initial push would differ from nominal's) and blows during the reset's own first step
            lander.enable_wind = False
            o, _ = env.reset(seed=int(s))
            lander.world.gravity = (0.0, NOMINAL_GRAVITY)
            prev = np.asarray(model.reset_action, dtype=np.float64).copy()
            held = np.asarray(o, dtype=np.float64)
            for t in range(T):
                active = fam.fault != "none" and t >= onset
                since = t - onset
                true = np.asarray(o, dtype=np.float64)
                seen = true.copy()
                if active and fam.fault == "noise":
                    seen[:NOISE_COMPONENTS] += noise[t]
                if fam.fault == "freeze":
                    period = FREEZE_PERIOD[int(fam.value)]
                    if not active or since % period < period - int(fam.value):
                        held = seen
                    seen = held.copy()
                a = fast.step(seen, prev).action.copy()
                if active and fam.fault == "side_stuck":
                    a[1] = param[i]
                a = np.clip(a, fast.low, fast.high)
                if active and since == 0 and fam.fault == "gravity":
                    lander.world.gravity = (0.0, float(fam.value))
                if active and since == 0 and fam.fault == "wind":
                    lander.enable_wind, lander.wind_power = True, float(fam.value)
                    lander.turbulence_power = TURBULENCE[float(fam.value)]
                    lander.wind_idx, lander.torque_idx = wind_idx, torque_idx
                gain = 1.0 - (1.0 - fam.value) * min(since / GAIN_RAMP_STEPS, 1.0) \
                    if active and fam.fault == "main_gain" else 1.0
                LL.MAIN_ENGINE_POWER = main_power * gain
                obs[i, t], prev_a[i, t], act[i, t] = seen, prev, a
                theta[i, t], thdot[i, t] = true[4], true[5]
                o, _, term, trunc, _ = env.step(a.astype(np.float32))
                prev = a
                if term or trunc:
                    t_end[i] = t + 1
                    failed = term and (lander.game_over or abs(float(o[0])) >= 1.0)
                    if failed and t + 1 < T:
                        counted = fam.fault == "none" or t + 1 >= onset
                        t_fail[i] = t + 1 if counted else T + t + 1  # T + t: failed before the change (excluded)
                    if t + 1 < T:  # frozen after the termination: never operation, never scored
                        obs[i, t + 1:], prev_a[i, t + 1:], act[i, t + 1:] = seen, a, a
                        theta[i, t + 1:], thdot[i, t + 1:] = float(o[4]), float(o[5])
                    break
            LL.MAIN_ENGINE_POWER = main_power
    finally:
        LL.MAIN_ENGINE_POWER = main_power
        env.close()
    ep = S.cartpole_episodes(f"harm_lunarlander_{family}", seeds, obs, prev_a, act, theta, thdot, np.zeros(N, int),
                             t_onset, t_fail, param)
    return ep._replace(window_end=t_end)  # a landing ends operation too: nothing after it is scored


def operation_mask(ep: S.Episodes) -> np.ndarray:
    """(N, T) the steps of operation: before the env's termination (a landing, a failure) or its time limit."""
    return np.arange(ep.obs.shape[1])[None, :] < ep.window_end[:, None]
