# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The danger detector's arm rule: time inside the safe set against a forecast that has held safe.

"inside" against "held", on the harm-aware benchmark's protocol (results/danger_arm/rule.txt, written before
this ran).

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/arm_rule_study.py --out bench/results/arm_rule

The shipped model and plant file, the nominal forecast (safe set pendulum, H 25, K 8, p > 0.5), p computed at
every step inside the safe set; each rule calibrated on the same nominal calibration episodes; the test
families scored as `salsa-benchmark harm` scores them (harm_benchmark.score_family).
"""
import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime import detectors as D  # noqa: E402
from salsa_ros.runtime.forecast import load_forecaster  # noqa: E402
from salsa_ros.tools import harm_benchmark as HB  # noqa: E402
from salsa_ros.tools import harm_scenarios as HS  # noqa: E402

PLANT = "salsa_ros/models/plants/pendulum_h3.npz"


def scores(p: np.ndarray, arm_a: int, arm_b: int) -> dict:
    p0 = np.nan_to_num(p, nan=0.0)
    return {"inside": np.where(D.inside_run(~np.isnan(p)) >= arm_a, p0, 0.0),
            "held": np.where(D.held_armed(p, arm_b), p0, 0.0)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-cal", type=int, default=300)
    ap.add_argument("--n-nominal", type=int, default=600)
    ap.add_argument("--n-family", type=int, default=100)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="bench/results/arm_rule")
    a = ap.parse_args()
    t0 = time.time()
    model = load_model(HB.DEFAULT_MODEL)
    fc = load_forecaster(model, PLANT, "pendulum", 25, 8)
    cal = HS.simulate_family("nominal", model, HB.SEED_CAL + np.arange(a.n_cal))
    N = cal.obs.shape[0]
    p_cal = HB.forecast_scores(fc, cal, np.zeros(N, int), label="calibration", workers=a.workers)
    arm_a = D.arm_steps_from_nominal(~np.isnan(p_cal))
    arm_b = D.held_arm_steps_from_nominal(p_cal)
    print(f"arm steps: inside {arm_a}, held {arm_b} (from {N} calibration episodes)", file=sys.stderr)
    fixed = {"inside@0.5": ("inside", D.DANGER_THRESHOLD), "held@0.5": ("held", D.DANGER_THRESHOLD)}
    out = {"arm_steps": {"inside": arm_a, "held": arm_b}, "n_cal": N, "plant": PLANT, "results": {}}
    for fi, fam in enumerate(HS.FAMILIES):
        n = a.n_nominal if fam == "nominal" else a.n_family
        ep = HS.simulate_family(fam, model, HB.SEED_TEST + 10000 * fi + np.arange(n))
        p = HB.forecast_scores(fc, ep, np.zeros(n, int), label=fam, workers=a.workers)
        out["results"][fam] = HB.score_family(fam, ep, scores(p, arm_a, arm_b), {}, fixed, {})
        print(f"{fam}: {json.dumps(out['results'][fam]['detectors'])} ({time.time() - t0:.0f} s)", file=sys.stderr)
    out["wall_s"] = time.time() - t0
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "arm_rule.json").write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
