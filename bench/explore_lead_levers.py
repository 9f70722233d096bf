# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Exploration (not the benchmark): levers tried on 2026-12-21 for the danger forecast's lead on two families.

    PYTHONPATH=. .venv/bin/python bench/explore_lead_levers.py --mode plain --noise-scale 6 [--n 30] [--members 8]

The shipped alarm warns 0.35 s before the angle-bias-ramp falls and 0.45 s before the mass-2.5 falls (issue 27
asks for 0.5 s). Each mode changes one thing in the forecast of config/pendulum.yaml (its model and plant, 25 steps,
8 members) and prints recall and median lead before falls, the no-fall episodes alarmed, and nominal onsets:

  plain    the nominal plant, member noise multiplied by --noise-scale (a robustness margin: do members fall
           sooner where the margin is small?)
  rw       the nominal plant, each member's torque offset drifting linearly at --drift-sd * z_k N m per step
           (z_k fixed normal draws, member 0 none): a plant whose offset keeps changing
  nodrift  the grey-box correction (gain and offset identified over --window steps, as
           forecast.GreyBoxIdentifier), the reference for
  drift    the same with a third parameter, the offset's drift per step (prior sd --drift-sd), identified
           and extrapolated over the horizon

Simplified alarm (not the monitor's detector): armed once p = 0 for 2 consecutive steps, then p > level.
Exploration seeds 990000 + 1000 i (disjoint from every benchmark's); 30 episodes per harmful family, 90 nominal
(0.5 h), 15 of delay_2 and mass_1_6 (no falls: their share alarmed).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from salsa_ros import load_model
from salsa_ros.runtime import forecast as F
from salsa_ros.tools import harm_scenarios as HS

MODEL = "salsa_ros/models/pendulum_prev_h3.npz"
PLANT = "salsa_ros/models/plants/pendulum_prev_h3_sim.npz"
DT = 0.05


class DriftPlant(F.GreyBoxPlant):
    """A GreyBoxPlant whose params are (g, c, dc): the offset at horizon step k is c + dc * (k - 1)."""

    def __init__(self, base):
        super().__init__(base)
        self.k = 0  # horizon step: reset before each forecast call (one plant call per step for all rows)

    def step(self, obs, action, params=None):
        if params is None:
            return self.base.step(obs, action)
        self.k += 1
        g, c, dc = params[:, :1], params[:, 1:2], params[:, 2:3]
        return super().step(obs, action, np.concatenate([g, c + dc * (self.k - 1)], axis=1))


def identify(plant, obs, pa, window, drift_sd, hr, with_drift):
    """Per step (g, c, dc) and the posterior's Cholesky factor, from the last ``window`` transitions."""
    N, T = obs.shape[:2]
    inv_sd = 1.0 / np.asarray(plant.info.get("residual_rms", plant.noise_std))
    prior = np.diag([0.5 ** -2, (0.5 * hr) ** -2, max(drift_sd, 1e-3) ** -2])
    ok = F.usable_transitions(obs)
    r, X = plant.regressors(obs[:, :-1], pa[:, 1:], obs[:, 1:])
    j = np.arange(T - 1)[None, :, None, None]
    Xt = np.concatenate([X, X[..., 1:2] * j], axis=-1)         # the drift's regressor in absolute time
    Xw, rw = Xt * inv_sd[:, None], r * inv_sd
    G = np.where(ok[..., None, None], np.einsum("ntip,ntiq->ntpq", Xw, Xw), 0)
    g = np.where(ok[..., None], np.einsum("ntip,nti->ntp", Xw, rw), 0)
    cG = np.concatenate([np.zeros((N, 1, 3, 3)), np.cumsum(G, 1)], 1)
    cg = np.concatenate([np.zeros((N, 1, 3)), np.cumsum(g, 1)], 1)
    t = np.arange(T)
    lo = np.maximum(t - window, 0)
    S = np.tile(np.eye(3), (T, 1, 1))
    S[:, 1, 2] = -t                                             # re-centred on now: c(j) = c + dc (j - t)
    Gt = np.einsum("tpa,ntpq,tqb->ntab", S, cG[:, t] - cG[:, lo], S) + prior
    gt = np.einsum("tpa,ntp->nta", S, cg[:, t] - cg[:, lo])
    if not with_drift:
        Gt[..., 2, :] = Gt[..., :, 2] = 0
        Gt[..., 2, 2] = 1
        gt[..., 2] = 0
    cov = np.linalg.inv(Gt)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    if not with_drift:
        cov[..., 2, :] = cov[..., :, 2] = 0
        cov[..., 2, 2] = 1e-30
    return (cov @ gt[..., None])[..., 0], np.linalg.cholesky(cov)


def exit_probability(a, model, base, ep):
    N, T = ep.obs.shape[:2]
    if a.mode == "plain":
        fc = F.Forecaster(model.fast, base, "pendulum", 25, a.members, noise_scale=a.noise_scale)
        return fc.forecast(ep.obs, ep.prev_action).exit_probability
    plant = DriftPlant(base)
    fc = F.Forecaster(model.fast, plant, "pendulum", 25, a.members)
    hr = float(np.asarray(model.fast._half_range).reshape(-1)[0])
    if a.mode == "rw":
        z = np.random.default_rng([0, 577]).standard_normal(a.members)
        z[0] = 0.0
        pp = np.zeros((T, a.members, 3))
        pp[..., 2] = a.drift_sd * z
    else:
        th, L = identify(plant, ep.obs, ep.prev_action, a.window, a.drift_sd, hr, a.mode == "drift")
    out = np.full((N, T), np.nan)
    for i in range(N):
        if a.mode != "rw":
            pp = F.member_params(th[i], L[i], a.members, 0)
        plant.k = 0
        out[i] = fc.forecast(ep.obs[i], ep.prev_action[i], pp).exit_probability
    return out


def alarms(p, level, arm=2):
    run = np.zeros(p.shape[0], int)
    armed = np.zeros(p.shape, bool)
    for t in range(p.shape[1]):
        run = np.where(p[:, t] == 0, run + 1, 0)
        armed[:, t] = run >= arm
    return np.maximum.accumulate(armed, axis=1) & (np.nan_to_num(p, nan=0.0) > level)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("plain", "rw", "nodrift", "drift"), required=True)
    ap.add_argument("--noise-scale", type=float, default=1.0)
    ap.add_argument("--drift-sd", type=float, default=0.025)
    ap.add_argument("--window", type=int, default=40)
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--n", type=int, default=30)
    a = ap.parse_args()
    model = load_model(MODEL)
    base = F.PolynomialPlant.load(PLANT)
    t0 = time.time()
    res = {}
    for i, (fam, n) in enumerate([("angle_bias_ramp", a.n), ("mass_2_5", a.n), ("nominal", 3 * a.n),
                                  ("delay_2", a.n // 2), ("mass_1_6", a.n // 2)]):
        ep = HS.simulate_family(fam, model, 990000 + 1000 * i + np.arange(n))
        res[fam] = (ep, exit_probability(a, model, base, ep))
    print(f"{vars(a)}  ({time.time() - t0:.0f} s)")
    for level in (0.125, 0.25, 0.375, 0.5):
        line = [f"p > {level}:"]
        for fam, (ep, p) in res.items():
            al = alarms(p, level)
            if fam == "nominal":
                onsets = int((al[:, 1:] & ~al[:, :-1]).sum() + al[:, 0].sum())
                line.append(f"nominal {onsets} onsets in {al.size * DT / 3600:.2f} h")
                continue
            leads, falls, quiet, alarmed = [], 0, 0, 0
            for k in np.flatnonzero(ep.window_start >= 0):
                ws, tf = ep.window_start[k], ep.t_fail[k]
                if tf >= 0:
                    falls += 1
                    hit = np.flatnonzero(al[k, ws:tf])
                    if hit.size:
                        leads.append((tf - ws - hit[0]) * DT)
                else:
                    quiet += 1
                    alarmed += bool(al[k, ws:].any())
            lead = f"{np.median(leads):.2f} s" if leads else "-"
            line.append(f"{fam} {len(leads)}/{falls} lead {lead}; no-fall alarmed {alarmed}/{quiet}")
        print("  ".join(line))


if __name__ == "__main__":
    main()
