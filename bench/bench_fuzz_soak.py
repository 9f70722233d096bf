# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Fuzz and soak benchmark of the shipped monitor node (config/pendulum.yaml, pendulum_h3.npz) as a process.

fuzz: N messages per input topic (observation, action, episode), each either valid or bad of a
known kind (wrong length, empty, NaN, Inf, too large, unknown event value, episode out of bounds),
published reliable and paced so that none is dropped. Pass: the monitor is alive at the end, its
rejection count equals the number of bad messages sent, and accepted + rejected = sent.

soak: tagged observation + action pairs at --rate Hz for --duration s. Reported: RSS of the monitor
and its Kreiss worker after a warm-up and at the end, and whether every observation was evaluated
(observations_accepted = sent, observations_missed = 0); then the time SIGINT takes to exit.

    .venv/bin/python bench/bench_fuzz_soak.py fuzz --n 10000
    .venv/bin/python bench/bench_fuzz_soak.py soak --rate 1000 --duration 600
    .venv/bin/python bench/bench_fuzz_soak.py soak --rate 20 --duration 600
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
PARAMS = str(REPO / "config" / "pendulum.yaml")


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _tree(pid: int) -> list[int]:
    out = [pid]
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            for c in f.read().split():
                out += _tree(int(c))
    return out


_STARTED: list = []  # monitor processes, killed on the way out whatever happens (an orphan would keep its domain)


def _start(domain: int, *params: str, log: Path):
    from ros_utils import child_env
    cmd = [sys.executable, "-m", "salsa_ros.ros.nodes.monitor_node", "--ros-args", "--params-file", PARAMS,
           "-p", "diagnostics_rate:=2.0", *sum((["-p", p] for p in params), [])]
    fh = open(log, "wb")
    p = subprocess.Popen(cmd, env=child_env(domain), cwd=REPO, stdout=fh, stderr=subprocess.STDOUT,
                         start_new_session=True)
    _STARTED.append(p)
    end = time.monotonic() + 60
    while time.monotonic() < end and b"monitoring model" not in log.read_bytes():
        time.sleep(0.1)
    return p


def _harness(domain):
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_utils import Harness
    from salsa_msgs.msg import EpisodeEvent
    from std_msgs.msg import Float64MultiArray
    h = Harness(domain, "bench_fuzz_soak")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    pubs = {"observation": h.publisher(Float64MultiArray, "/salsa/observation", 1000),
            "action": h.publisher(Float64MultiArray, "/salsa/action", 1000),
            "episode": h.publisher(EpisodeEvent, "/salsa/episode", 1000)}
    for p in pubs.values():
        assert h.wait_for_subscribers(p, 1, 30), "monitor not matched"
    h.spin_for(1.0)
    return h, diag, pubs


def _values(diag) -> dict:
    return {kv.key: kv.value for kv in diag[-1].status[0].values} if diag else {}


def _settle(h, diag, key: str, want: int, timeout: float = 60.0) -> dict:
    h.spin_until(lambda: _values(diag).get(key) == str(want), timeout)
    return _values(diag)


# --- fuzz ---------------------------------------------------------------------------------------------------
BAD_VECTOR = ("wrong_length", "empty", "nan", "inf", "too_large")


def _fuzz_vector(rng, n: int, kind: str) -> list:
    if kind == "valid":
        return list(rng.uniform(-1, 1, n))
    if kind == "wrong_length":
        m = int(rng.choice([k for k in range(1, 60) if k != n]))
        return list(rng.uniform(-1e3, 1e3, m))
    if kind == "empty":
        return []
    v = rng.uniform(-1, 1, n)
    if kind == "nan":
        v[rng.integers(n)] = np.nan
    elif kind == "inf":
        v[rng.integers(n)] = rng.choice([np.inf, -np.inf])
    elif kind == "too_large":
        v = rng.uniform(-1, 1, int(rng.integers(4097, 200_000)))
    return list(v)


def fuzz(n: int, seed: int, domain: int, out: Path) -> dict:
    from salsa_msgs.msg import EpisodeEvent
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    rng = np.random.default_rng(seed)
    mon = _start(domain, log=out / "fuzz_monitor.log")
    h, diag, pubs = _harness(domain)
    sent = {"observation": [0, 0], "action": [0, 0], "episode": [0, 0]}  # [valid, bad]
    pubs["observation"].publish(fill_array(Float64MultiArray(), [1.0, 0.0, 0.0]))  # so actions are not "early"
    sent["observation"][0] += 1
    h.spin_for(0.5)
    dims = {"observation": 3, "action": 1}
    episode = 0
    t0 = time.monotonic()
    order = [t for t in ("observation", "action", "episode") for _ in range(n)]
    rng.shuffle(order)
    for i, topic in enumerate(order):
        bad = rng.random() < 0.5
        if topic == "episode":
            e = EpisodeEvent()
            if bad:
                if rng.random() < 0.5:
                    e.event, e.episode = int(rng.integers(3, 256)), episode
                else:
                    e.event, e.episode = 0, int(rng.integers(2 ** 53, 2 ** 64 - 1, dtype=np.uint64))
            else:
                episode += 1
                e.event, e.episode = int(rng.integers(0, 3)), episode
            e.step = 0
            pubs["episode"].publish(e)
        else:
            kind = str(rng.choice(BAD_VECTOR)) if bad else "valid"
            pubs[topic].publish(fill_array(Float64MultiArray(), _fuzz_vector(rng, dims[topic], kind)))
        sent[topic][int(bad)] += 1
        if i % 2 == 0:  # pace: the reliable queues never overflow
            h.spin_for(0.004)
    send_s = time.monotonic() - t0
    n_bad = sum(v[1] for v in sent.values())
    vals = _settle(h, diag, "bad_input_count", n_bad)
    alive = mon.poll() is None
    mon.send_signal(signal.SIGINT)
    code = mon.wait(30)
    h.close()
    acc = {t: int(vals.get(f"{t}s_accepted", -1)) for t in ("observation", "action")}
    received = {t: int(vals.get(f"{t}s_received", -1)) for t in ("observation", "action")}
    received["episode"] = int(vals.get("episode_events_received", -1))
    rejected = {t: sum(int(v) for k, v in vals.items() if k.startswith(f"rejected_{t}_")) for t in sent}
    res = {"kind": "fuzz", "n_per_topic": n, "seed": seed, "sent": sent, "bad_sent": n_bad,
           "bad_input_count": int(vals.get("bad_input_count", -1)), "received": received, "rejected": rejected,
           "accepted": acc, "input_messages_lost": int(vals.get("input_messages_lost", -1)), "alive_at_end": alive,
           "exit_code": code, "send_s": round(send_s, 1),
           "pass": alive and code == 0 and int(vals.get("bad_input_count", -1)) == n_bad
           and all(acc[t] + rejected[t] == sum(sent[t]) for t in acc)}
    return res


# --- soak ---------------------------------------------------------------------------------------------------
def soak(rate: float, duration: float, warmup: float, domain: int, out: Path) -> dict:
    from salsa_ros.runtime.monitor_core import make_tag
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    mon = _start(domain, log=out / f"soak_{rate:g}hz_monitor.log")
    h, diag, pubs = _harness(domain)
    rng = np.random.default_rng(0)
    obs_msg, act_msg = Float64MultiArray(), Float64MultiArray()
    t0 = time.monotonic()
    step, episode, rss0, samples = 0, 0, None, []
    next_sample = t0 + warmup
    while True:
        now = time.monotonic()
        if now - t0 >= duration:
            break
        tag = make_tag(episode, step)
        th = rng.uniform(-np.pi, np.pi)
        pubs["observation"].publish(fill_array(obs_msg, [np.cos(th), np.sin(th), rng.uniform(-8, 8)], tag))
        pubs["action"].publish(fill_array(act_msg, [rng.uniform(-2, 2)], tag))
        step += 1
        if step == 200:  # the episode ends as the sim's do: TRUNCATED with its step count
            from salsa_msgs.msg import EpisodeEvent
            pubs["episode"].publish(EpisodeEvent(event=EpisodeEvent.TRUNCATED, episode=episode, step=200))
            step, episode = 0, episode + 1
        if now >= next_sample:
            rss = sum(_rss_mb(p) for p in _tree(mon.pid))
            rss0 = rss if rss0 is None else rss0
            samples.append((round(now - t0, 1), round(rss, 1)))
            next_sample += 30.0
        nxt = t0 + (episode * 200 + step) / rate
        while time.monotonic() < nxt:  # spin (diagnostics come in) without a busy loop at low rates
            h.executor.spin_once(timeout_sec=max(0.0, min(0.002, nxt - time.monotonic() - 0.0005)))
    sent = episode * 200 + step
    h.spin_until(lambda: int(_values(diag).get("observations_accepted", 0)) + int(
        _values(diag).get("observations_missed", 0)) >= sent, 30)
    vals = _values(diag)
    rss1 = sum(_rss_mb(p) for p in _tree(mon.pid))
    t1 = time.monotonic()
    mon.send_signal(signal.SIGINT)
    code = mon.wait(30)
    exit_s = time.monotonic() - t1
    h.close()
    acc = int(vals.get("observations_accepted", -1))
    missed = int(vals.get("observations_missed", -1))
    return {"kind": "soak", "rate_hz": rate, "duration_s": duration, "sent": sent, "accepted": acc,
            "missed": int(vals.get("observations_missed", -1)), "bad_input_count": int(vals.get("bad_input_count", -1)),
            "rss_after_warmup_mb": rss0, "rss_end_mb": round(rss1, 1), "rss_growth_mb": round(rss1 - rss0, 1),
            "rss_samples": samples, "sigint_exit_code": code, "sigint_exit_s": round(exit_s, 2),
            "accounted": acc + missed, "pass": acc + missed == sent and rss1 - rss0 < 5.0 and code == 0}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    f = sub.add_parser("fuzz")
    f.add_argument("--n", type=int, default=10_000, help="messages per topic")
    f.add_argument("--seed", type=int, default=0)
    s = sub.add_parser("soak")
    s.add_argument("--rate", type=float, default=1000.0)
    s.add_argument("--duration", type=float, default=600.0)
    s.add_argument("--warmup", type=float, default=30.0)
    for q in (f, s):
        q.add_argument("--out", default="bench/results", help="JSON result and logs go here")
    a = p.parse_args(argv)

    def _terminate(signum, frame):  # SIGTERM: unwind, so the finally blocks stop the monitor process
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, _terminate)
    from ros_utils import DomainLease
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lease = DomainLease()
    try:
        if a.what == "fuzz":
            res = fuzz(a.n, a.seed, lease.domain_id, out)
            name = "fuzz.json"
        else:
            res = soak(a.rate, a.duration, a.warmup, lease.domain_id, out)
            name = f"soak_{a.rate:g}hz.json"
    finally:
        for proc in _STARTED:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        lease.release()
    res.update(command="bench/bench_fuzz_soak.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               date=time.strftime("%Y-%m-%dT%H:%M:%S%z"), machine=f"{os.cpu_count()} cores")
    (out / name).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "rss_samples"}, indent=1))
    return 0 if res["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
