# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor's built-in default risk threshold (rho_persistence, no calibration), chosen from data.

For each shipped model with a batched simulator (Pendulum, CartPole), 200 nominal episodes (seeds 0-199,
every phase: swing-up / recovery from the reset and balancing, the benchmark's disturbances and sensor noise)
are calibrated with salsa-calibrate at 5% of episodes (rho_persistence, raise_steps 3, clear_steps 5; 100
episodes calibrate, 100 held out). The default is the largest of those thresholds, rounded up to 0.05: a
model-agnostic value that raises on about 5% of nominal episodes or fewer for each of them (it is not a
calibration for any model: the monitor WARNs "not calibrated" while it is in use).

    python bench/default_risk_threshold.py        # writes bench/results/default_risk_threshold.json
"""
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools import calibrate as C  # noqa: E402
from salsa_ros.tools.ew_scenarios import simulate, simulate_cartpole  # noqa: E402

CASES = [("pendulum_h3.npz", simulate, "pendulum_nominal", 0.05),
         ("cartpole_h3.npz", simulate_cartpole, "cartpole_nominal", 0.02)]


def main() -> int:
    t0 = time.time()
    out = {"command": "python bench/default_risk_threshold.py", "seeds": "0-199", "rate_per_episode": 0.05,
           "raise_steps": 3, "clear_steps": 5, "models": {}}
    with tempfile.TemporaryDirectory() as d:
        for fname, sim, scen, dt in CASES:
            path = REPO / "salsa_ros" / "models" / fname
            m = load_model(path)
            ep = sim(scen, m, np.arange(200))
            npz = Path(d) / f"{fname}.npz"
            np.savez(npz, obs=ep.obs, action=ep.action, dt=dt)
            doc = C.run([str(path), str(npz), "--rate-per-episode", "0.05", "--detector", "rho_persistence",
                         "--out", str(Path(d) / "c.yaml"), "--no-progress"])
            r = doc["detectors"]["rho_persistence"]
            out["models"][fname] = {"model_id": m.model_id, "threshold": r["threshold"],
                                    "holdout": r["achieved"]["holdout"], "steps_per_episode": int(ep.obs.shape[1])}
    thr = max(v["threshold"] for v in out["models"].values())
    out["default_raise_threshold"] = round(math.ceil(thr / 0.05 - 1e-9) * 0.05, 2)
    out["wall_s"] = round(time.time() - t0, 1)
    res = REPO / "bench" / "results" / "default_risk_threshold.json"
    res.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
