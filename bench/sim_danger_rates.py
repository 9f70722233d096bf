# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""bench_live_harm.py's episodes without ROS: the shipped danger alarm on the lockstep loop, in minutes.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/sim_danger_rates.py --nominal 1100 --faulty 100 \\
        --seed 60000 --json bench/results/sim_danger_rates.json

The same episodes as ``bench/bench_live_harm.py --seed SEED`` (chunks of ``--chunk`` episodes, sim seed
SEED + c0 per chunk, sensor noise 0.01, the change m -> 2.5 / 1.6 at step 100 on seeds SEED + 1000 / + 2000)
from ``salsa_ros.tools.sim_offline`` (the loop the lockstep nodes are tested equal to), and the monitor's
danger_residual detector built from the parameter file as the monitor builds it (plant file, safe set,
horizon, members, arm rule, calibration file; detectors.make_forecast_detector), scored batched
(online == batch, tested). The flag is the score above the file's raise_threshold (raise_steps 1); onsets,
rates, falls and leads are counted by bench_live_harm's own ``summarise``. What it does not include: ROS
transport and pacing (every observation is evaluated here).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import numpy as np  # noqa: E402

from bench_live_harm import ONSET, families, summarise  # noqa: E402


def episodes(model, fc, seed: int, n: int, chunk: int, fault: str, noise: float) -> dict:
    """Per-step arrays (n, 200) of the replica: pexit, resid (0: executed = predicted here), theta."""
    from salsa_ros.tools.faults import FaultSchedule
    from salsa_ros.tools.fit_plant import episode_exit_probability
    from salsa_ros.tools.sim_offline import run_offline
    out = {k: np.full((n, 200), np.nan) for k in ("pexit", "resid", "theta")}
    for c0 in range(0, n, chunk):
        m = min(chunk, n - c0)
        sched = FaultSchedule.from_strings(param_changes=fault, obs_noise_std=noise)
        run = run_offline(model, "salsa/Pendulum-v0", seed + c0, m, sched)
        step = np.concatenate([np.arange(np.sum(run.episode == e)) for e in range(m)])
        rows = c0 + run.episode
        p = episode_exit_probability(fc, model, run)  # as salsa-fit-plant calibrates the arm rule on it
        out["pexit"][rows, step] = p[run.episode, step]
        out["resid"][rows, step] = 0.0
        out["theta"][rows, step] = np.arctan2(run.obs[:, 1], run.obs[:, 0])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=str(REPO / "config" / "pendulum.yaml"))
    ap.add_argument("--nominal", type=int, default=1100)
    ap.add_argument("--faulty", type=int, default=100)
    ap.add_argument("--seed", type=int, default=60000)
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--obs-noise", type=float, default=0.01)
    ap.add_argument("--plant", default=None, help="forecast_plant instead of the parameter file's (a candidate)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    from salsa_ros import load_model
    from salsa_ros.runtime.params_file import node_params
    from salsa_ros.tools.harm_benchmark import shipped_alarm
    model = load_model(REPO / node_params(a.params, "monitor")["model_file"])
    alarm = shipped_alarm(a.params, model, root=REPO, plant=a.plant)  # as the monitor builds it
    fc, det = alarm["forecaster"], alarm["detector"]
    threshold = alarm["threshold"]  # the flag's level: the monitor's RiskConfig
    res = {"params": a.params, "plant": a.plant or alarm["params"]["forecast_plant"], "command": " ".join(sys.argv),
           "detector": det.params(), "raise_threshold": threshold, "runs": []}
    nominal, harmful, harmless = families(a.nominal, a.faulty, a.seed)
    plan = (nominal, harmful, ("harmful m=3.0", a.faulty, f"m=3.0@{ONSET}", a.seed + 3000), harmless)
    for label, n, fault, seed in plan:
        if n <= 0:
            continue
        t0 = time.time()
        arr = episodes(model, fc, seed, n, a.chunk, fault, a.obs_noise)
        score = det.score_batch({"forecast_exit_probability": arr["pexit"], "residual": arr["resid"]})
        arr["at_risk"] = (score > threshold).astype(float)
        r = summarise(label, n, seed, fault, [{"arrays": arr, "counts": {"sim_stepped_without_report": 0},
                                               "wall_s": time.time() - t0}])
        res["runs"].append(r)
        print(json.dumps({k: v for k, v in r.items() if k not in ("leads_s", "monitor_counts")}), flush=True)
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
