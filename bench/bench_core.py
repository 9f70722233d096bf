"""Single-step evaluation cost: A_t plus the eigenvalues of I + A_t.

Times, in one process on one core, three ways of doing what the monitor does
per observation, at latent sizes h = 3, 8, 16 (Pendulum-sized networks:
obs 3, dynamics [100, 100, 100]):

  fast   - FastSalsa.eig_step: numpy matmuls on weights exported at load time
  torch  - SalsaModel.dynamics (torch forward, float64) + np.linalg.eigvals
  eig    - np.linalg.eigvals of an h x h matrix alone (the floor / baseline)

Target (issue 2): fast median <= 30 us at h <= 8.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_core.py [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from salsa_ros import load_model, save_model  # noqa: E402
from salsa_ros.model import SalsaConfig, SalsaNet  # noqa: E402


def timeit(fn, n: int, warmup: int = 200) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3  # microseconds


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=5000, help="timed calls per case")
    ap.add_argument("--json", help="write results here")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for h in (3, 8, 16):
            torch.manual_seed(h)
            net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, latent_dim=h, action_low=[-2.0], action_high=[2.0]))
            save_model(f"{d}/m{h}.npz", net, "Pendulum-v1")
            model = load_model(f"{d}/m{h}.npz")
            fast = model.fast
            obs = rng.normal(size=3)
            eye = np.eye(h)
            M = eye + model.dynamics(obs)
            cases = {
                "fast": lambda: fast.eig_step(obs),
                "torch": lambda: np.linalg.eigvals(eye + model.dynamics(obs)),
                "eig": lambda: np.linalg.eigvals(M),
            }
            for name, fn in cases.items():
                t = timeit(fn, args.n)
                rows.append(dict(h=h, case=name, median_us=float(np.median(t)), p90_us=float(np.percentile(t, 90)),
                                 p99_us=float(np.percentile(t, 99))))
    print(f"machine: {platform.machine()} {platform.processor() or ''} cpus={os.cpu_count()} "
          f"numpy {np.__version__} torch {torch.__version__}")
    print(f"{'h':>3} {'case':>6} {'median us':>10} {'p90 us':>8} {'p99 us':>8}")
    for r in rows:
        print(f"{r['h']:>3} {r['case']:>6} {r['median_us']:>10.1f} {r['p90_us']:>8.1f} {r['p99_us']:>8.1f}")
    for h in (3, 8, 16):
        f = next(r for r in rows if r["h"] == h and r["case"] == "fast")["median_us"]
        t = next(r for r in rows if r["h"] == h and r["case"] == "torch")["median_us"]
        print(f"h={h}: torch/fast = {t / f:.1f}x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
