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
from salsa_ros.tools import harm_box2d as HB2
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


class _LanderChange(HB2.Change):
    """A LunarLander family's change: the observation artefacts, a stuck side engine, the thrust, gravity, wind."""

    def __init__(self, fam: Family, seed: int, lander):
        r = np.random.default_rng([seed, 7919])
        onset = int(r.integers(ONSET[0], ONSET[1] + 1))
        self.param = fam.value * r.choice([-1.0, 1.0]) if fam.fault == "side_stuck" else fam.value
        self.wind_idx, self.torque_idx = (int(v) for v in r.integers(-9999, 9999, size=2))
        noise = np.random.default_rng([seed, 104729]).standard_normal((N_STEPS, NOISE_COMPONENTS))
        held = int(fam.value) if fam.fault == "freeze" else 0
        super().__init__(fam.fault, onset, held, FREEZE_PERIOD.get(held, 1), np.arange(NOISE_COMPONENTS), noise,
                         fam.value if fam.fault == "noise" else 0.0)
        self.fam = fam
        # before the reset: a reset with the wind on draws its indices from the env's stream (the initial push
        # would differ from nominal's) and blows during the reset's own first step
        lander.enable_wind = False
        import gymnasium.envs.box2d.lunar_lander as LL
        self._ll, self._main_power = LL, LL.MAIN_ENGINE_POWER

    def before_step(self, t: int, lander) -> None:
        since = t - self.onset
        if t == 0:
            lander.world.gravity = (0.0, NOMINAL_GRAVITY)
        if self.active(t) and since == 0 and self.fault == "gravity":
            lander.world.gravity = (0.0, float(self.fam.value))
        if self.active(t) and since == 0 and self.fault == "wind":
            lander.enable_wind, lander.wind_power = True, float(self.fam.value)
            lander.turbulence_power = TURBULENCE[float(self.fam.value)]
            lander.wind_idx, lander.torque_idx = self.wind_idx, self.torque_idx
        gain = 1.0 - (1.0 - self.fam.value) * min(since / GAIN_RAMP_STEPS, 1.0) \
            if self.active(t) and self.fault == "main_gain" else 1.0
        self._ll.MAIN_ENGINE_POWER = self._main_power * gain  # LunarLander.step reads the module constant

    def act(self, t: int, a: np.ndarray) -> np.ndarray:
        if self.active(t) and self.fault == "side_stuck":
            a[1] = self.param
        return a

    def close(self) -> None:
        self._ll.MAIN_ENGINE_POWER = self._main_power


def simulate_family(family: str, model, seeds) -> S.Episodes:
    """Run len(seeds) LunarLander episodes of one family, one by one (Box2D), with the model's fast path.

    Random streams per episode: the env's own reset(seed) (terrain, initial push, engine dispersion), the
    onset, the family's draw and the wind's indices from default_rng([seed, 7919]), the sensor noise from
    default_rng([seed, 104729]). ``theta`` and ``thdot`` hold the true body angle and angular velocity; the
    bookkeeping (``t_fail``, ``window_end``) is ``harm_box2d.simulate``'s, a failure the env's failing
    termination (``game_over``: the crash, or |x| >= 1), not a landing.
    """
    fam = FAMILIES[family]
    return HB2.simulate(f"harm_lunarlander_{family}", ENV_ID, model, seeds, N_STEPS,
                        lambda s, lander: _LanderChange(fam, s, lander),
                        lambda lander, o: bool(lander.game_over or abs(float(o[0])) >= 1.0), (8, 2), (4, 5))


operation_mask = HB2.operation_mask
