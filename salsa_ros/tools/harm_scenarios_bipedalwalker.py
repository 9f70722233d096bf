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
from salsa_ros.tools import harm_box2d as HB2
from salsa_ros.tools.harm_scenarios import Family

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


class _WalkerChange(HB2.Change):
    """A BipedalWalker family's change: the observation artefacts, leg 1's torques, the hull's mass, a push."""

    def __init__(self, fam: Family, seed: int):
        r = np.random.default_rng([seed, 7919])
        onset = int(r.integers(ONSET[0], ONSET[1] + 1))
        self.param = fam.value * r.choice([-1.0, 1.0]) if fam.fault == "push" else fam.value
        noise = np.random.default_rng([seed, 104729]).standard_normal((N_STEPS, NOISED.size))
        held = int(fam.value) if fam.fault == "freeze" else 0
        super().__init__(fam.fault, onset, held, FREEZE_PERIOD.get(held, 1), NOISED, noise,
                         fam.value if fam.fault == "noise" else 0.0)
        self.fam = fam

    def before_step(self, t: int, walker) -> None:
        if not (self.active(t) and t == self.onset):
            return
        if self.fault == "hull_mass":  # the reset rebuilds the hull: nothing to restore
            walker.hull.fixtures[0].density *= self.fam.value
            walker.hull.ResetMassData()
        if self.fault == "push":  # acts before the step is observed
            walker.hull.ApplyLinearImpulse((float(self.param) * walker.hull.mass, 0.0), walker.hull.worldCenter,
                                           True)

    def act(self, t: int, a: np.ndarray) -> np.ndarray:
        if self.active(t) and self.fault == "leg_gain":
            a[:2] = a[:2] * self.fam.value
        if self.active(t) and self.fault == "knee_stuck":
            a[1] = self.fam.value
        return a


def simulate_family(family: str, model, seeds) -> S.Episodes:
    """Run len(seeds) BipedalWalker episodes of one family, one by one (Box2D), with the model's fast path.

    Random streams per episode: the env's own reset(seed) (the terrain), the onset and the family's draw from
    default_rng([seed, 7919]), the sensor noise from default_rng([seed, 104729]). ``theta`` and ``thdot`` hold
    the true hull angle and angular rate; the bookkeeping (``t_fail``, ``window_end``) is
    ``harm_box2d.simulate``'s, a failure the env's failing termination (the hull on the ground, x < 0), not
    the end of the terrain.
    """
    fam = FAMILIES[family]
    return HB2.simulate(f"harm_bipedalwalker_{family}", ENV_ID, model, seeds, N_STEPS,
                        lambda s, walker: _WalkerChange(fam, s),
                        lambda walker, o: bool(walker.game_over or walker.hull.position[0] < 0), (24, 4), (0, 1))


operation_mask = HB2.operation_mask
