# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The compiled one-row step against the numpy kernel and a SAC-sized torch actor, in one process, one core.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_kernel.py [--n 3000] [--reps 7] [--json out.json]

Timed, one call at a time (time.perf_counter_ns around the call), the cases interleaved in --reps
rounds so that the machine's drift hits them alike; per case the median over all calls and the p99:

  step      Kernel.evaluate(obs (1, n), prev (1, m), diagnostics=False): A_t, eigenvalues of I + A_t, the
            radii and the predicted action (the issue's "one-row step"), backend c and numpy
  diag      the same with the action diagnostics (what the monitor's shipped configuration computes)
  act       SalsaModel.act(obs (n,), prev (m,)): the public API on one vector (validation included)
  torch     a SAC-sized actor's forward pass, 3 -> 256 -> 256 -> 2 (ReLU), torch.no_grad, one thread

on the shipped models with h <= 6 and on untrained Pendulum-sized models at h = 8, 16 (random weights).
Then, in fresh processes (SALSA_ROS_KERNEL=c / numpy): the time to import salsa_ros and load the shipped
Pendulum model, and the RSS after 1000 steps.
Targets (issue 29): step <= 10 us at h <= 4 and <= 0.2 of the torch forward; act <= 1.5 x step.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

MODELS = ["pendulum_h3", "cartpole_h3", "lunarlander_h3", "lunarlander_hover_h4", "bipedalwalker_h6"]

PROBE = r"""
import os, sys, time
t0 = time.perf_counter()
from salsa_ros import load_model
m = load_model(sys.argv[1])
t1 = time.perf_counter()
import numpy as np
o, a = np.array([1.0, 0.0, 0.1]), np.array([0.2])
for _ in range(1000):
    m.evaluate(o[None], a[None], True)
rss = next(int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmRSS:')) / 1024
print(m.fast.backend, (t1 - t0) * 1e3, rss)
"""


def stats(t) -> dict:
    t = np.asarray(t, dtype=float)
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "n": int(t.size)}


def timed(fn, n: int) -> list:
    out = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t0) / 1e3)
    return out


def random_model(h: int, d: str):
    import torch
    from salsa_ros import load_model, save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet
    torch.manual_seed(h)
    net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, latent_dim=h, action_low=[-2.0], action_high=[2.0]))
    save_model(f"{d}/m{h}.npz", net, "Pendulum-v1")
    return load_model(f"{d}/m{h}.npz")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=3000, help="timed calls per case and round")
    ap.add_argument("--reps", type=int, default=7, help="interleaved rounds")
    ap.add_argument("--json", help="write results here")
    args = ap.parse_args()
    import torch
    from salsa_ros import load_model
    from salsa_ros.runtime.kernel import compiled_available
    assert compiled_available(), "the compiled step is not built: .venv/bin/python setup.py build_ext --inplace"
    torch.set_num_threads(1)
    actor = torch.nn.Sequential(torch.nn.Linear(3, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(),
                                torch.nn.Linear(256, 2))
    x = torch.zeros(1, 3)

    def sac():
        with torch.no_grad():
            actor(x)

    td = tempfile.mkdtemp()
    models = {name: load_model(REPO / "salsa_ros" / "models" / f"{name}.npz") for name in MODELS}
    models.update({f"random_h{h}": random_model(h, td) for h in (8, 16)})
    rng = np.random.default_rng(0)
    cases = {"torch": sac}
    for name, m in models.items():
        k = m.fast
        o = (k.obs_offset + rng.normal(size=k.n) / k.inv_obs_scale)
        a = (k.low + k.high) / 2
        o1, a1 = o[None].copy(), a[None].copy()
        for backend in ("c", "numpy"):
            def use(b=backend, k=k):  # switch the backend before each timed block
                k.set_backend(b)
            cases[f"{name} step {backend}"] = (use, lambda k=k, o1=o1, a1=a1: k.evaluate(o1, a1, False))
            cases[f"{name} diag {backend}"] = (use, lambda k=k, o1=o1, a1=a1: k.evaluate(o1, a1, True))
            cases[f"{name} act {backend}"] = (use, lambda m=m, o=o, a=a: m.act(o, a))
    times = {c: [] for c in cases}
    for _ in range(args.reps):
        for c, v in cases.items():
            setup, fn = (None, v) if callable(v) else v
            if setup:
                setup()
            for _ in range(200):  # warm-up
                fn()
            times[c] += timed(fn, args.n)
    for m in models.values():
        m.fast.set_backend("c")
    rows = {c: stats(t) for c, t in times.items()}
    torch_us = rows["torch"]["median_us"]
    print(f"SAC-sized torch forward (3-256-256-2): median {torch_us:.1f} us, p99 {rows['torch']['p99_us']:.1f} us")
    print(f"{'model':>22} {'h':>3} {'step c':>7} {'step np':>8} {'c/np':>5} {'c/torch':>7} {'diag c':>7} "
          f"{'diag np':>8} {'act c':>6} {'act/step':>8} {'act np':>7}")
    summary = {}
    for name, m in models.items():
        g = lambda c: rows[f"{name} {c}"]["median_us"]  # noqa: E731
        s = {"h": m.latent_dim, "step_c_us": g("step c"), "step_numpy_us": g("step numpy"),
             "step_c_over_torch": g("step c") / torch_us, "diag_c_us": g("diag c"), "diag_numpy_us": g("diag numpy"),
             "act_c_us": g("act c"), "act_numpy_us": g("act numpy"), "act_over_step": g("act c") / g("step c")}
        summary[name] = s
        print(f"{name:>22} {s['h']:>3} {s['step_c_us']:>7.1f} {s['step_numpy_us']:>8.1f} "
              f"{s['step_c_us'] / s['step_numpy_us']:>5.2f} {s['step_c_over_torch']:>7.2f} {s['diag_c_us']:>7.1f} "
              f"{s['diag_numpy_us']:>8.1f} {s['act_c_us']:>6.1f} {s['act_over_step']:>8.2f} {s['act_numpy_us']:>7.1f}")
    probes = {}
    for backend in ("c", "numpy"):
        res = []
        for _ in range(5):
            env = dict(os.environ, SALSA_ROS_KERNEL=backend)
            out = subprocess.run([sys.executable, "-c", PROBE, str(REPO / "salsa_ros/models/pendulum_h3.npz")],
                                 capture_output=True, text=True, cwd=REPO, env=env, check=True).stdout.split()
            assert out[0] == backend, out
            res.append((float(out[1]), float(out[2])))
        probes[backend] = {"import_and_load_ms_median": float(np.median([r[0] for r in res])),
                           "rss_mb_median": float(np.median([r[1] for r in res]))}
    print("fresh process, import salsa_ros + load pendulum_h3 (median of 5) and RSS after 1000 steps:")
    for b, p in probes.items():
        print(f"  {b:>5}: {p['import_and_load_ms_median']:.1f} ms, {p['rss_mb_median']:.1f} MB")
    machine = (f"{platform.machine()} {platform.processor() or ''} cpus={os.cpu_count()} numpy {np.__version__} "
               f"torch {torch.__version__} load {os.getloadavg()[0]:.1f}")
    print(f"machine: {machine}")
    if args.json:
        out = {"command": " ".join(sys.argv), "machine": machine, "torch": rows["torch"], "models": summary,
               "rows": rows, "fresh_process": probes}
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
