# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Which polynomial plant can forecast LunarLander, and what the danger forecast costs per observation there.

On nominal episodes only (no family, no detector): plants of degree 1-3 (the engines' powers as input,
``harm_benchmark_lunarlander.fit_plant``'s features) fitted on 30 nominal calibration episodes of the benchmark
(its SEED_CAL), each rolled in closed loop with the exact policy 20 steps ahead from every 10th step of 6 other
nominal episodes (seeds 555-560): the share of non-finite rollouts, the median 20-step error against what
happened, the share of nominal steps the noise-free forecast (H = 40) puts out of the safe set. This is how
harm-lunarlander's default degree (1) was chosen. Then the forecast's cost: thread CPU time of 300 one-row
forecasts (H = 25 and 40, K = 8) with the degree-1 plant.

    python bench/harm_lunarlander_plant.py --out bench/results/harm_lunarlander/plant_check.json
"""
import argparse
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime import forecast as F  # noqa: E402
from salsa_ros.tools import harm_benchmark_lunarlander as HBL  # noqa: E402
from salsa_ros.tools import harm_scenarios_lunarlander as HL  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    out_path = ap.parse_args().out
    t0 = time.time()
    m = load_model(HBL.DEFAULT_MODEL)
    cal = HL.simulate_family("nominal", m, HBL.SEED_CAL + np.arange(30))
    N, T = cal.obs.shape[:2]
    alive = HL.operation_mask(cal)
    ok = alive[:, 1:] & alive[:, :-1]
    S0, U0, S1 = cal.obs[:, :-1][ok], cal.action[:, :-1][ok], cal.obs[:, 1:][ok]
    hold = np.zeros((N, T - 1), bool)
    hold[24:] = True
    ep = HL.simulate_family("nominal", m, 555 + np.arange(6))
    res = {"degrees": {}}
    for deg in (1, 2, 3):
        cfg = HBL.LunarLanderHarmConfig(n_cal=30, degree=deg)
        plant = HBL.fit_plant(S0, U0, S1, hold[ok], None, cfg)
        fc = F.Forecaster(m.fast, plant, HBL.SAFE_SET, 40, 1)
        out, err = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a diverging plant overflows: that is what is counted
            for i in range(len(ep.seeds)):
                L = ep.window_end[i]
                o, p = ep.obs[i, :L], ep.prev_action[i, :L]
                out.append(fc.forecast(o, p).exit_probability > 0.5)
                for t in range(0, L - 21, 10):
                    s, u = o[t:t + 1].copy(), fc.policy.to_unit(p[t:t + 1])
                    for _ in range(20):
                        u = fc.policy.step_unit(s, u)
                        s = plant.step(s, fc.policy.from_unit(u))
                    err.append(np.abs(s[0, :6] - o[t + 20, :6]))
        err = np.array(err)
        finite = np.isfinite(err).all(1)
        res["degrees"][deg] = {"residual_rms": plant.info["residual_rms"],
                               "raw_action_residual_rms": plant.info["raw_action_residual_rms"],
                               "step_change_std": plant.info["step_change_std"],
                               "nonfinite_20_step_share": float(1 - finite.mean()),
                               "median_20_step_error": np.median(err[finite], 0).tolist(),
                               "nominal_steps_out_at_h40": float(np.concatenate(out).mean())}
        print(deg, json.dumps(res["degrees"][deg]))
    plant = HBL.fit_plant(S0, U0, S1, hold[ok], None, HBL.LunarLanderHarmConfig(n_cal=30))
    o, p = cal.obs[alive], cal.prev_action[alive]
    idx = np.random.default_rng(0).choice(len(o), 300, replace=False)
    res["cost_ms"] = {}
    for H in (25, 40):
        fc = F.Forecaster(m.fast, plant, HBL.SAFE_SET, H, 8)
        ts = []
        for i in idx:
            c = time.thread_time()
            fc.forecast(o[i:i + 1], p[i:i + 1])
            ts.append(time.thread_time() - c)
        res["cost_ms"][f"H{H}_K8"] = {"median": 1e3 * float(np.median(ts)), "q90": 1e3 * float(np.percentile(ts, 90)),
                                      "share_of_period": float(np.median(ts) / HL.DT)}
        print(H, res["cost_ms"][f"H{H}_K8"])
    res["wall_s"] = time.time() - t0
    with open(out_path, "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
