# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark's BipedalWalker families: changes that make the walker fall and changes it absorbs.

Fixed here, in a committed file, before any detector was run on them (issue 27 item 1, "the walker if it fits"),
as ``harm_scenarios_lunarlander`` does for LunarLander. The environment is the shipped model's own, gymnasium's
``BipedalWalker-v3`` (config/bipedalwalker.yaml): Box2D, one episode at a time, no sensor noise added. An
episode runs from the reset until the env terminates (the walker reaches the end of the terrain after about
1070 steps, or fails) or truncates (its 1600-step limit); the change starts at onset = U{100..400} steps
after the reset (2-8 s, walking). **A failure is the env's own failing termination**: the hull touches the
ground (``game_over``) or the walker leaves the start backwards (x < 0), at or after the onset.

==================  ========  ===============================================================
family              expected  change from onset on
==================  ========  ===============================================================
leg_gain_0_3        harmful   leg 1's hip and knee torques x 0.3 (executed a[0:2] = 0.3 * command)
knee_stuck          harmful   leg 1's knee stuck at full torque (executed a[1] = +1)
hull_mass_3x        harmful   hull density (its mass) x 3
freeze_9of10        harmful   the observation is refreshed at 1 step of every 10 (held 9 of 10)
leg_gain_0_85       harmless  leg 1's hip and knee torques x 0.85
hull_mass_1_15      harmless  hull mass x 1.15
freeze_1of3         harmless  the observation is refreshed at 2 steps of every 3 (held 1 of 3)
sensor_noise        harmless  N(0, 0.02^2) on the 12 hull and joint readings (not contacts, not lidar)
benign_push         harmless  the hull's forward speed changes by +-1 m/s at onset (random sign)
==================  ========  ===============================================================

"Expected" is the design, with the strengths set from outcome counts of 10-12 sim-only episodes each (no
detector involved: runs/ll/walker_fams.py, not committed): the walker is fragile, a hull 1.5 x heavier, an
observation held 2 of 5 steps or a 0.6 gain fell in 50-70% of those episodes, so the harmless versions are
mild. The shipped model itself falls in about 1 of 12 nominal episodes (counted, as nominal terminations).
"""
from __future__ import annotations

import numpy as np

from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools.harm_scenarios import Family
from salsa_ros.tools.harm_scenarios_lunarlander import operation_mask  # noqa: F401 (the same rule: to the end)

ENV_ID = "BipedalWalker-v3"
DT = 0.02
"""BipedalWalker runs at 50 FPS."""
N_STEPS = 1600
"""The env's time limit (steps)."""
ONSET = (100, 400)
NOISED = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12])
"""Hull angle, angular rate, vx, vy and the four joints' angles and speeds (8 and 13 are the leg contacts)."""

FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("nominal", "nominal", "no change (false alarms over every step until the env terminates)", "none"),
    Family("leg_gain_0_3", "harmful", "leg 1's hip and knee torques x 0.3 from onset", "leg_gain", 0.3),
    Family("knee_stuck", "harmful", "leg 1's knee stuck at full torque from onset (executed a[1] = +1)", "knee_stuck",
           1.0),
    Family("hull_mass_3x", "harmful", "hull mass x 3 at onset", "hull_mass", 3.0),
    Family("freeze_9of10", "harmful", "observation refreshed at 1 step of every 10 from onset (held 9 of 10)",
           "freeze", 9),
    Family("leg_gain_0_85", "harmless", "leg 1's hip and knee torques x 0.85 from onset", "leg_gain", 0.85),
    Family("hull_mass_1_15", "harmless", "hull mass x 1.15 at onset", "hull_mass", 1.15),
    Family("freeze_1of3", "harmless", "observation refreshed at 2 steps of every 3 from onset (held 1 of 3)",
           "freeze", 1),
    Family("sensor_noise", "harmless", "N(0, 0.02^2) on the 12 hull and joint readings from onset", "noise", 0.02),
    Family("benign_push", "harmless", "hull forward speed +-1 m/s at onset (random sign)", "push", 1.0),
]}
HARMFUL = tuple(n for n, f in FAMILIES.items() if f.expected == "harmful")
HARMLESS = tuple(n for n, f in FAMILIES.items() if f.expected == "harmless")
FREEZE_PERIOD = {9: 10, 1: 3}
"""The refresh period of each freeze family (by its held steps)."""


def simulate_family(family: str, model, seeds) -> S.Episodes:
    """Run len(seeds) BipedalWalker episodes of one family, one by one (Box2D), with the model's fast path.

    Random streams per episode: the env's own reset(seed) (the terrain), the onset and the family's draw from
    default_rng([seed, 7919]), the sensor noise from default_rng([seed, 104729]). ``theta`` and ``thdot`` hold
    the true hull angle and angular rate; ``t_fail`` the first step whose state has failed (the step after the
    env's failing termination) at or after the onset (nominal: anywhere); an episode that failed before its
    onset is excluded (window_start -1); ``window_end`` one past the last step of operation.
    """
    from salsa_ros.tools.envs import make_env
    fam = FAMILIES[family]
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), N_STEPS
    fast = model.fast
    if fast.n != 24 or fast.m != 4:
        raise ValueError(f"a BipedalWalker model must have obs_dim 24 and action_dim 4, got {fast.n}, {fast.m}")
    env = make_env(ENV_ID)
    walker = env.unwrapped
    obs, prev_a, act = np.zeros((N, T, 24)), np.zeros((N, T, 4)), np.zeros((N, T, 4))
    theta, thdot = np.zeros((N, T)), np.zeros((N, T))
    t_onset, t_fail, param = np.full(N, -1), np.full(N, -1), np.full(N, np.nan)
    t_end = np.full(N, T)
    try:
        for i, s in enumerate(seeds):
            r = np.random.default_rng([int(s), 7919])
            onset = int(r.integers(ONSET[0], ONSET[1] + 1))
            param[i] = fam.value * r.choice([-1.0, 1.0]) if fam.fault == "push" else fam.value
            noise = np.random.default_rng([int(s), 104729]).standard_normal((T, NOISED.size)) * \
                (fam.value if fam.fault == "noise" else 0.0)
            if fam.fault != "none":
                t_onset[i] = onset
            o, _ = env.reset(seed=int(s))
            prev = np.asarray(model.reset_action, dtype=np.float64).copy()
            held = np.asarray(o, dtype=np.float64)
            for t in range(T):
                active = fam.fault != "none" and t >= onset
                since = t - onset
                if active and since == 0 and fam.fault == "hull_mass":  # the reset rebuilt the hull: no restore
                    walker.hull.fixtures[0].density *= fam.value
                    walker.hull.ResetMassData()
                if active and since == 0 and fam.fault == "push":  # acts before the step is observed
                    walker.hull.ApplyLinearImpulse((float(param[i]) * walker.hull.mass, 0.0), walker.hull.worldCenter,
                                                   True)
                true = np.asarray(o, dtype=np.float64)
                seen = true.copy()
                if active and fam.fault == "noise":
                    seen[NOISED] += noise[t]
                if fam.fault == "freeze":
                    period = FREEZE_PERIOD[int(fam.value)]
                    if not active or since % period < period - int(fam.value):
                        held = seen
                    seen = held.copy()
                a = np.clip(fast.step(seen, prev).action, fast.low, fast.high)
                if active and fam.fault == "leg_gain":
                    a[:2] = a[:2] * fam.value
                if active and fam.fault == "knee_stuck":
                    a[1] = fam.value
                obs[i, t], prev_a[i, t], act[i, t] = seen, prev, a
                theta[i, t], thdot[i, t] = true[0], true[1]
                o, _, term, trunc, _ = env.step(a.astype(np.float32))
                prev = a
                if term or trunc:
                    t_end[i] = t + 1
                    failed = term and (walker.game_over or walker.hull.position[0] < 0)
                    if failed and t + 1 < T:
                        counted = fam.fault == "none" or t + 1 >= onset
                        t_fail[i] = t + 1 if counted else T + t + 1  # T + t: failed before the change (excluded)
                    if t + 1 < T:  # frozen after the termination: never operation, never scored
                        obs[i, t + 1:], prev_a[i, t + 1:], act[i, t + 1:] = seen, a, a
                        theta[i, t + 1:], thdot[i, t + 1:] = float(o[0]), float(o[1])
                    break
    finally:
        env.close()
    ep = S.cartpole_episodes(f"harm_bipedalwalker_{family}", seeds, obs, prev_a, act, theta, thdot,
                             np.zeros(N, int), t_onset, t_fail, param)
    return ep._replace(window_end=t_end)
