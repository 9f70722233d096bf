# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""RSS and process count of the monitor node with the shipped configuration, variants in one run.

Each variant starts the monitor node (config/pendulum.yaml: detector salsa, kreiss_every 20, action
diagnostics), feeds it tagged observation + action pairs at --rate Hz (20: Pendulum's rate) for
--duration s, paced by timed waits, then reads the RSS of the node and of its children
(/proc/<pid>/status VmRSS, summed) and its diagnostics (kernel, Kreiss executor, Kreiss constants computed).

Variants: ``baseline`` (the monitor of --baseline-rev, a temporary git worktree with its own shipped
configuration), ``shipped`` (this tree as configured), ``process`` (kreiss_executor:=process),
``scipy-lapack`` (SALSA_ROS_LAPACK=scipy: the Kreiss LAPACK through scipy.linalg, as before),
``numpy-kernel`` (SALSA_ROS_KERNEL=numpy: without the compiled step).

    .venv/bin/python bench/bench_monitor_footprint.py --baseline-rev 8e3358d --json bench/results/footprint.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

from bench_fuzz_soak import _rss_mb, _tree  # noqa: E402

VARIANTS = {"shipped": ({}, []), "process": ({}, ["kreiss_executor:=process"]),
            "scipy-lapack": ({"SALSA_ROS_LAPACK": "scipy"}, []), "numpy-kernel": ({"SALSA_ROS_KERNEL": "numpy"}, [])}


def run_variant(tree: Path, env_extra: dict, params: list, domain: int, rate: float, duration: float, log: Path):
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_utils import Harness, child_env
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros.ros.nodes import fill_array
    from salsa_ros.runtime.monitor_core import make_tag
    env = dict(child_env(domain), PYTHONPATH=str(tree), **env_extra)
    cmd = [sys.executable, "-m", "salsa_ros.ros.nodes.monitor_node", "--ros-args", "--params-file",
           str(tree / "config" / "pendulum.yaml"), "-p", "diagnostics_rate:=2.0",
           *sum((["-p", p] for p in params), [])]
    t_spawn = time.monotonic()
    with open(log, "wb") as fh:
        mon = subprocess.Popen(cmd, env=env, cwd=tree, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    h = Harness(domain, "bench_footprint")
    try:
        reports = h.collect(StabilityReport, "/salsa/report")
        diag = h.collect(DiagnosticArray, "/diagnostics")
        import yaml
        cfg = yaml.safe_load((tree / "config" / "pendulum.yaml").read_text())
        mp = next(v for k, v in cfg.items() if k.split("/")[-1] == "monitor")["ros__parameters"]
        obs_pub = h.publisher(Float64MultiArray, "/" + mp.get("observation_topic", "salsa/observation"), 1000)
        act_pub = h.publisher(Float64MultiArray, "/" + mp.get("action_topic", "salsa/action"), 1000)
        assert h.wait_for_subscribers(obs_pub, 1, 90) and h.wait_for_subscribers(act_pub, 1, 30), log.read_text()
        rng = np.random.default_rng(0)
        t0, sent, first = time.monotonic(), 0, None
        while time.monotonic() - t0 < duration:
            tag = make_tag(0, sent)
            th = rng.uniform(-np.pi, np.pi)
            obs_pub.publish(fill_array(Float64MultiArray(), [np.cos(th), np.sin(th), rng.uniform(-8, 8)], tag))
            act_pub.publish(fill_array(Float64MultiArray(), [rng.uniform(-2, 2)], tag))
            sent += 1
            nxt = t0 + sent / rate
            while time.monotonic() < nxt:  # a timed wait that keeps spinning (reports, diagnostics come in)
                h.executor.spin_once(timeout_sec=max(0.0, min(0.005, nxt - time.monotonic())))
            if first is None and reports:
                first = time.monotonic() - t_spawn
        h.spin_until(lambda: len(reports) >= sent, 10)
        n = len(diag)
        h.spin_until(lambda: len(diag) > n, 5)
        vals = {kv.key: kv.value for kv in diag[-1].status[0].values} if diag else {}
        pids = _tree(mon.pid)
        rss = [round(_rss_mb(p), 1) for p in pids]
        return {"processes": len(pids), "rss_mb": round(sum(rss), 1), "per_process_rss_mb": rss, "sent": sent,
                "reports": len(reports), "kreiss_computed": int(vals.get("kreiss_computed", -1)),
                "kernel_backend": vals.get("kernel_backend", "numpy (before the compiled step)"),
                "kreiss_executor": vals.get("kreiss_executor", "process (before auto)"),
                "start_to_first_report_s": round(first, 2) if first else None}
    finally:
        h.close()
        os.killpg(mon.pid, signal.SIGINT)
        try:
            mon.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(mon.pid, signal.SIGKILL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--baseline-rev", default=None)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of " + ", ".join(VARIANTS))
    ap.add_argument("--domain", type=int, default=int(os.environ.get("BENCH_DOMAIN_ID", 17)))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    logs = Path(tempfile.mkdtemp(prefix="bench_footprint_"))
    rows, base = {}, None
    try:
        if a.baseline_rev:
            base = logs / "baseline_tree"
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(base), a.baseline_rev],
                           check=True)
            rows["baseline"] = run_variant(base, {}, [], a.domain, a.rate, a.duration, logs / "baseline.log")
        for name in a.variants.split(","):
            env_extra, params = VARIANTS[name]
            rows[name] = run_variant(REPO, env_extra, params, a.domain, a.rate, a.duration, logs / f"{name}.log")
    finally:
        if base is not None:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)], check=False)
    machine = f"{platform.machine()} cpus={os.cpu_count()} load {os.getloadavg()[0]:.1f}"
    print(f"machine: {machine}; {a.rate:g} Hz for {a.duration:g} s per variant; logs {logs}")
    print(f"{'variant':>13} {'procs':>5} {'RSS MB':>7}  per process   kernel  kreiss executor  kreiss  first report")
    for name, r in rows.items():
        print(f"{name:>13} {r['processes']:>5} {r['rss_mb']:>7.1f}  {str(r['per_process_rss_mb']):13s} "
              f"{r['kernel_backend']:>6}  {r['kreiss_executor']:>15}  {r['kreiss_computed']:>6}  "
              f"{r['start_to_first_report_s']} s")
    if a.json:
        a.json.write_text(json.dumps({"command": " ".join(sys.argv), "machine": machine, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
