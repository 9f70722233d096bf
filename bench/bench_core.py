# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""In-process cost per observation of the monitor as shipped, against the code before the lean runtime.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_core.py [--baseline-rev ef277c6] [--n 3000] [--json out.json]

What is timed, one observation at a time on one core (time.perf_counter_ns around the call):

  shipped   MonitorPipeline.observation with the shipped model and config/pendulum.yaml's monitor
            parameters (detector, thresholds, action diagnostics, kreiss_every, chatter, the danger
            forecast when the file sets forecast_plant; the Kreiss executor on, as in the node), fed a
            recorded closed-loop run (tests/fixtures/pre_lean_run.npz) with its executed actions in
            between (on_action is not timed)
  no_forecast  the same without the danger forecast, detector salsa at its calibrated threshold (the
            shipped configuration when the issue-29 target was set, 8e3358d's: what the target means)
  kernel    Kernel.evaluate alone (one row, diagnostics on): the floor of the above
  h8, h16   the same pipeline on an untrained model with h = 8 / 16 (Pendulum-sized networks),
            detector rho_persistence (calibrated detectors exist for the shipped model only)
  baseline  with --baseline-rev: StabilityMonitor.on_observation(complete=True) of that revision
            (a temporary git worktree, its own shipped model and config), same observations, same
            process settings, run as a child process in the same session

Target (lean-runtime issue, issue 29): median <= 50 us and p99 <= 150 us at h = 3, set on the
configuration of ``no_forecast``. --profile PATH writes a cProfile of no_forecast (not timed) there.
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

FIXTURE = REPO / "tests" / "fixtures" / "pre_lean_run.npz"

# Runs in the baseline revision's tree (argv: repo, n, model, out.json): its own API of that time.
BASELINE_CODE = r"""
import json, sys, time, numpy as np, yaml
sys.path.insert(0, sys.argv[1])
from salsa_ros import load_model
from salsa_ros.runtime.monitor_core import StabilityMonitor
from salsa_ros.runtime.risk import RiskConfig
p = next(v for k, v in yaml.safe_load(open(sys.argv[1] + '/config/pendulum.yaml')).items()
         if k.split('/')[-1] == 'monitor')['ros__parameters']  # keyed 'monitor' or '/**/monitor'
m = load_model(sys.argv[1] + '/' + p['model_file'])
mon = StabilityMonitor(m, RiskConfig(p['raise_threshold'], p['clear_threshold'], p['raise_steps'], p['clear_steps']),
                       kreiss_every=p['kreiss_every'], detector=p['detector'],
                       action_diagnostics=p['action_diagnostics'])
d = np.load(sys.argv[4]); obs, act = d['obs'], d['act']
n = int(sys.argv[2]); ts = []; cpu = []
for i in range(n + 200):
    o, a = obs[i % len(obs)], act[i % len(obs)]
    c0 = time.thread_time_ns(); t0 = time.perf_counter_ns(); mon.on_observation(o, i * 0.05)
    t = time.perf_counter_ns() - t0; c = time.thread_time_ns() - c0
    mon.on_action(a, i * 0.05)
    if i >= 200: ts.append(t / 1e3); cpu.append(c / 1e3)
json.dump({'detector': p['detector'], 'kreiss_every': p['kreiss_every'], 'times_us': ts, 'cpu_us': cpu},
          open(sys.argv[3], 'w'))
"""


def stats(t, cpu=None) -> dict:
    t = np.asarray(t, dtype=float)
    out = {"median_us": float(np.median(t)), "mean_us": float(t.mean()), "p99_us": float(np.percentile(t, 99)),
           "max_us": float(t.max()), "n": int(t.size)}
    if cpu is not None:
        c = np.asarray(cpu, dtype=float)
        out.update(cpu_median_us=float(np.median(c)), cpu_mean_us=float(c.mean()),
                   cpu_p99_us=float(np.percentile(c, 99)))
    return out


def shipped_params() -> dict:
    from salsa_ros.ros.nodes import node_params
    return node_params(REPO / "config" / "pendulum.yaml", "monitor")


def time_pipeline(model, params: dict, obs, act, n: int, warmup: int = 200) -> list:
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.pipeline import MonitorPipeline
    from salsa_ros.runtime.risk import RiskConfig
    forecaster = None
    if params.get("forecast_plant"):
        from salsa_ros.runtime.forecast import load_forecaster
        forecaster = load_forecaster(model, REPO / params["forecast_plant"], params["forecast_safe_set"],
                                     params["forecast_horizon"], params["forecast_members"])
    chatter = {k: params[k] for k in ("chatter_window", "chatter_deadband", "chatter_warn") if k in params}
    mon = StabilityMonitor(model, RiskConfig(params["raise_threshold"], params["clear_threshold"],
                                             params["raise_steps"], params["clear_steps"]),
                           kreiss_every=params["kreiss_every"], detector=params["detector"],
                           action_diagnostics=params["action_diagnostics"],
                           calibration_file=params.get("calibration_file") or None, forecaster=forecaster,
                           forecast_every=params.get("forecast_every", 1), **chatter)
    pipe = MonitorPipeline(mon)
    ts, cpu = [], []
    for i in range(n + warmup):
        o, a = obs[i % len(obs)], act[i % len(obs)]
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        pipe.observation(o, i * 0.05)
        t = time.perf_counter_ns() - t0
        c = time.thread_time_ns() - c0
        pipe.action(a, i * 0.05)
        if i >= warmup:
            ts.append(t / 1e3)
            cpu.append(c / 1e3)
    pipe.close()
    return ts, cpu  # cpu: the thread's CPU time per call; on a loaded machine the wall time's tail is the queue


def random_model(h: int, d: str):
    import torch
    from salsa_ros import load_model, save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet
    torch.manual_seed(h)
    net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, latent_dim=h, action_low=[-2.0], action_high=[2.0]))
    save_model(f"{d}/m{h}.npz", net, "Pendulum-v1")
    return load_model(f"{d}/m{h}.npz")


def baseline(rev: str, n: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        tree = Path(d) / "tree"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(tree), rev], check=True)
        try:
            out = Path(d) / "base.json"
            env = dict(os.environ, PYTHONPATH=str(tree))
            subprocess.run([sys.executable, "-c", BASELINE_CODE, str(tree), str(n), str(out), str(FIXTURE)],
                           check=True, env=env, cwd=d)
            res = json.loads(out.read_text())
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], check=False)
    return {"rev": rev, "detector": res["detector"], "kreiss_every": res["kreiss_every"],
            **stats(res["times_us"], res["cpu_us"])}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=3000, help="timed observations per case")
    ap.add_argument("--baseline-rev", default=None, help="git revision to time as the baseline (e.g. ef277c6)")
    ap.add_argument("--json", help="write results here")
    ap.add_argument("--profile", help="write a cProfile (pstats) of the no_forecast case here, and print its top")
    args = ap.parse_args()
    from salsa_ros import load_model
    d = np.load(FIXTURE)
    obs, act = d["obs"], d["act"]
    p = shipped_params()
    model = load_model(REPO / p["model_file"])
    rows = {"shipped": {"detector": p["detector"], "kreiss_every": p["kreiss_every"], "model_id": model.model_id,
                        "forecast": bool(p.get("forecast_plant")),
                        **stats(*time_pipeline(model, p, obs, act, args.n))}}
    nf = {k: v for k, v in p.items() if not k.startswith("forecast_")}
    nf.update(detector="salsa", raise_threshold=0.7148, clear_threshold=0.7148, raise_steps=1, clear_steps=5)
    rows["no_forecast"] = {"detector": "salsa", "kreiss_every": nf["kreiss_every"], "forecast": False,
                           **stats(*time_pipeline(model, nf, obs, act, args.n))}
    if args.profile:
        import cProfile
        import pstats
        prof = cProfile.Profile()
        prof.runcall(time_pipeline, model, nf, obs, act, args.n)
        prof.dump_stats(args.profile)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    k = model.fast
    kt = []
    for i in range(args.n):
        o, a = obs[i % len(obs)][None], act[i % len(obs)][None]
        t0 = time.perf_counter_ns()
        k.evaluate(o, a, True)
        kt.append((time.perf_counter_ns() - t0) / 1e3)
    rows["kernel"] = stats(kt)
    with tempfile.TemporaryDirectory() as td:
        for h in (8, 16):
            m = random_model(h, td)
            ph = dict(nf, detector="rho_persistence", raise_threshold=1.1315, clear_threshold=1.1315,
                      calibration_file="")
            rows[f"h{h}"] = {"detector": "rho_persistence", **stats(*time_pipeline(m, ph, obs, act, args.n))}
    if args.baseline_rev:
        rows["baseline"] = baseline(args.baseline_rev, args.n)
    machine = f"{platform.machine()} {platform.processor() or ''} cpus={os.cpu_count()} numpy {np.__version__}"
    print(f"machine: {machine}")
    print(f"{'case':>11} {'median us':>10} {'mean us':>8} {'p99 us':>8}  notes (cpu: the thread's CPU time)")
    for name, r in rows.items():
        note = ", ".join(f"{k}={r[k]}" for k in ("detector", "kreiss_every", "forecast", "rev") if k in r)
        cpu = (f"  cpu median {r['cpu_median_us']:.1f} mean {r['cpu_mean_us']:.1f} p99 {r['cpu_p99_us']:.1f}"
               if "cpu_median_us" in r else "")
        print(f"{name:>11} {r['median_us']:>10.1f} {r['mean_us']:>8.1f} {r['p99_us']:>8.1f}  {note}{cpu}")
    if "baseline" in rows:
        for case in ("shipped", "no_forecast"):
            print(f"baseline/{case} median: {rows['baseline']['median_us'] / rows[case]['median_us']:.2f}x, "
                  f"p99: {rows['baseline']['p99_us'] / rows[case]['p99_us']:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": " ".join(sys.argv), "machine": machine, "rows": rows},
                                              indent=1))


if __name__ == "__main__":
    main()
