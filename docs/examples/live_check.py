# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Read a live monitor recording back: false alarms on nominal episodes, detection and lead on fault episodes.

    python live_check.py rec/live.mcap --fault-episodes 40 --fault-step 40 [--json out.json]

Per episode of the monitor's own recording (its reports carry the step tag and the alarm flag, the sim's
episode events the end of each episode), it prints and writes:

* nominal episodes (all but ``--fault-episodes``): how many raised the alarm at least once, that share with
  its exact 95% (Clopper-Pearson) interval, and alarm onsets per hour of nominal operation (steps x dt)
  with its exact Poisson interval;
* each fault episode: the first alarm onset at or after ``--fault-step`` (``detected`` if no later than the
  failure), the step the episode failed (its TERMINATED event; PointMass terminates when the mass leaves
  |p| <= 2), and the lead (failure step minus alarm step, in steps and seconds); over them the recall and
  the median lead. An alarm before the fault began is reported (``alarm_before_fault``), never counted as
  a detection.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from scipy import stats


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for k successes in n trials."""
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def poisson_interval(k: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson mean from a count k."""
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(stats.chi2.ppf(a, 2 * k) / 2)
    return lo, float(stats.chi2.ppf(1 - a, 2 * k + 2) / 2)


def onsets(flags: list[bool]) -> list[int]:
    """Indices where the flag goes from down to up."""
    return [i for i, f in enumerate(flags) if f and (i == 0 or not flags[i - 1])]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("recording", help="the monitor's record_path (MCAP) of the live run")
    p.add_argument("--fault-episodes", required=True, help="the episodes the sim injected the fault into: "
                   "'40', '0-19' or '3,5'")
    p.add_argument("--fault-step", type=int, required=True, help="the step the fault began")
    p.add_argument("--dt", type=float, default=None, help="seconds per step (default: the recording's)")
    p.add_argument("--json", default=None, help="also write the figures here")
    a = p.parse_args(argv)
    from salsa_ros.runtime.recordings import EPISODE_EVENTS, RecordingError, read_run
    from salsa_ros.tools.evaluate import parse_seeds
    try:
        faulty = set(parse_seeds(a.fault_episodes))
        run = read_run(a.recording)
    except (RecordingError, ValueError) as e:
        print(f"live_check: error: {e}", file=sys.stderr)
        return 2
    dt = a.dt or float(run.metadata.get("salsa_run", {}).get("dt") or "nan")
    per_ep: dict[int, list] = {}
    for r in sorted(run.reports, key=lambda d: (d["episode"], d["step"])):
        per_ep.setdefault(int(r["episode"]), []).append((int(r["step"]), bool(r["at_risk"])))
    failed = {e["episode"]: e["step"] for e in run.episode_events if e["event"] == EPISODE_EVENTS["terminated"]}
    nominal = [e for e in per_ep if e not in faulty]
    with_alarm = [e for e in nominal if any(f for _, f in per_ep[e])]
    n_onsets = sum(len(onsets([f for _, f in per_ep[e]])) for e in nominal)
    hours = sum(len(per_ep[e]) for e in nominal) * dt / 3600.0
    lo, hi = clopper_pearson(len(with_alarm), len(nominal)) if nominal else (math.nan, math.nan)
    plo, phi = poisson_interval(n_onsets)
    out = {"recording": a.recording, "dt": dt, "nominal_episodes": len(nominal),
           "nominal_episodes_with_alarm": len(with_alarm),
           "nominal_alarm_share": len(with_alarm) / len(nominal) if nominal else math.nan,
           "nominal_alarm_share_ci95": [lo, hi], "nominal_hours": hours, "nominal_onsets": n_onsets,
           "nominal_onsets_per_hour": n_onsets / hours if hours else math.nan,
           "nominal_onsets_per_hour_ci95": [plo / hours, phi / hours] if hours else [math.nan, math.nan],
           "nominal_episodes_failed": sorted(e for e in nominal if e in failed), "faults": []}
    for ep in sorted(faulty):
        steps = per_ep.get(ep, [])
        flags = [f for _, f in steps]  # an alarm raised before the fault and still up is not a detection
        first = next((steps[i][0] for i in onsets(flags) if steps[i][0] >= a.fault_step), None)
        fail = failed.get(ep)
        lead = None if first is None or fail is None else fail - first
        out["faults"].append({"episode": ep, "fault_step": a.fault_step, "reports": len(steps),
                              "alarm_before_fault": any(f for s, f in steps if s < a.fault_step),
                              "first_alarm_step": first, "failure_step": fail,
                              "detected": first is not None and (fail is None or first <= fail),
                              "lead_steps": lead, "lead_s": None if lead is None else lead * dt})
    det = [f for f in out["faults"] if f["detected"]]
    leads = [f["lead_s"] for f in det if f["lead_s"] is not None]
    out["fault_episodes"] = len(out["faults"])
    out["recall"] = len(det) / len(out["faults"]) if out["faults"] else math.nan
    out["median_lead_s"] = float(np.median(leads)) if leads else None
    if nominal:
        print(f"nominal: {len(with_alarm)} of {len(nominal)} episodes raised the alarm "
              f"({100 * out['nominal_alarm_share']:.1f}%, 95% CI [{100 * lo:.1f}, {100 * hi:.1f}]%); "
              f"{n_onsets} onsets in {hours:.3f} h")
    for f in out["faults"]:
        print(f"fault episode {f['episode']} (from step {f['fault_step']}): "
              + (f"alarm at step {f['first_alarm_step']}, failure at step {f['failure_step']}, lead "
                 f"{f['lead_steps']} steps" if f["detected"] else f"not detected (failure at step {f['failure_step']})"))
    print(f"faults: {len(det)} of {len(out['faults'])} detected, median lead {out['median_lead_s']} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
