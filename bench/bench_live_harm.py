# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The shipped Pendulum configuration live: sim, controller and monitor as processes, alarms per hour of all operation.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_live_harm.py \
        [--params config/pendulum.yaml] [--nominal 100] [--faulty 10] [--seed 30000] [--chunk 100] [--json out.json] \
        [--sensor-faults]

Three runs of the three nodes with the parameter file as shipped (its detector, thresholds, forecast),
lockstep, gymnasium's Pendulum through salsa/Pendulum-v0 (episodes of 200 steps, reset with seed + k),
with sensor noise on every observation (``--obs-noise``, the sim's fault_obs_noise_std) in all three:

  nominal   --nominal episodes, no fault: every alarm onset is a false alarm, counted over all steps
            (swing-up included) and reported per hour of operation (steps x 0.05 s) with an exact Poisson
            95% interval, and as the share of episodes alarmed;
  harmful   --faulty episodes with the mass 1 -> 2.5 at step 100 (the harm-aware benchmark's mass_2_5):
            falls (|theta| > 1 rad after step 100, the true angle: see below) and whether and how early
            the flag rose before them;
  harmless  --faulty episodes with the mass 1 -> 1.6 at step 100 (mass_1_6): the share alarmed after the
            change.

With ``--sensor-faults`` the two faulty runs freeze the sensor instead (the sim's fault_obs_hold, the
benchmark's freeze families, here from step 100 rather than after its arm rule and delay): harmful "4/5@100"
(freeze_4of5: from step 100 the observation is refreshed at 1 step of every 5 and the last published reading,
noise included, repeated bit for bit at the other 4) and harmless "3/5@100" (freeze_3of5: refreshed 2 of 5).

Falls are judged on the true angle: the sim publishes the environment's observation before its sensor faults
(noise, holds) on ``true_observation_topic`` (salsa/true_observation), and theta is read from that, in every run.
A held published reading is stale (up to 4 steps, 0.2 s, at 4 of 5), so a fall read from it would come late and
its lead look longer. (Before --sensor-faults the bench read theta from the published, noisy observations; with
noise 0.01 and no holds the two agree to about 0.01 rad.) The published angle is kept beside it
(``theta_published`` in the per-step arrays; ``fell_by_published_theta`` and the median delay of its crossing in
the JSON), to show what reading it would have given.

The sim is paced on the monitor as well as the controller (its ``pace_on_report: salsa/report``; ``--no-pace``
for the controller alone, as the shipped file runs): a step is taken only once the monitor has reported on it, so
the monitor evaluates every observation however slow its forecast is on a loaded machine. That it did is read
from the monitor's own diagnostics counters (observations_accepted against the steps the sim ran,
observations_missed, the sim's count of steps it stepped on after report_timeout without a report), not assumed.
Runs of more than ``--chunk`` episodes are split into fresh node processes of ``--chunk`` episodes each: episode k
is reset with seed + k as in one run, its sensor noise drawn from the chunk's sim seed (seed + first episode of the
chunk) and its index in the chunk. The JSON is rewritten after every chunk; the per-step arrays (theta, flag,
exit probability, residual) go to ``--tmp``/<run>_steps.npz.

The flag is the monitor's at_risk in its StabilityReports (reliable, depth 2000; every step is checked
to have been reported); its own count of raises (risk_raised) is reported beside the onsets counted here.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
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


DIAG_KEYS = ("observations_received", "observations_accepted", "duplicates", "observations_missed",
             "observations_rejected", "observations_unaccounted", "prev_action_mismatch", "residuals", "forecasts",
             "risk_raised", "evaluated_share", "compute_time_us_mean")


def run_chunk(params: str, n: int, seed: int, fault: str, tmp: Path, label: str, noise: float, pace: bool,
              report_timeout: float, bar=None, fault_param: str = "fault_param_changes") -> dict:
    """One start of the three nodes for ``n`` episodes seeded seed + k: per-step arrays and the counters."""
    from ros_utils import DomainLease, Harness, NodeProcess, child_env, node_cmd
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from salsa_ros.runtime.monitor_core import parse_tag
    a = {k: np.full((n, 200), np.nan) for k in ("at_risk", "tte", "pexit", "resid", "theta", "theta_published")}
    diag = []

    def on_report(r):  # into arrays as they come: 100s of thousands of messages are not kept
        if 0 <= r.episode < n and 0 <= r.step < 200:
            i, t = r.episode, r.step
            a["at_risk"][i, t], a["tte"][i, t] = r.at_risk, r.forecast_time_to_exit
            a["pexit"][i, t], a["resid"][i, t] = r.forecast_exit_probability, r.action_residual_norm
            if bar is not None and t == 199:
                bar.update(1)

    def on_obs(key):
        def cb(m):
            tag = parse_tag(m.layout.dim[0].label) if m.layout.dim else None
            if tag is not None and 0 <= tag[0] < n and 0 <= tag[1] < 200:
                a[key][tag] = math.atan2(m.data[1], m.data[0])
        return cb

    lease = DomainLease()
    env = child_env(lease.domain_id)
    h = Harness(lease.domain_id, name=f"bench_{label}")
    q = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    h.node.create_subscription(StabilityReport, "/salsa/report", on_report, q)
    h.node.create_subscription(Float64MultiArray, "/salsa/observation", on_obs("theta_published"), q)
    h.node.create_subscription(Float64MultiArray, "/salsa/true_observation", on_obs("theta"), q)
    h.node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 100)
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
                "-p", "wait_for_subscribers:=3", "-p", "true_observation_topic:=salsa/true_observation"]
        if pace:  # the sim's documented option: a step waits for the monitor's report on it too
            args += ["-p", "pace_on_report:=salsa/report", "-p", f"report_timeout:={report_timeout}"]
        if fault:
            args += ["-p", f"{fault_param}:={fault}"]
        if noise:
            args += ["-p", f"fault_obs_noise_std:={noise}"]
        t0 = time.monotonic()
        sim = NodeProcess(node_cmd("sim_node", *args), env, tmp / f"{label}_sim.log")
        procs.append(sim)
        assert h.spin_until(lambda: not sim.alive(), 600 + 30 * n), sim.output()[-2000:]
        h.spin_until(lambda: np.isfinite(a["at_risk"]).all(), 120)
        wall = time.monotonic() - t0
        last = len(diag)
        h.spin_until(lambda: len(diag) > last + 1, 5.0)  # a diagnostics tick after the last report
        sim_log = sim.output()
    finally:
        for p in procs:
            p.kill()
        h.close()
        lease.release()
    vals = {kv.key: kv.value for kv in diag[-1].status[0].values} if diag else {}
    counts = {k: vals.get(k) for k in DIAG_KEYS}
    found = re.findall(r"stepping on; (\d+) so far", sim_log)
    counts["sim_stepped_without_report"] = int(found[-1]) if found else 0
    # the hold forecast's own count of readings taken as held this episode, over every diagnostics message
    # (absent: the monitor runs no held-reading forecast)
    held = [int(kv.value) for d in diag for st in d.status for kv in st.values if kv.key == "forecast_held_readings"]
    counts["forecast_held_readings_max"] = max(held) if held else None
    counts["diagnostics_with_held_readings"] = sum(v > 0 for v in held)
    return {"arrays": a, "counts": counts, "wall_s": wall}


def summarise(label: str, n: int, seed: int, fault: str, chunks: list[dict],
              fault_param: str = "fault_param_changes", levels: tuple = (0.5, 1e-6)) -> dict:
    """Onsets, the rate per hour of all operation with its exact interval, falls and leads, over the chunks."""
    a = {k: np.concatenate([c["arrays"][k] for c in chunks]) for k in chunks[0]["arrays"]}
    seen = np.isfinite(a["at_risk"])
    flags = np.nan_to_num(a["at_risk"]) > 0.5
    pexit, resid, theta = a["pexit"], a["resid"], a["theta"]
    prev = np.concatenate([np.zeros((n, 1), bool), flags[:, :-1]], axis=1)
    recent = np.zeros_like(flags)
    for j in range(1, 6):  # the monitor's clear_steps: a raise within 5 steps of the last alarm is the same one
        recent[:, j:] |= flags[:, :-j]
    onsets = flags & ~recent

    def total(key):
        v = [c["counts"].get(key) for c in chunks]
        return None if any(x is None for x in v) else sum(int(float(x)) for x in v)
    counts = {k: total(k) for k in DIAG_KEYS if k not in ("evaluated_share", "compute_time_us_mean")}
    counts["sim_stepped_without_report"] = sum(c["counts"]["sim_stepped_without_report"] for c in chunks)
    held = [c["counts"].get("forecast_held_readings_max") for c in chunks]
    counts["forecast_held_readings_max"] = None if all(v is None for v in held) else max(v or 0 for v in held)
    counts["diagnostics_with_held_readings"] = sum(c["counts"].get("diagnostics_with_held_readings", 0) for c in chunks)
    acc = counts.get("observations_accepted")
    out = {"label": label, "episodes": n, "seed": seed, "fault": fault, "fault_parameter": fault_param if fault else "",
           "theta_from": "the sim's true_observation_topic", "theta_steps_seen": int(np.isfinite(theta).sum()),
           "chunks": len(chunks),
           "steps": 200 * n, "steps_reported": int(seen.sum()), "wall_s": sum(c["wall_s"] for c in chunks),
           "monitor_counts": counts,
           # the monitor's own count of what it evaluated, against the steps the sim ran
           "evaluated_share": None if acc is None else acc / (200 * n),
           "onsets": int(onsets.sum()), "hours": 200 * n * DT / 3600.0,
           "episodes_alarmed": float(flags.any(axis=1).mean()), "rising_edges": int((flags & ~prev).sum()),
           "forecast_made": float((~np.isnan(pexit)).mean())}
    # which channel raised each onset: the forecast (p above its level) or the mismatch (residual above its level);
    # the levels the flag rises at, from the parameter file and its calibration (demo.alarm_levels)
    ons = np.argwhere(onsets)
    out["onset_channel_levels"] = {"forecast_p": levels[0], "residual": levels[1]}
    out["onset_channels"] = {"forecast": int(sum(pexit[i, t] > levels[0] for i, t in ons)),
                             "residual": int(sum(resid[i, t] > levels[1] for i, t in ons))}
    # episode, step, exit probability, residual, theta there and the largest |theta| in the 40 steps after
    out["onset_steps"] = [[int(i), int(t), float(pexit[i, t]), float(resid[i, t]), float(theta[i, t]),
                           float(np.nanmax(np.abs(theta[i, t:t + 40])))] for i, t in ons][:20]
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
        # what the published (stale when held) angle would have said
        pub = np.abs(np.nan_to_num(a["theta_published"][:, ONSET:])) > 1.0
        fell_pub = pub.any(axis=1)
        both = np.flatnonzero(fell & fell_pub & up)
        out["fell_by_published_theta"] = int((fell_pub & up).sum())
        out["published_crossing_delay_steps_median"] = (
            float(np.median([ONSET + int(np.argmax(pub[i])) - t_fail[i] for i in both])) if both.size else None)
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
                    "leads_s": leads,
                    "no_fall_episodes": int(ok.sum()),
                    "no_fall_alarmed_after_change": float(flags[ok, ONSET:].any(axis=1).mean()) if ok.any() else None})
    return out


def families(nominal: int, faulty: int, seed: int, sensor: bool = False, holds: str = "4/5,3/5") -> tuple:
    """Return (label, episodes, sim fault parameter, its value, sim seed) of each family.

    Nominal from ``seed``, the harmful and the harmless mass change (``sensor``: the held sensor readings of
    ``holds``, "HARMFUL,HARMLESS" as HELD/PERIOD, by default 4 of 5 and 3 of 5; an empty one is not run) from
    ``seed`` + 1000 / + 2000 (bench/sim_danger_rates.py replays the mass changes).
    """
    if sensor:
        harmful, harmless = (holds.split(",") + [""])[:2] if "," in holds else (holds, "")
        out = [("nominal", nominal, "", "", seed)]
        for kind, h, off in (("harmful", harmful.strip(), 1000), ("harmless", harmless.strip(), 2000)):
            if h:
                out.append((f"{kind} hold {h}", faulty, "fault_obs_hold", f"{h}@{ONSET}", seed + off))
        return tuple(out)
    return (("nominal", nominal, "", "", seed),
            ("harmful m=2.5", faulty, "fault_param_changes", f"m=2.5@{ONSET}", seed + 1000),
            ("harmless m=1.6", faulty, "fault_param_changes", f"m=1.6@{ONSET}", seed + 2000))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", default=str(REPO / "config" / "pendulum.yaml"))
    ap.add_argument("--nominal", type=int, default=100)
    ap.add_argument("--faulty", type=int, default=10)
    ap.add_argument("--seed", type=int, default=30000)
    ap.add_argument("--chunk", type=int, default=100, help="episodes per start of the nodes")
    ap.add_argument("--no-pace", dest="pace", action="store_false",
                    help="pace the lockstep sim on the controller alone (the monitor may fall behind and lose steps)")
    ap.add_argument("--report-timeout", type=float, default=30.0,
                    help="the sim's report_timeout: a step whose report has not come after this long goes on, counted")
    ap.add_argument("--obs-noise", type=float, default=0.01,
                    help="sensor noise on every observation component in every run (the sim's fault_obs_noise_std; "
                         "without any noise a settled pendulum sits at its fixed point and even 2.5x the mass holds)")
    ap.add_argument("--sensor-faults", action="store_true",
                    help="faulty runs with held sensor readings (fault_obs_hold 4/5@100 harmful, 3/5@100 harmless) "
                         "instead of the mass changes")
    ap.add_argument("--holds", default="4/5,3/5", metavar="HARMFUL,HARMLESS",
                    help="with --sensor-faults: the held readings of the two faulty runs, HELD/PERIOD each "
                         "(default 4/5,3/5: the benchmark's freeze_4of5 and freeze_3of5); an empty one is not run")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--tmp", type=Path, default=REPO / "runs" / "live_harm")
    a = ap.parse_args()
    from tqdm import tqdm
    a.tmp.mkdir(parents=True, exist_ok=True)
    from salsa_ros.ros.demo import monitor_params_digest
    # which monitor parameters the figures are of: the demo warns when the shipped file has moved on since
    res = {"params": a.params, "monitor_params_digest": monitor_params_digest(Path(a.params)),
           "command": " ".join(sys.argv), "pace_on_report": a.pace, "runs": []}
    from salsa_ros.ros.demo import alarm_levels
    from salsa_ros.tools.faults import FaultSchedule
    levels = alarm_levels(Path(a.params))
    fams = families(a.nominal, a.faulty, a.seed, a.sensor_faults, a.holds)
    try:
        for _, _, param, value, _ in fams:
            if param == "fault_obs_hold":
                FaultSchedule.from_strings(obs_hold=value)
    except ValueError as e:
        ap.error(f"--holds: {e}")
    for label, n, fault_param, fault, seed in fams:
        if n <= 0:
            continue
        chunks = []
        with tqdm(total=n, desc=label, unit="ep", file=sys.stderr) as bar:
            for c0 in range(0, n, a.chunk):
                m = min(a.chunk, n - c0)
                chunks.append(run_chunk(a.params, m, seed + c0, fault, a.tmp, f"{label.split()[0]}_{c0}",
                                        a.obs_noise, a.pace, a.report_timeout, bar,
                                        fault_param or "fault_param_changes"))
                r = summarise(label, sum(len(c["arrays"]["at_risk"]) for c in chunks), seed, fault, chunks,
                              fault_param, levels)
                np.savez(a.tmp / f"{label.split()[0]}_steps.npz",
                         **{k: np.concatenate([c["arrays"][k] for c in chunks]) for k in chunks[0]["arrays"]})
                if a.json:  # a partial result survives a stopped run
                    a.json.write_text(json.dumps({**res, "runs": res["runs"] + [r]}, indent=1))
        res["runs"].append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "leads_s"}), flush=True)
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
