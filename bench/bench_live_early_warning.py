# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The early-warning benchmark's test episodes through the real monitor node: live against offline.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_live_early_warning.py \
        [--scenarios pendulum_nominal,pendulum_control_loss,pendulum_impulse] [--episodes 50]
        [--mode lockstep|realtime] [--rate 200] [--hog 0] [--json out.json]

The episodes are the benchmark's own test episodes (same seeds as `salsa-benchmark early-warning`,
simulated by salsa_ros.tools.ew_scenarios with the shipped model); this process plays the plant and the
controller: it publishes each tagged observation and, 1 ms later in realtime mode or after the report
in lockstep mode, the executed action. The monitor runs as a separate process with
config/pendulum.yaml. Its reports carry (episode, step), so every live risk score is matched to the
offline score of the same step (`detectors.detector_from_params(...).score_batch`) and the event
metrics (salsa_ros.tools.ew_metrics.events) are computed from both with the calibrated threshold.
``--hog N`` runs N busy-loop processes beside it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def offline(model, ep, det):
    from salsa_ros.runtime import detectors as D
    fx = D.FeatureExtractor(model, env="pendulum", kreiss_every=0)
    return det.score_batch(fx.batch(ep.obs, ep.prev_action))


def metrics(scores, ep, thr, ref_ws=None):
    from salsa_ros.tools import ew_metrics as M
    ev = M.events(scores, thr, ep.window_start, ep.window_end, ep.t_onset, ep.t_fail)
    out = {"events": int(ev.failed.sum()),
           "recall": float(ev.detected[ev.failed].mean()) if ev.failed.any() else None,
           "lead_median_steps": float(np.nanmedian(ev.lead_steps)) if np.isfinite(ev.lead_steps).any() else None}
    mx = M.episode_max(scores, ep.window_start if ref_ws is None else ref_ws, ep.window_end)
    ok = np.isfinite(mx)
    out["episodes_alarmed"] = float((mx[ok] > thr).mean()) if ok.any() else None
    return out


def alarm_onsets(flags: np.ndarray, window_start: np.ndarray) -> int:
    """Count rising edges of the risk flag inside the scored window of each episode.

    A flag up at the window's first step counts as one onset.
    """
    n = 0
    for f, ws in zip(flags, window_start):
        if ws < 0:
            continue
        f = np.nan_to_num(f[ws:], nan=0.0) > 0.5
        n += int(f[0]) + int(np.sum(f[1:] & ~f[:-1]))
    return n


def rate_per_hour(k: int, hours: float) -> dict:
    """Alarm onsets per hour of operation with the exact (Garwood) 95% Poisson interval."""
    from scipy.stats import chi2
    lo = 0.0 if k == 0 else chi2.ppf(0.025, 2 * k) / 2
    hi = chi2.ppf(0.975, 2 * k + 2) / 2
    return {"onsets": k, "hours": round(hours, 4), "per_hour": k / hours if hours else None,
            "ci95": [lo / hours, hi / hours] if hours else None}


def offline_flags(scores: np.ndarray, params: dict) -> np.ndarray:
    """Run the shipped risk flag (raise/clear thresholds and steps of config/pendulum.yaml) over offline scores."""
    from salsa_ros.runtime.risk import RiskConfig, RiskFlag
    cfg = RiskConfig(float(params["raise_threshold"]), float(params["clear_threshold"]),
                     int(params["raise_steps"]), int(params["clear_steps"]))
    out = np.zeros(scores.shape)
    for i, row in enumerate(scores):
        flag = RiskFlag(cfg)
        for t, s in enumerate(row):
            if np.isfinite(s):
                flag.update(float(s))
            out[i, t] = float(flag.at_risk)
    return out


def run(args) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from salsa_ros.runtime import detectors as D
    from salsa_ros.tools import ew_scenarios as S  # noqa: N812
    from salsa_ros import load_model
    from salsa_ros.tools.ew_benchmark import EWConfig, _seeds
    from salsa_ros.runtime.monitor_core import make_tag
    from salsa_ros.ros.nodes import node_params
    params = node_params(REPO / "config" / "pendulum.yaml", "monitor")
    model = load_model(REPO / params["model_file"])
    cal = D.load_calibration(None, model.model_id)
    det = D.detector_from_params(params["detector"], cal[params["detector"]])
    thr = float(params["raise_threshold"])
    cfg = EWConfig(n_test=args.episodes)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), OMP_NUM_THREADS="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hog)]
    mon = subprocess.Popen([sys.executable, "-m", "salsa_ros.ros.nodes.monitor_node", "--ros-args", "--params-file",
                            str(REPO / "config" / "pendulum.yaml"), "-p", "kreiss_every:=0"], env=env, cwd=REPO,
                           stdout=open("/tmp/live_ew_monitor.log", "w"), stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain)
    node = rclpy.create_node("live_ew", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    got, flags = {}, {}

    def on_report(m):
        key = (int(m.episode), int(m.step))
        got[key] = float(m.risk_score)
        flags[key] = float(m.at_risk)
    node.create_subscription(StabilityReport, "/salsa/report", on_report, q)
    po = node.create_publisher(Float64MultiArray, "/salsa/observation", q)
    pa = node.create_publisher(Float64MultiArray, "/salsa/action", q)

    def arr(v, label):
        m = Float64MultiArray(data=[float(x) for x in v])
        m.layout.dim = [MultiArrayDimension(label=label, size=len(m.data), stride=len(m.data))]
        return m

    out = {"mode": args.mode, "rate_hz": args.rate if args.mode == "realtime" else None, "hog": args.hog,
           "detector": params["detector"], "threshold": thr, "model_id": model.model_id, "scenarios": {}}
    try:
        t_end = time.monotonic() + 60
        while (po.get_subscription_count() < 1 or pa.get_subscription_count() < 1) and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        ex.spin_once(timeout_sec=0.5)
        ep_id = 0
        for name in args.scenarios.split(","):
            ep = S.simulate(name, model, _seeds(cfg, name, True))
            off = offline(model, ep, det)
            live = np.full(off.shape, np.nan)
            live_flag = np.full(off.shape, np.nan)
            t0 = time.monotonic()
            for i in range(len(ep.seeds)):
                ep_id += 1
                T = ep.obs.shape[1]
                nxt = time.perf_counter()
                for t in range(T):
                    tag = make_tag(ep_id, t)
                    po.publish(arr(ep.obs[i, t], tag))
                    if args.mode == "lockstep":
                        deadline = time.monotonic() + 5.0
                        while (ep_id, t) not in got and time.monotonic() < deadline:
                            ex.spin_once(timeout_sec=0.002)
                    else:
                        time.sleep(0.001)
                    pa.publish(arr(ep.action[i, t], tag))
                    if args.mode == "realtime":
                        nxt += 1.0 / args.rate
                        while time.perf_counter() < nxt:
                            ex.spin_once(timeout_sec=max(0.0, min(0.001, nxt - time.perf_counter())))
                drain = time.monotonic() + 2.0
                while (ep_id, T - 1) not in got and time.monotonic() < drain:
                    ex.spin_once(timeout_sec=0.01)
                for t in range(T):
                    live[i, t] = got.get((ep_id, t), np.nan)
                    live_flag[i, t] = flags.get((ep_id, t), np.nan)
            wall = time.monotonic() - t0
            ref = None
            if name.endswith("_nominal"):
                ref = np.where(ep.valid & (ep.t_fail < 0), ep.window_start, -1)
            m_win = (np.arange(off.shape[1])[None] >= np.where(ep.window_start >= 0, ep.window_start, 10 ** 9)[:, None])
            missing = int(np.isnan(live[m_win]).sum())
            both = m_win & np.isfinite(live)
            out["scenarios"][name] = {
                "episodes": len(ep.seeds), "wall_s": wall, "steps_scored": int(m_win.sum()), "missing_reports": missing,
                "max_abs_score_diff": float(np.abs(live[both] - off[both]).max()) if both.any() else None,
                "offline": metrics(off, ep, thr, ref), "live": metrics(np.nan_to_num(live, nan=-np.inf), ep, thr, ref)}
            if name.endswith("_nominal"):  # false alarms per hour of operation (dt 0.05 s per step)
                hours = float(m_win.sum()) * 0.05 / 3600.0
                out["scenarios"][name]["false_alarms_live"] = rate_per_hour(alarm_onsets(live_flag, ref), hours)
                out["scenarios"][name]["false_alarms_offline"] = rate_per_hour(
                    alarm_onsets(offline_flags(off, params), ref), hours)
            print(name, json.dumps(out["scenarios"][name]), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        mon.send_signal(2)
        try:
            mon.wait(10)
        except subprocess.TimeoutExpired:
            mon.kill()
        for h in hogs:
            h.kill()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="pendulum_nominal,pendulum_control_loss,pendulum_impulse")
    ap.add_argument("--episodes", type=int, default=50, help="test episodes per scenario (the benchmark's first N)")
    ap.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    ap.add_argument("--rate", type=float, default=200.0, help="realtime step rate, Hz")
    ap.add_argument("--hog", type=int, default=0, help="busy-loop processes beside it")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("BENCH_DOMAIN_ID", 15)))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    res = run(a)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
