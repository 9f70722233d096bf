# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The shipped Pendulum configuration live: sim, controller and monitor as processes, alarms per hour of all operation.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_live_harm.py \
        [--params config/pendulum.yaml] [--nominal 100] [--faulty 10] [--seed 30000] [--json out.json]

Three runs of the three nodes with the parameter file as shipped (its detector, thresholds, forecast),
lockstep, gymnasium's Pendulum through salsa/Pendulum-v0 (episodes of 200 steps, reset with seed + k),
with sensor noise on every observation (``--obs-noise``, the sim's fault_obs_noise_std) in all three:

  nominal   --nominal episodes, no fault: every alarm onset is a false alarm, counted over all steps
            (swing-up included) and reported per hour of operation (steps x 0.05 s) with an exact Poisson
            95% interval, and as the share of episodes alarmed;
  harmful   --faulty episodes with the mass 1 -> 2.5 at step 100 (the harm-aware benchmark's mass_2_5):
            falls (|theta| > 1 rad after step 100, from the sim's observations) and whether and how early
            the flag rose before them;
  harmless  --faulty episodes with the mass 1 -> 1.6 at step 100 (mass_1_6): the share alarmed after the
            change.

The flag is the monitor's at_risk in its StabilityReports (reliable, depth 2000; every step is checked
to have been reported).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

DT = 0.05
ONSET = 100


def run(params: str, n: int, seed: int, fault: str, tmp: Path, label: str, noise: float) -> dict:
    from ros_utils import DomainLease, Harness, NodeProcess, child_env, node_cmd
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros.runtime.monitor_core import parse_tag
    lease = DomainLease()
    env = child_env(lease.domain_id)
    h = Harness(lease.domain_id, name=f"bench_{label}")
    from diagnostic_msgs.msg import DiagnosticArray
    reports = h.collect(StabilityReport, "/salsa/report", depth=2000)
    diag = h.collect(DiagnosticArray, "/diagnostics", depth=100)
    obs = h.collect(Float64MultiArray, "/salsa/observation", depth=2000)
    procs = []
    try:
        mon = NodeProcess(node_cmd("monitor_node", "--params-file", params), env, tmp / f"{label}_monitor.log")
        procs.append(mon)
        assert mon.wait_for_output("monitoring model", 120), mon.output()
        ctl = NodeProcess(node_cmd("controller_node", "--params-file", params), env, tmp / f"{label}_ctl.log")
        procs.append(ctl)
        assert h.spin_until(lambda: h.node.count_publishers("/salsa/report") >= 1
                            and h.node.count_publishers("/salsa/action") >= 1, 120), mon.output() + ctl.output()
        h.spin_for(2.0)
        args = ["--params-file", params, "-p", f"max_episodes:={n}", "-p", f"seed:={seed}",
                "-p", "wait_for_subscribers:=3"]
        if fault:
            args += ["-p", f"fault_param_changes:={fault}"]
        if noise:
            args += ["-p", f"fault_obs_noise_std:={noise}"]
        t0 = time.monotonic()
        sim = NodeProcess(node_cmd("sim_node", *args), env, tmp / f"{label}_sim.log")
        procs.append(sim)
        assert h.spin_until(lambda: not sim.alive(), 600 + 20 * n), sim.output()[-2000:]
        want = 200 * n
        h.spin_until(lambda: len(reports) >= want, 120)
        wall = time.monotonic() - t0
        h.spin_for(1.5)  # a last diagnostics tick
    finally:
        for p in procs:
            p.kill()
        h.close()
        lease.release()
    flags = np.zeros((n, 200), bool)
    seen = np.zeros((n, 200), bool)
    tte = np.full((n, 200), np.nan)
    pexit = np.full((n, 200), np.nan)
    resid = np.full((n, 200), np.nan)
    for r in reports:
        if 0 <= r.episode < n and 0 <= r.step < 200:
            flags[r.episode, r.step] = r.at_risk
            seen[r.episode, r.step] = True
            tte[r.episode, r.step] = r.forecast_time_to_exit
            pexit[r.episode, r.step] = r.forecast_exit_probability
            resid[r.episode, r.step] = r.action_residual_norm
    theta = np.full((n, 200), np.nan)
    for m in obs:
        tag = parse_tag(m.layout.dim[0].label) if m.layout.dim else None
        if tag is not None and 0 <= tag[0] < n and 0 <= tag[1] < 200:
            theta[tag] = math.atan2(m.data[1], m.data[0])
    prev = np.concatenate([np.zeros((n, 1), bool), flags[:, :-1]], axis=1)
    recent = np.zeros_like(flags)
    for j in range(1, 6):  # the monitor's clear_steps: a raise within 5 steps of the last alarm is the same one
        recent[:, j:] |= flags[:, :-j]
    onsets = flags & ~recent
    out = {"label": label, "episodes": n, "seed": seed, "fault": fault, "steps_reported": int(seen.sum()),
           "steps": 200 * n, "wall_s": wall, "onsets": int(onsets.sum()), "hours": 200 * n * DT / 3600.0,
           "episodes_alarmed": float(flags.any(axis=1).mean()), "rising_edges": int((flags & ~prev).sum()),
           "forecast_made": float((~np.isnan(pexit)).mean())}
    vals = {kv.key: kv.value for kv in diag[-1].status[0].values} if diag else {}
    out["monitor_counts"] = {k: vals.get(k) for k in ("observations_accepted", "prev_action_mismatch",
                                                      "observations_missed", "residuals", "forecasts")}
    # which channel raised each onset: the forecast (p > 0.5) or the mismatch (residual above 1e-6)
    ons = np.argwhere(onsets)
    out["onset_channels"] = {"forecast": int(sum(pexit[i, t] > 0.5 for i, t in ons)),
                             "residual": int(sum(resid[i, t] > 1e-6 for i, t in ons))}
    out["onset_steps"] = [[int(i), int(t), float(pexit[i, t]), float(resid[i, t])] for i, t in ons][:20]
    from scipy.stats import chi2
    k = out["onsets"]
    out["per_hour"] = k / out["hours"]
    out["per_hour_ci"] = [0.0 if k == 0 else chi2.ppf(0.025, 2 * k) / 2 / out["hours"],
                          chi2.ppf(0.975, 2 * k + 2) / 2 / out["hours"]]
    if fault:
        fell = np.array([np.nanmax(np.abs(theta[i, ONSET:])) > 1.0 if np.isfinite(theta[i, ONSET:]).any() else False
                         for i in range(n)])
        t_fail = np.array([ONSET + int(np.argmax(np.abs(theta[i, ONSET:]) > 1.0)) if fell[i] else -1
                           for i in range(n)])
        up = np.abs(theta[:, ONSET]) < 0.3  # upright when the change came
        det, leads = [], []
        for i in np.flatnonzero(fell & up):
            w = np.flatnonzero(flags[i, ONSET:t_fail[i]])
            det.append(w.size > 0)
            if w.size:
                leads.append((t_fail[i] - (ONSET + w[0])) * DT)
        ok = up & ~fell
        out.update({"upright_at_change": int(up.sum()), "fell": int((fell & up).sum()),
                    "recall": float(np.mean(det)) if det else None,
                    "lead_median_s": float(np.median(leads)) if leads else None,
                    "no_fall_alarmed_after_change": float(flags[ok, ONSET:].any(axis=1).mean()) if ok.any() else None})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=str(REPO / "config" / "pendulum.yaml"))
    ap.add_argument("--nominal", type=int, default=100)
    ap.add_argument("--faulty", type=int, default=10)
    ap.add_argument("--seed", type=int, default=30000)
    ap.add_argument("--obs-noise", type=float, default=0.01,
                    help="sensor noise on every observation component in every run (the sim's fault_obs_noise_std; "
                         "without any noise a settled pendulum sits at its fixed point and even 2.5x the mass holds)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--tmp", type=Path, default=REPO / "runs" / "live_harm")
    a = ap.parse_args()
    a.tmp.mkdir(parents=True, exist_ok=True)
    res = {"params": a.params, "command": " ".join(sys.argv), "runs": []}
    plan = (("nominal", a.nominal, "", a.seed), ("harmful m=2.5", a.faulty, f"m=2.5@{ONSET}", a.seed + 1000),
            ("harmless m=1.6", a.faulty, f"m=1.6@{ONSET}", a.seed + 2000))
    for label, n, fault, seed in plan:
        if n <= 0:
            continue
        r = run(a.params, n, seed, fault, a.tmp, label.split()[0], a.obs_noise)
        res["runs"].append(r)
        print(json.dumps(r))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
