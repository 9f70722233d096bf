# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""End-to-end latency and 1 kHz throughput of the monitor node over DDS, against a raw rclpy echo.

Processes (all on loopback, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, own ROS_DOMAIN_ID):

* the monitor node (salsa_ros.ros.nodes.monitor_node) on a model file;
* a raw rclpy echo node (this file with --echo): subscribes Float64MultiArray,
  republishes one Float64, nothing else;
* this process: publishes an observation and waits for the reply (ping-pong),
  alternating between echo and monitor in the same run, then publishes at
  1 kHz for --duration s and counts replies.

Latency = publish -> receipt of /salsa/spectral_radius (or the echo's Float64),
measured in this process. Overhead = monitor median - echo median.

    .venv/bin/python bench/bench_ros_latency.py                # both executors
    .venv/bin/python bench/bench_ros_latency.py --executor events --duration 60
    .venv/bin/python bench/bench_ros_latency.py --executor single --baseline-rev 8e3358d   # old code, same run

    .venv/bin/python bench/bench_ros_latency.py --executor single --baseline-rev 8e3358d \
        --monitor-param detector:=salsa --monitor-param raise_threshold:=0.7148 \
        --monitor-param clear_threshold:=0.7148 --monitor-param "forecast_plant:=''"   # this tree without the forecast

--monitor-param NAME:=VALUE (repeatable) overrides a setting of this tree's monitor (not the baseline's).
--baseline-rev REV runs the monitor of that git revision (a temporary worktree, its own shipped
configuration) first, then this tree's, against the same echo and client, and prints the ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "salsa_ros" / "models" / "pendulum_h3.npz"


def echo_main(executor: str) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64, Float64MultiArray
    rclpy.init()
    node = rclpy.create_node("raw_echo")
    # as deep as the monitor's queues: a shallow reader here would drop rho messages the monitor did send
    q = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64, "/bench/echo_out", q)
    out = Float64()

    def cb(msg):
        out.data = float(msg.data[0])
        pub.publish(out)
    node.create_subscription(Float64MultiArray, "/bench/echo_in", cb, q)
    if executor == "events":
        from rclpy.experimental import EventsExecutor
        ex = EventsExecutor()
    else:
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("echo ready", flush=True)
    try:
        while rclpy.ok():  # as the monitor does: EventsExecutor.spin() ignores SIGINT here
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def bench_model(path: Path) -> tuple[Path, str]:
    if SHIPPED.exists():
        return SHIPPED, "shipped salsa_ros/models/pendulum_h3.npz"
    import torch

    from salsa_ros import save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet, paper_architecture
    torch.manual_seed(0)
    arch = paper_architecture("Pendulum-v1")
    net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, latent_dim=3, action_low=[-2.0], action_high=[2.0],
                               encoder_hidden=arch["encoder"], decoder_hidden=arch["decoder"],
                               dynamics_hidden=arch["actor"]))
    save_model(path, net, "Pendulum-v1", provenance={"command": "bench/bench_ros_latency.py (untrained)"})
    return path, "untrained model with the paper's Pendulum architecture (shipped model not present)"


def process_memory(pid: int) -> dict:
    """Return RSS and PSS, in MB, of a process and its children (the monitor and its Kreiss worker).

    PSS splits shared library pages between the processes that map them. Also returned: whether any of
    them maps torch.
    """
    def one(p):
        rss = pss = 0.0
        for line in open(f"/proc/{p}/smaps_rollup"):
            if line.startswith("Rss:"):
                rss = float(line.split()[1]) / 1024
            elif line.startswith("Pss:"):
                pss = float(line.split()[1]) / 1024
        torch = any("torch" in line for line in open(f"/proc/{p}/maps"))
        return rss, pss, torch
    kids = [int(x) for x in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()]
    rows = {p: one(p) for p in [pid] + kids}
    return {"processes": len(rows), "rss_mb": sum(r[0] for r in rows.values()),
            "pss_mb": sum(r[1] for r in rows.values()), "per_process_rss_mb": [r[0] for r in rows.values()],
            "torch_mapped": any(r[2] for r in rows.values())}


def stats(x_us) -> dict:
    x = np.asarray(x_us)
    return {"n": int(x.size), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "p99": float(np.percentile(x, 99)), "max": float(x.max())}


QOS_DEPTH = 100  # set from --qos-depth
MONITOR_PARAMS: list = []  # set from --monitor-param


def run(executor: str, n_ping: int, duration: float, rate: float, model: Path, domain: int,
        kreiss_executor: str | None = None, tree: Path = REPO) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64, Float64MultiArray

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               OMP_NUM_THREADS="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    logs = tempfile.mkdtemp(prefix="bench_ros_")
    # The shipped configuration (config/pendulum.yaml: detector, action diagnostics, kreiss_every, ...),
    # with the model, executor and queue depth of this run.
    t_spawn = time.perf_counter()
    mon = subprocess.Popen([sys.executable, "-m", "salsa_ros.ros.nodes.monitor_node", "--ros-args",
                            "--params-file", str(tree / "config" / "pendulum.yaml"),
                            "-p", f"model_file:={model}", "-p", f"executor:={executor}",
                            "-p", f"qos_depth:={QOS_DEPTH}"]
                           + (["-p", f"kreiss_executor:={kreiss_executor}"] if kreiss_executor else [])
                           + ([x for kv in MONITOR_PARAMS for x in ("-p", kv)] if tree == REPO else []),
                           env=dict(env, PYTHONPATH=str(tree)), cwd=tree,
                           stdout=open(f"{logs}/monitor.log", "w"), stderr=subprocess.STDOUT)
    echo = subprocess.Popen([sys.executable, __file__, "--echo", "--executor", executor], env=env,
                            stdout=open(f"{logs}/echo.log", "w"), stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("bench_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    # as deep as the monitor's queues: a shallow reader here would drop rho messages the monitor did send
    q = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {"monitor": node.create_publisher(Float64MultiArray, "/salsa/observation", q),
            "echo": node.create_publisher(Float64MultiArray, "/bench/echo_in", q)}
    got = {"monitor": [], "echo": []}
    node.create_subscription(Float64, "/salsa/spectral_radius",
                             lambda m: got["monitor"].append(time.perf_counter()), q)
    node.create_subscription(Float64, "/bench/echo_out", lambda m: got["echo"].append(time.perf_counter()), q)
    from salsa_msgs.msg import StabilityReport
    reports = []
    node.create_subscription(StabilityReport, "/salsa/report", lambda m: reports.append(time.perf_counter()),
                             QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE))
    diag = []  # the monitor's /diagnostics counters: where drops happen (monitor input vs this client)

    def on_diag(m):
        for st in m.status:
            vals = {kv.key: kv.value for kv in st.values}
            if "observations_received" in vals:
                diag.append(vals)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=10))
    try:
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and not all(p.get_subscription_count() for p in pubs.values()):
            ex.spin_once(timeout_sec=0.05)
        assert all(p.get_subscription_count() for p in pubs.values()), "nodes did not come up"
        rng = np.random.default_rng(0)
        obs = [Float64MultiArray(data=list(map(float, [np.cos(t), np.sin(t), w])))
               for t, w in zip(rng.uniform(-np.pi, np.pi, 256), rng.uniform(-8, 8, 256))]
        while not reports:  # start -> first report (process start, imports, model load, DDS discovery)
            pubs["monitor"].publish(obs[0])
            ex.spin_once(timeout_sec=0.005)
        first_report_s = reports[0] - t_spawn

        def ping(target: str, msg) -> float:
            n = len(got[target])
            t0 = time.perf_counter()
            pubs[target].publish(msg)
            deadline = t0 + 1.0
            while len(got[target]) == n and time.perf_counter() < deadline:
                ex.spin_once(timeout_sec=0.001)
            return (got[target][-1] - t0) * 1e6 if len(got[target]) > n else float("nan")

        for i in range(200):  # warm-up
            ping("echo", obs[i % 256])
            ping("monitor", obs[i % 256])
        lat = {"echo": [], "monitor": []}
        for i in range(n_ping):
            for target in (("echo", "monitor") if i % 2 else ("monitor", "echo")):
                lat[target].append(ping(target, obs[i % 256]))
        lost = {k: int(np.isnan(v).sum()) for k, v in lat.items()}
        res = {k: stats(np.asarray(v)[~np.isnan(v)]) for k, v in lat.items()}
        res["start_to_first_report_s"] = first_report_s
        res["memory"] = process_memory(mon.pid)
        res["overhead_median_us"] = res["monitor"]["median"] - res["echo"]["median"]
        res["ping_lost"] = lost

        # throughput: `rate` Hz for `duration` s to the monitor
        ex.spin_once(timeout_sec=0.2)
        n_diag = len(diag)
        while len(diag) == n_diag:  # a fresh counter reading before the throughput phase
            ex.spin_once(timeout_sec=0.05)
        seen0 = int(diag[-1]["observations_received"])
        n0 = len(got["monitor"])
        r0 = len(reports)
        period = 1.0 / rate
        sent = 0
        t_start = time.perf_counter()
        nxt = t_start
        stop = t_start + duration
        while True:
            now = time.perf_counter()
            if now >= stop:
                break
            if now >= nxt:
                pubs["monitor"].publish(obs[sent % 256])
                sent += 1
                nxt += period
                if nxt < now - 0.05:  # fell far behind: do not burst to catch up
                    nxt = now
            else:
                ex.spin_once(timeout_sec=max(0.0, min(nxt - now, 0.001)))
        t_sent = time.perf_counter() - t_start
        drain = time.perf_counter() + 2.0
        while time.perf_counter() < drain and (len(got["monitor"]) - n0 < sent or len(reports) - r0 < sent):
            ex.spin_once(timeout_sec=0.01)
        recv = len(got["monitor"]) - n0
        recv_reports = len(reports) - r0
        n_diag = len(diag)
        wait_diag = time.perf_counter() + 3.0
        while len(diag) == n_diag and time.perf_counter() < wait_diag:
            ex.spin_once(timeout_sec=0.05)
        seen = int(diag[-1]["observations_received"]) - seen0 if len(diag) > n_diag else -1
        res["throughput"] = {"rate_hz": rate, "duration_s": duration, "sent": sent,
                             "achieved_send_rate_hz": sent / t_sent, "received": recv, "dropped": sent - recv,
                             "reports_received": recv_reports, "reports_dropped": sent - recv_reports,
                             "monitor_evaluated": seen,
                             "monitor_compute_us_mean": float(diag[-1]["compute_time_us_mean"]) if diag else -1.0}
        res["memory_after_throughput"] = process_memory(mon.pid)
        res["kernel_backend"] = diag[-1].get("kernel_backend", "numpy (before the compiled step)") if diag else ""
        res["kreiss_executor_in_use"] = diag[-1].get("kreiss_executor", "") if diag else ""
        return res
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for p in (mon, echo):
            p.send_signal(2)
        for p in (mon, echo):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--executor", choices=["single", "events", "both"], default="both")
    ap.add_argument("--pings", type=int, default=2000, help="ping-pong round trips per target")
    ap.add_argument("--duration", type=float, default=60.0, help="throughput phase, s")
    ap.add_argument("--rate", type=float, default=1000.0, help="throughput phase rate, Hz")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("BENCH_DOMAIN_ID", 18)))
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--qos-depth", type=int, default=100,
                    help="the monitor's subscription depth (its default is 100; earlier runs used 10)")
    ap.add_argument("--kreiss-executor", choices=["auto", "thread", "process"], default=None,
                    help="override the monitor's kreiss_executor (default: the node's, as shipped)")
    ap.add_argument("--monitor-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="override a setting of this tree's monitor (repeatable)")
    ap.add_argument("--baseline-rev", default=None,
                    help="also run the monitor of this git revision (temporary worktree), first, in the same run")
    a = ap.parse_args()
    global QOS_DEPTH
    QOS_DEPTH = a.qos_depth
    MONITOR_PARAMS[:] = a.monitor_param
    if a.echo:
        return echo_main(a.executor)
    tmp = Path(tempfile.mkdtemp(prefix="bench_model_"))
    model, what = bench_model(tmp / "bench.npz")
    print(f"model: {what}\nmachine: {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    out = {}
    trees = [("", REPO)]
    base_tmp = None
    if a.baseline_rev:
        base_tmp = Path(tempfile.mkdtemp(prefix="bench_base_")) / "tree"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(base_tmp), a.baseline_rev],
                       check=True)
        trees.insert(0, (f"baseline {a.baseline_rev} ", base_tmp))
    try:
        runs = [(ex, label, tree) for ex in (["single", "events"] if a.executor == "both" else [a.executor])
                for label, tree in trees]
        for ex, label, tree in runs:
            r = run(ex, a.pings, a.duration, a.rate, model, a.domain, a.kreiss_executor, tree)
            r["kreiss_executor"] = a.kreiss_executor or "node default"
            r["tree"] = a.baseline_rev if label else "this tree"
            out[label.replace(" ", "_") + ex] = r
            _print(label + ex, a, r)
    finally:
        if base_tmp is not None:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base_tmp)], check=False)
    for ex in (["single", "events"] if a.executor == "both" else [a.executor]):
        b = out.get(f"baseline_{a.baseline_rev}_{ex}")
        if b:
            r = out[ex]
            rss, rss_b = r["memory_after_throughput"]["rss_mb"], b["memory_after_throughput"]["rss_mb"]
            print(f"\n{ex}: overhead over the echo {r['overhead_median_us']:.0f} us against "
                  f"{b['overhead_median_us']:.0f} us ({a.baseline_rev}); RSS {rss:.0f} MB against {rss_b:.0f} MB")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2))


def _print(ex: str, a, r: dict) -> None:
    """Print one run's figures."""
    print(f"\nexecutor {ex} (monitor and echo); latency publish -> reply, us, {a.pings} round trips each")
    print(f"  {'':8s} {'median':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}")
    for k in ("echo", "monitor"):
        s = r[k]
        print(f"  {k:8s} {s['median']:8.0f} {s['p90']:8.0f} {s['p99']:8.0f} {s['max']:8.0f}")
    print(f"  median overhead monitor - echo: {r['overhead_median_us']:.0f} us; lost pings {r['ping_lost']}")
    t = r["throughput"]
    print(f"  throughput: {t['sent']} sent at {t['achieved_send_rate_hz']:.0f} Hz for {t['duration_s']:.0f} s, "
          f"{t['received']} rho received, {t['dropped']} dropped; {t['reports_received']} reports received, "
          f"{t['reports_dropped']} dropped")
    mem = r["memory"]
    print(f"  monitor processes: {mem['processes']}, RSS {mem['rss_mb']:.0f} MB in all "
          f"({', '.join(f'{x:.0f}' for x in mem['per_process_rss_mb'])}), PSS {mem['pss_mb']:.0f} MB, "
          f"torch mapped: {mem['torch_mapped']}; start to first report {r['start_to_first_report_s']:.2f} s")
    print(f"  (the monitor saw {t['monitor_evaluated']} of them: {t['sent'] - t['monitor_evaluated']} lost on the "
          f"way in, {t['monitor_evaluated'] - t['received']} on the way back; core compute "
          f"{t['monitor_compute_us_mean']:.0f} us mean)")
    m2 = r["memory_after_throughput"]
    print(f"  after the throughput phase: {m2['processes']} process(es), RSS {m2['rss_mb']:.0f} MB "
          f"({', '.join(f'{x:.0f}' for x in m2['per_process_rss_mb'])}); kernel {r['kernel_backend']}, "
          f"Kreiss executor {r['kreiss_executor_in_use'] or 'process (before auto)'}")


if __name__ == "__main__":
    main()
