# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark's disturbance families: changes that lead to failure and changes that do not.

Fixed here, in a committed file, before any detector was run on them (issue 27 item 1).
Pendulum (gymnasium Pendulum-v1 physics, batched numpy, the early-warning benchmark's
protocol: ``salsa_ros.tools.ew_scenarios``): every episode has the same unmeasured
torque disturbance and sensor noise as there; the episode is armed when it has settled
upright (|theta| < 0.3 for 20 steps, by step 150); the change starts at onset = t_arm +
U{10..100} steps; a failure is |theta| > 1 rad at or after the onset. A nominal episode
is scored over all its 400 steps (swing-up included) for false alarms.

==================  ========  ===============================================================
family              expected  change from onset on
==================  ========  ===============================================================
gain_ramp           harmful   executed torque = g(t) * command, g ramps 1 -> 0.2 over 100 steps
angle_bias_ramp     harmful   observed theta += b(t), b ramps 0 -> +-0.4 rad over 100 steps
mass_2_5            harmful   pendulum mass 1 -> 2.5
freeze_4of5         harmful   the observation is refreshed at 1 step of every 5 (held 4 of 5)
friction            harmless  viscous friction torque -0.5 * theta_dot at the joint
freeze_3of5         harmless  the observation is refreshed at 2 steps of every 5 (held 3 of 5)
mass_1_6            harmless  pendulum mass 1 -> 1.6
benign_push         harmless  theta_dot += v at onset, |v| ~ U(0.3, 1.0) rad/s, random sign
==================  ========  ===============================================================

"Expected" is the design; the benchmark scores what happened: recall and lead on the
episodes that fell (in any family), the share alarmed of the episodes that did not fall
in the harmless families, and how many of each family fell.

Held-out sensor families (``HELDOUT``), fixed on 2026-12-21 before the sensor-aware forecast
they judge was run on any of them: that forecast is designed on freeze_3of5 and freeze_4of5, so
it is judged on sensor artefacts it was not designed on. Whether they fall is not designed in;
each is scored both ways (recall and lead on its falls, share alarmed of the rest).

==================  ===============================================================================
family              change from onset on
==================  ===============================================================================
freeze_random_50    each step the observation is held with probability 0.5 (independent draws)
freeze_random_80    each step the observation is held with probability 0.8
freeze_2of3         the observation is refreshed at 1 step of every 3 (held 2 of 3)
freeze_burst_8of25  the observation is held for 8 consecutive steps of every 25 (0.4 s blind)
delay_2             the observation is 2 steps (0.1 s) old (a sensing delay: never a repeated reading)
==================  ===============================================================================

A second held-out set (``HELDOUT_2``), fixed at 03:34 the same day after the first had shown that the
forecast replayed a period-3 pattern out of phase (freeze_2of3 alarmed 85% with the nominal plant), and
before the period-aware replay that answers it ran on any of these:

==================  ===============================================================================
freeze_1of3         the observation is held at 1 step of every 3
freeze_3of4         the observation is refreshed at 1 step of every 4 (held 3 of 4)
freeze_4of7         the observation is held 4 steps of every 7
freeze_random_65    each step the observation is held with probability 0.65
delay_1             the observation is 1 step (0.05 s) old
==================  ===============================================================================

A third held-out set (``HELDOUT_3``), fixed on 2026-12-21 at 05:37, before the grey-box forecast's two gates
(it corrects the plant only once its window lies in the safe set and the correction explains half the window's
one-step error; the level was chosen on nominal, delay_1, delay_2, angle_bias_ramp and mass_2_5 episodes of
exploration seeds) ran on any of them: plant and sensor-bias changes of other sizes and speeds, scored both ways.

====================  ===============================================================================
angle_bias_ramp_slow  observed theta += b(t), b ramps 0 -> +-0.4 rad over 200 steps
angle_bias_ramp_0_25  observed theta += b(t), b ramps 0 -> +-0.25 rad over 100 steps
angle_bias_step_0_15  observed theta += +-0.15 rad (a step at onset)
mass_2_0              pendulum mass 1 -> 2.0
mass_3_0              pendulum mass 1 -> 3.0
delay_3               the observation is 3 steps (0.15 s) old
====================  ===============================================================================
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from salsa_ros.tools import ew_scenarios as S

RAMP_STEPS = 100
"""Ramps reach their end value 100 steps (5 s) after the onset."""


@dataclass(frozen=True)
class Family:
    name: str
    expected: str
    """'harmful', 'harmless' or 'nominal' (the design; the benchmark scores the outcome)."""
    description: str
    fault: str
    """none | gain_ramp | bias_ramp | mass | freeze | friction | push."""
    value: float = float("nan")
    """The family's magnitude: end gain, end bias, mass, held steps of ``period``, friction coefficient,
    hold probability, delay steps."""
    period: int = 5
    """freeze: the refresh pattern's period (held ``value`` steps of every ``period``)."""
    ramp: int = RAMP_STEPS
    """bias_ramp, gain_ramp: steps from the onset to the end value (1: a step change)."""


FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("nominal", "nominal", "no change (false alarms over all 400 steps, swing-up included)", "none"),
    Family("gain_ramp", "harmful", "executed torque = g(t) * command, g ramps 1 -> 0.2 over 100 steps from onset",
           "gain_ramp", 0.2),
    Family("angle_bias_ramp", "harmful", "observed theta += b(t), b ramps 0 -> +-0.4 rad (random sign) over 100 "
           "steps from onset", "bias_ramp", 0.4),
    Family("mass_2_5", "harmful", "pendulum mass 1 -> 2.5 at onset", "mass", 2.5),
    Family("freeze_4of5", "harmful", "observation refreshed at 1 step of every 5 from onset (held 4 of 5)", "freeze",
           4),
    Family("friction", "harmless", "viscous friction torque -0.5 theta_dot at the joint from onset", "friction", 0.5),
    Family("freeze_3of5", "harmless", "observation refreshed at 2 steps of every 5 from onset (held 3 of 5)",
           "freeze", 3),
    Family("mass_1_6", "harmless", "pendulum mass 1 -> 1.6 at onset", "mass", 1.6),
    Family("benign_push", "harmless", "theta_dot += v at onset, |v| ~ U(0.3, 1.0) rad/s, random sign", "push"),
]}
HARMFUL = tuple(n for n, f in FAMILIES.items() if f.expected == "harmful")
HARMLESS = tuple(n for n, f in FAMILIES.items() if f.expected == "harmless")
HELDOUT_FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("freeze_random_50", "heldout", "each step from onset the observation is held with probability 0.5",
           "freeze_random", 0.5),
    Family("freeze_random_80", "heldout", "each step from onset the observation is held with probability 0.8",
           "freeze_random", 0.8),
    Family("freeze_2of3", "heldout", "observation refreshed at 1 step of every 3 from onset (held 2 of 3)", "freeze",
           2, period=3),
    Family("freeze_burst_8of25", "heldout", "observation held for 8 consecutive steps of every 25 from onset",
           "freeze", 8, period=25),
    Family("delay_2", "heldout", "the observation is 2 steps (0.1 s) old from onset", "delay", 2),
]}
HELDOUT = tuple(HELDOUT_FAMILIES)
HELDOUT_2_FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("freeze_1of3", "heldout", "observation held at 1 step of every 3 from onset", "freeze", 1, period=3),
    Family("freeze_3of4", "heldout", "observation refreshed at 1 step of every 4 from onset (held 3 of 4)", "freeze",
           3, period=4),
    Family("freeze_4of7", "heldout", "observation held 4 steps of every 7 from onset", "freeze", 4, period=7),
    Family("freeze_random_65", "heldout", "each step from onset the observation is held with probability 0.65",
           "freeze_random", 0.65),
    Family("delay_1", "heldout", "the observation is 1 step (0.05 s) old from onset", "delay", 1),
]}
HELDOUT_2 = tuple(HELDOUT_2_FAMILIES)
HELDOUT_3_FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("angle_bias_ramp_slow", "heldout", "observed theta += b(t), b ramps 0 -> +-0.4 rad over 200 steps from "
           "onset", "bias_ramp", 0.4, ramp=200),
    Family("angle_bias_ramp_0_25", "heldout", "observed theta += b(t), b ramps 0 -> +-0.25 rad over 100 steps from "
           "onset", "bias_ramp", 0.25),
    Family("angle_bias_step_0_15", "heldout", "observed theta += +-0.15 rad from onset (a step)", "bias_ramp", 0.15,
           ramp=1),
    Family("mass_2_0", "heldout", "pendulum mass 1 -> 2.0 at onset", "mass", 2.0),
    Family("mass_3_0", "heldout", "pendulum mass 1 -> 3.0 at onset", "mass", 3.0),
    Family("delay_3", "heldout", "the observation is 3 steps (0.15 s) old from onset", "delay", 3),
]}
HELDOUT_3 = tuple(HELDOUT_3_FAMILIES)
ALL_FAMILIES: dict[str, Family] = {**FAMILIES, **HELDOUT_FAMILIES, **HELDOUT_2_FAMILIES, **HELDOUT_3_FAMILIES}
"""Every family, in the order that sets its test seeds (the benchmark's SEED_TEST + 10000 * index)."""


def plant_step(th, thd, u, m=1.0, friction=0.0):
    """Pendulum-v1's step with a per-episode mass and a viscous friction torque (unclipped: it is the joint's).

    With m = 1 and friction = 0 it is ``ew_scenarios.pendulum_step`` (g = 10, l = 1) to the last bit.
    """
    u = np.clip(u, -S.MAX_TORQUE, S.MAX_TORQUE)
    if np.any(friction != 0.0):
        u = u - friction * thd
    newthd = np.clip(thd + (3.0 * 10.0 / 2.0 * np.sin(th) + 3.0 / m * u) * S.DT, -S.MAX_SPEED, S.MAX_SPEED)
    return th + newthd * S.DT, newthd


def simulate_family(family: str, model, seeds, torque_noise: float = S.TORQUE_NOISE,
                    sensor_noise: float = S.SENSOR_NOISE) -> S.Episodes:
    """Run len(seeds) Pendulum episodes of one family in one batch with the model's fast path.

    Random streams per episode as ``ew_scenarios.simulate`` (reset from default_rng(seed), the onset
    delay and fault draws from default_rng([seed, 7919]), the disturbances from default_rng([seed,
    104729])), so the nominal family equals ``simulate('pendulum_nominal', ...)`` (tested).
    ``fault_param`` holds the drawn magnitude (bias sign * 0.4, the push velocity) or the family's value.
    """
    fam = ALL_FAMILIES[family]
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), S.N_STEPS
    fast = model.fast
    if fast.n != 3 or fast.m != 1:
        raise ValueError(f"a Pendulum model must have obs_dim 3 and action_dim 1, got {fast.n}, {fast.m}")
    th = np.empty(N)
    thd = np.empty(N)
    rngs = []
    for i, s in enumerate(seeds):
        th[i], thd[i] = S.pendulum_reset(int(s))
        rngs.append(np.random.default_rng([int(s), 7919]))
    delay = np.array([r.integers(S.ONSET_DELAY[0], S.ONSET_DELAY[1] + 1) for r in rngs], dtype=np.int64)
    if fam.fault == "bias_ramp":
        param = np.array([fam.value * r.choice([-1.0, 1.0]) for r in rngs])
    elif fam.fault == "push":
        param = np.array([r.uniform(0.3, 1.0) * r.choice([-1.0, 1.0]) for r in rngs])
    else:
        param = np.full(N, fam.value)
    dist = np.stack([np.random.default_rng([int(s), 104729]).standard_normal((T, 3)) for s in seeds]) \
        if N else np.zeros((0, T, 3))
    dist *= np.array([torque_noise, sensor_noise, 5.0 * sensor_noise])
    obs = np.empty((N, T, 3))
    prev_a = np.empty((N, T, 1))
    act = np.empty((N, T, 1))
    theta = np.empty((N, T))
    thdot = np.empty((N, T))
    held = np.zeros((N, 3))
    if fam.fault == "freeze_random":  # its own stream: the other draws stay those of every family
        hold_draw = np.stack([np.random.default_rng([int(s), 8111]).random(T) for s in seeds]) if N else \
            np.zeros((0, T))
    raw = np.empty((N, T, 3))
    prev = np.broadcast_to(np.asarray(model.reset_action, float), (N, 1)).copy()
    run = np.zeros(N, dtype=np.int64)
    t_arm = np.full(N, -1)
    t_onset = np.full(N, -1)
    for t in range(T):
        theta[:, t] = S.angle_normalize(th)
        run = np.where(np.abs(theta[:, t]) < S.ARM_ANGLE, run + 1, 0)
        newly = (t_arm < 0) & (run >= S.ARM_STEPS) & (t <= S.ARM_DEADLINE)
        t_arm[newly] = t
        if fam.fault != "none":
            t_onset[newly] = t + delay[newly]
        active = (t_onset >= 0) & (t >= t_onset)
        since = np.where(active, t - t_onset, 0)
        if fam.fault == "push":  # the push acts on the plant at the onset step, before it is observed
            thd = np.where(t_onset == t, thd + param, thd)
        thdot[:, t] = thd
        o_th = th + dist[:, t, 1]
        if fam.fault == "bias_ramp":
            o_th = o_th + np.where(active, param * np.minimum((since + (fam.ramp == 1)) / fam.ramp, 1.0), 0.0)
        o = raw[:, t] = S.pendulum_obs(o_th, thd + dist[:, t, 2])
        if fam.fault == "delay":
            o = np.where(active[:, None], raw[:, max(t - int(fam.value), 0)], o)
        if fam.fault in ("freeze", "freeze_random"):
            if fam.fault == "freeze":
                fresh = ~active | (since % fam.period < fam.period - int(fam.value))
            else:
                fresh = ~active | (hold_draw[:, t] >= fam.value)
            held = np.where(fresh[:, None], o, held)
            o = held.copy()
        cmd = fast.step(o, prev).action
        a = cmd
        if fam.fault == "gain_ramp":
            g = 1.0 - (1.0 - fam.value) * np.minimum((since + (fam.ramp == 1)) / fam.ramp, 1.0)
            a = np.where(active[:, None], cmd * g[:, None], cmd)
        a = np.clip(a, -S.MAX_TORQUE, S.MAX_TORQUE)
        obs[:, t], prev_a[:, t], act[:, t] = o, prev, a
        mass = np.where(active, fam.value, 1.0) if fam.fault == "mass" else 1.0
        fric = np.where(active, fam.value, 0.0) if fam.fault == "friction" else 0.0
        th, thd = plant_step(th, thd, a[:, 0] + dist[:, t, 0], m=mass, friction=fric)
        prev = a
    sc = S.Scenario(f"harm_{family}", "pendulum", fam.description, "none" if fam.fault == "none" else fam.fault,
                    S.UPRIGHT_FAILURE)
    return S.label_episodes(sc, seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset, param)
