# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Why the danger forecast's nominal-plant ceiling is far below the issue prototype's 'true-plant' 20-29 steps.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/harm_ceiling.py --n 10

On the harm benchmark's harmful families gain_ramp, angle_bias_ramp and mass_2_5 (episodes
SEED_TEST + 10000 i + 5000 + [0, n): not the benchmark's test episodes), the danger detector (armed after
22 steps, H = 25, K = 8) with the forecast's plant replaced by:

  sim nominal           the simulator with the nominal parameters, from the observed state (the benchmark's ceiling)
  sim true              the simulator with the episode's true parameters at each step (mass, observed-angle
                        bias, actuator gain), from the observed state
  sim true, true state  the same from the true noise-free state
  greybox <fit> true    the fitted plant (ls or iv, on the 200 calibration episodes) with the grey-box
                        correction given the true (g, c): g = 1/m - 1, c = -5 sin b
and prints the median lead (steps) before the falls at p > 0.5 and p > 0 (any member leaving).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime import detectors as D  # noqa: E402
from salsa_ros.runtime import forecast as F  # noqa: E402
from salsa_ros.tools import ew_scenarios as S  # noqa: E402
from salsa_ros.tools import harm_benchmark as HB  # noqa: E402
from salsa_ros.tools import harm_scenarios as HS  # noqa: E402


class TruePendulum:
    """Pendulum physics with per-row (mass, observed-angle bias, actuator gain): the episode's true plant."""

    obs_dim, action_dim = 3, 1

    def __init__(self, noise_std):
        self.noise_std, self.dt = np.asarray(noise_std), S.DT

    def step(self, obs, action, p=None):
        m, b, g = (1.0, 0.0, 1.0) if p is None else (p[:, 0], p[:, 1], p[:, 2])
        th = np.arctan2(obs[:, 1], obs[:, 0]) - b
        th1, thd1 = HS.plant_step(th, obs[:, 2], np.clip(g * action[:, 0], -2, 2), m=m)
        return S.pendulum_obs(th1 + b, thd1)


def leads(fc, ep, start, obs, params, danger):
    T = np.arange(S.N_STEPS)
    pr = np.where(fc.safe_set.inside(obs), 0.0, np.nan)
    rows = np.flatnonzero(((T[None] >= start[:, None]) & fc.safe_set.inside(obs)).ravel())
    flat = pr.reshape(-1)
    K = fc.members
    for i in range(0, rows.size, 512):
        j = rows[i:i + 512]
        pp = None if params is None else np.repeat(params.reshape(-1, params.shape[-1])[j][:, None], K, 1)
        flat[j] = fc.forecast(obs.reshape(-1, 3)[j], ep.prev_action.reshape(-1, 1)[j], pp).exit_probability
    sc = danger.score_batch({"forecast_exit_probability": pr})
    end = np.where(ep.failed, ep.t_fail, S.N_STEPS)[:, None]
    out = []
    for thr in (0.5, 0.0):
        win = (sc > thr) & (T[None] >= start[:, None]) & (T[None] < end)
        hit = win.any(1)
        d = (ep.t_fail - np.argmax(win, 1))[ep.failed & hit]
        out.append(float(np.median(d)) if d.size else float("nan"))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10)
    a = ap.parse_args()
    model = load_model(HB.DEFAULT_MODEL)
    cal = HS.simulate_family("nominal", model, HB.SEED_CAL + np.arange(200))
    N, T = cal.obs.shape[:2]
    follows = np.ones((N, T - 1), bool)
    follows[:, -1] = False
    tr = (cal.obs[:, :-1].reshape(-1, 3), cal.action[:, :-1].reshape(-1, 1), cal.obs[:, 1:].reshape(-1, 3), S.DT, 3)
    plants = {"ls": F.fit_polynomial_plant(*tr, 1e-4, [(0, 1)], follows=follows.ravel()),
              "iv": F.fit_polynomial_plant(*tr, 1e-3, [(0, 1)], follows=follows.ravel(), fit="iv")}
    true = F.Forecaster(model.fast, TruePendulum(plants["ls"].noise_std), "pendulum", 25, 8)
    danger = D.DangerDetector(arm_steps=22)
    Ts = np.arange(S.N_STEPS)
    print("| plant in the forecast | family | lead p > 0.5 (steps) | lead p > 0 |\n|---|---|---|---|")
    for fam in ("gain_ramp", "angle_bias_ramp", "mass_2_5"):
        fi = list(HS.FAMILIES).index(fam)
        ep = HS.simulate_family(fam, model, HB.SEED_TEST + 10000 * fi + 5000 + np.arange(a.n))
        n = a.n
        start = np.where(ep.t_onset >= 0, ep.t_onset, S.N_STEPS)
        since = np.clip(Ts[None] - start[:, None], 0, None)
        on = Ts[None] >= start[:, None]
        one, zero = np.ones((n, S.N_STEPS)), np.zeros((n, S.N_STEPS))
        mass = np.where(on, 2.5, 1.0) if fam == "mass_2_5" else one
        bias = np.where(on, ep.fault_param[:, None] * np.minimum(since / 100, 1), 0.0) \
            if fam == "angle_bias_ramp" else zero
        gain = np.where(on, 1 - 0.8 * np.minimum(since / 100, 1), 1.0) if fam == "gain_ramp" else one
        true_obs = S.pendulum_obs(ep.theta + bias, ep.thdot)
        rows = [("sim nominal", true, ep.obs, np.stack([one, zero, one], -1)),
                ("sim true", true, ep.obs, np.stack([mass, bias, gain], -1)),
                ("sim true, true state", true, true_obs, np.stack([mass, bias, gain], -1))]
        if fam != "gain_ramp":  # an actuator gain is the executed action's, not the plant's input: not (g, c)
            gc = np.stack([1.0 / mass - 1.0, -5.0 * np.sin(bias)], -1)
            for k, pl in plants.items():
                fc_k = F.Forecaster(model.fast, F.GreyBoxPlant(pl), "pendulum", 25, 8)
                rows.append((f"greybox {k} true (g, c)", fc_k, ep.obs, gc))
        for label, fc, o, prm in rows:
            l5, l0 = leads(fc, ep, start, o, prm, danger)
            print(f"| {label} | {fam} ({int(ep.failed.sum())} falls) | {l5:g} | {l0:g} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
