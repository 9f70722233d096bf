# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""Many robots, one monitor process: N robots at 100 Hz each through one multi_monitor node.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST OMP_NUM_THREADS=1 .venv/bin/python bench/bench_many_robots.py \\
        --robots 10 100 --rate 100 --duration 20 --json bench/results/many_robots.json

Processes (loopback, own ROS_DOMAIN_ID): the multi_monitor node (salsa_ros.ros.nodes.multi_monitor_node)
on the shipped Pendulum model for robots r0 .. r{N-1}; --publishers publisher processes (this file with
--publish), each owning a share of the robots and publishing, every 1/rate s on an absolute schedule
kept by timed waits (time.sleep: a busy-waiting publisher would take a core), each of its robots'
tagged observation s_t and then its action a_t (the recorded closed-loop Pendulum run
tests/fixtures/pre_lean_run.npz, each robot at its own offset into it; its 400 steps are one episode,
then the next episode starts). The messages are serialised before the clock starts, so a publisher's
cost is the publish call itself.

Measured per N: observations and actions sent per robot (the publishers' counts), observations
received and evaluated per robot (the monitor's /diagnostics: observations_taken, observations_accepted),
the fleet's kernel passes and rows per pass, the monitor process's CPU share over the publishing window
(utime + stime from /proc) and its RSS at the end; the publishers' CPU too. Then, in this process, the
same fleet without ROS (salsa_ros.runtime.fleet.Fleet, worker off) fed N robots' rounds: the monitor's
own CPU time per observation (median round / N), against a single monitor's MonitorPipeline per robot -- what is
left of the node's
CPU is rclpy and the middleware (taking, deserialising, dispatching, publishing).

Monitor settings: the shipped model with detector salsa at its calibrated threshold (config/early_warning.yaml),
action diagnostics on, no danger forecast and kreiss_every 0 unless given (--monitor-param NAME:=VALUE):
the forecast (about 1 ms per observation) and the Kreiss constant (about 1 ms each) are per robot and
would be 10 s and 0.5 s of CPU per second at 100 robots x 100 Hz by themselves.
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

import numpy as np

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
MODEL = REPO / "salsa_ros" / "models" / "pendulum_h3.npz"
RUN = REPO / "tests" / "fixtures" / "pre_lean_run.npz"
MONITOR = {"detector": "salsa", "raise_threshold": 0.7148, "clear_threshold": 0.7148, "raise_steps": 1,
           "clear_steps": 5, "kreiss_every": 0, "action_diagnostics": True, "qos_reliability": "reliable",
           "qos_depth": 1000, "diagnostics_rate": 2.0}


def _offset(i: int) -> int:
    return (37 * i) % 400


def publish_main(robots: list[str], rate: float, duration: float, go: str, out: str) -> None:
    """One publisher process: its robots' s_t, a_t pairs every 1/rate s from the wall-clock time in ``go`` on.

    It writes ``out + ".ready"`` once every publisher of its robots has matched the monitor's
    subscription; the bench writes ``go`` (the common start time) when every publisher is ready.
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from salsa_ros.ros.nodes import loop_message
    rclpy.init()
    node = rclpy.create_node(f"bench_pub_{robots[0]}")
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {r: (node.create_publisher(Float64MultiArray, f"/{r}/salsa/observation", q),
                node.create_publisher(Float64MultiArray, f"/{r}/salsa/action", q)) for r in robots}
    d = np.load(RUN)
    obs, act = d["obs"], d["act"]
    steps = int(duration * rate) + 1
    msgs = {}
    for r in robots:
        k = _offset(int(r[1:]))
        rows = []
        for t in range(steps):
            j = (k + t) % len(obs)
            tag = ((k + t) // len(obs), j)  # the run is one episode; the next starts at step 0
            rows.append((serialize_message(loop_message(Float64MultiArray, obs[j], tag)),
                         serialize_message(loop_message(Float64MultiArray, act[j], tag))))
        msgs[r] = rows
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not all(p.get_subscription_count() >= 1 for pp in pubs.values()
                                                  for p in pp):
        time.sleep(0.05)
    Path(out + ".ready").write_text("ready")
    while not Path(go).exists():
        time.sleep(0.02)
    start_at = float(Path(go).read_text())
    sent = {r: 0 for r in robots}
    late = 0
    time.sleep(max(0.0, start_at - time.time()))
    period = 1.0 / rate
    t0 = time.monotonic()
    c0 = time.process_time()
    for t in range(steps):
        due = t0 + t * period
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -period:
            late += 1  # this tick is more than a period late: published at once, not skipped (counted)
        for r in robots:
            o, a = pubs[r]
            o.publish(msgs[r][t][0])
            a.publish(msgs[r][t][1])
            sent[r] += 1
    cpu = time.process_time() - c0
    wall = time.monotonic() - t0
    time.sleep(1.0)  # let the reliable writers deliver before the process goes
    Path(out).write_text(json.dumps({"sent": sent, "late_ticks": late, "cpu_s": cpu, "wall_s": wall}))
    node.destroy_node()
    rclpy.try_shutdown()


def _cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _rss_mb(pid: int) -> float:
    kids = [int(x) for x in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()]
    tot = 0.0
    for p in [pid] + kids:
        for line in open(f"/proc/{p}/status"):
            if line.startswith("VmRSS:"):
                tot += float(line.split()[1]) / 1024
    return tot


def run_ros(n: int, rate: float, duration: float, publishers: int, domain: int, params: dict) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    logs = Path(tempfile.mkdtemp(prefix="bench_many_"))
    robots = [f"r{i}" for i in range(n)]
    sets = [x for k, v in {"model_file": str(MODEL), "robots": f"[{', '.join(robots)}]", **params}.items()
            for x in ("-p", f"{k}:={v}")]
    mon = subprocess.Popen([sys.executable, "-m", "salsa_ros.ros.nodes.multi_monitor_node", "--ros-args", *sets],
                           env=env, cwd=REPO, stdout=open(logs / "monitor.log", "w"), stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("bench_many_robots", context=ctx)
    last = {}

    def on_diag(m):
        for s in m.status:
            last[s.name] = {kv.key: kv.value for kv in s.values}
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    procs = []
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and not any(k.endswith("SALSA fleet") for k in last):
            ex.spin_once(timeout_sec=0.1)
            if mon.poll() is not None:
                raise RuntimeError(f"monitor exited: {(logs / 'monitor.log').read_text()[-2000:]}")
        shares = [robots[i::publishers] for i in range(publishers)]
        outs = [logs / f"pub{i}.json" for i in range(publishers)]
        go = logs / "go"
        procs = [subprocess.Popen([sys.executable, __file__, "--publish", ",".join(sh), "--rate", str(rate),
                                   "--duration", str(duration), "--go", str(go), "--out", str(o)],
                                  env=env, cwd=REPO, stdout=open(logs / f"pub{i}.log", "w"), stderr=subprocess.STDOUT)
                 for i, (sh, o) in enumerate(zip(shares, outs)) if sh]
        t_match = time.monotonic()
        end = t_match + 300  # discovery of 2 N writers by 3 N readers takes long on a loaded machine
        while time.monotonic() < end and not all(Path(str(o) + ".ready").exists() for o in outs[:len(procs)]):
            ex.spin_once(timeout_sec=0.05)
        match_s = time.monotonic() - t_match
        start_at = time.time() + 1.0
        go.write_text(repr(start_at))
        while time.time() < start_at:
            ex.spin_once(timeout_sec=0.05)
        c0, w0 = _cpu_s(mon.pid), time.monotonic()
        pub_c0 = [_cpu_s(p.pid) for p in procs]
        while time.monotonic() < w0 + duration:
            ex.spin_once(timeout_sec=0.05)
        c1, w1 = _cpu_s(mon.pid), time.monotonic()
        pub_cpu = sum(_cpu_s(p.pid) - c for p, c in zip(procs, pub_c0) if p.poll() is None)
        rss = _rss_mb(mon.pid)
        end = time.monotonic() + 30 + duration
        while time.monotonic() < end and any(p.poll() is None for p in procs):
            ex.spin_once(timeout_sec=0.05)
        drain = time.monotonic() + 3.0  # the monitor catches up what is queued; then two diagnostics ticks
        while time.monotonic() < drain:
            ex.spin_once(timeout_sec=0.05)
        c2 = _cpu_s(mon.pid)
        sent = {}
        late = 0
        for o in outs:
            if o.exists():
                j = json.loads(o.read_text())
                sent.update(j["sent"])
                late += j["late_ticks"]
        per = {}
        for r in robots:
            d = next((v for k, v in last.items() if k.endswith(f"/{r}: SALSA stability")), {})
            per[r] = {"sent": sent.get(r, 0), "taken": int(d.get("observations_taken", 0)),
                      "evaluated": int(d.get("observations_accepted", 0)),
                      "actions_accepted": int(d.get("actions_accepted", 0)),
                      "compute_us_mean": float(d.get("compute_time_us_mean", "nan"))}
        fleet = next(v for k, v in last.items() if k.endswith("SALSA fleet"))
        res = {"robots": n, "rate_hz": rate, "duration_s": duration, "publishers": len(procs),
               "matching_s": match_s, "monitor_cpu_us_per_message": 1e6 * (c2 - c0) / max(1, sum(
                   p["taken"] + p["actions_accepted"] for p in per.values())),
               "late_ticks": late, "sent": sum(p["sent"] for p in per.values()),
               "taken": sum(p["taken"] for p in per.values()), "evaluated": sum(p["evaluated"] for p in per.values()),
               "actions_accepted": sum(p["actions_accepted"] for p in per.values()),
               "evaluated_share_min": min(p["evaluated"] / max(1, p["sent"]) for p in per.values()),
               "evaluated_share_max": max(p["evaluated"] / max(1, p["sent"]) for p in per.values()),
               "compute_us_mean": float(np.nanmean([p["compute_us_mean"] for p in per.values()])),
               "monitor_cpu_share": (c1 - c0) / (w1 - w0), "monitor_cpu_s_with_drain": c2 - c0,
               "publishers_cpu_share": pub_cpu / (w1 - w0), "monitor_rss_mb": rss,
               "batches": int(fleet["batches"]), "rows": int(fleet["rows"]),
               "rows_per_batch_mean": float(fleet["rows_per_batch_mean"]), "rows_per_batch_max":
               int(fleet["rows_per_batch_max"]), "per_robot": per, "load_avg": os.getloadavg()}
        return res
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        mon.send_signal(2)
        try:
            mon.wait(15)
        except subprocess.TimeoutExpired:
            mon.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def run_inprocess(n: int, rounds: int, params: dict) -> dict:
    """Time the fleet without ROS: N robots' rounds (s_t of each, then a_t of each), µs per observation."""
    from salsa_ros import load_model
    from salsa_ros.runtime.fleet import MIN_BATCH, Fleet
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.pipeline import MonitorPipeline
    from salsa_ros.runtime.risk import RiskConfig
    model = load_model(MODEL)
    d = np.load(RUN)
    obs, act = d["obs"], d["act"]

    def mon():
        return StabilityMonitor(model, RiskConfig(params["raise_threshold"], params["clear_threshold"],
                                                  params["raise_steps"], params["clear_steps"]),
                                kreiss_every=params["kreiss_every"], detector=params["detector"],
                                action_diagnostics=params["action_diagnostics"])
    fleet = Fleet({i: mon() for i in range(n)}, worker=False, min_batch=int(params.get("min_batch", MIN_BATCH)))
    singles = [MonitorPipeline(mon(), worker=False) for _ in range(n)]  # what the single monitor node runs
    t_fleet, t_single = [], []  # CPU seconds per round of N observations
    for t in range(rounds):
        rows = [((_offset(i) + t) % len(obs), ((_offset(i) + t) // len(obs))) for i in range(n)]
        t0 = time.thread_time()  # CPU time: a round of 100 takes tens of ms, and the wall time of that is
        for i, (j, e) in enumerate(rows):  # mostly the queue for a core on a loaded machine
            fleet.observation(i, obs[j], t, (e, j))
        fleet.run()
        t_fleet.append(time.thread_time() - t0)
        for i, (j, e) in enumerate(rows):
            fleet.action(i, act[j], t, (e, j))
        t0 = time.thread_time()
        for i, (j, e) in enumerate(rows):
            singles[i].observation(obs[j], t, (e, j))
        t_single.append(time.thread_time() - t0)
        for i, (j, e) in enumerate(rows):
            singles[i].action(act[j], t, (e, j))
    # the median round: a mean would be the machine's scheduler stalls on a loaded machine
    return {"robots": n, "rounds": rounds, "fleet_us_per_obs": float(np.median(t_fleet)) / n * 1e6,
            "single_us_per_obs": float(np.median(t_single)) / n * 1e6, "shared_passes": fleet.batch.passes,
            "shared_rows": fleet.batch.rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--publish", help=argparse.SUPPRESS)
    ap.add_argument("--go", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 100])
    ap.add_argument("--rate", type=float, default=100.0, help="per robot, Hz")
    ap.add_argument("--duration", type=float, default=20.0, help="publishing window, s")
    ap.add_argument("--publishers", type=int, default=4, help="publisher processes")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("BENCH_DOMAIN_ID", 16)))
    ap.add_argument("--monitor-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="override a monitor setting (repeatable)")
    ap.add_argument("--rounds", type=int, default=300, help="in-process rounds per N")
    ap.add_argument("--no-ros", action="store_true", help="the in-process figures only")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.publish:
        return publish_main(args.publish.split(","), args.rate, args.duration, args.go, args.out)
    import yaml
    params = dict(MONITOR)
    for kv in args.monitor_param:
        k, v = kv.split(":=", 1)
        params[k] = yaml.safe_load(v)  # as ros2 reads a -p value
    machine = f"{platform.machine()} cpus={os.cpu_count()} python {platform.python_version()} numpy {np.__version__}"
    print(f"machine: {machine}; load {os.getloadavg()}")
    res = {"command": " ".join(sys.argv), "machine": machine, "monitor": params, "ros": [], "inprocess": []}
    from tqdm import tqdm
    for n in tqdm(args.robots, desc="robots", disable=not sys.stderr.isatty()):
        ip = run_inprocess(n, args.rounds, params)
        res["inprocess"].append(ip)
        print(f"N={n} in-process: fleet {ip['fleet_us_per_obs']:.1f} us per observation, single monitors "
              f"{ip['single_us_per_obs']:.1f} us")
        if args.no_ros:
            continue
        r = run_ros(n, args.rate, args.duration, min(args.publishers, n), args.domain, params)
        res["ros"].append(r)
        print(f"N={n} x {args.rate:g} Hz for {args.duration:g} s: sent {r['sent']}, taken {r['taken']}, evaluated "
              f"{r['evaluated']} ({100 * r['evaluated_share_min']:.1f}-{100 * r['evaluated_share_max']:.1f}% per "
              f"robot), actions accepted {r['actions_accepted']}; {r['batches']} kernel passes, "
              f"{r['rows_per_batch_mean']:.1f} rows per pass (max {r['rows_per_batch_max']}); monitor CPU "
              f"{100 * r['monitor_cpu_share']:.0f}% of a core, RSS {r['monitor_rss_mb']:.0f} MB; publishers CPU "
              f"{100 * r['publishers_cpu_share']:.0f}%, {r['late_ticks']} late ticks; compute "
              f"{r['compute_us_mean']:.1f} us per observation; monitor CPU per message taken "
              f"{r['monitor_cpu_us_per_message']:.0f} us; matching took {r['matching_s']:.1f} s; load {r['load_avg']}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
