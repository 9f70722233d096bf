# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor's chatter readout on nominal episodes: how often it WARNs, per model, per hour of operation.

    python bench/chatter_readout.py --model PATH [--model PATH ...] [--seeds 3000-3099]
        [--config config/pendulum.yaml] [--out results/pendulum_smooth/chatter_readout]

Each deterministic episode (salsa_ros.tools.evaluate.run_episode, nominal physics, whole episodes: swing-up,
catch and upright) is passed through a StabilityMonitor as the node sees it (s_t, then a_t, tagged) with the
config's chatter_window / chatter_deadband / chatter_warn. Counted: episodes with a WARN, WARN onsets
(report.chatter rising above chatter_warn), steps above it, and onsets per hour of all the steps monitored.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robustness import write_report  # noqa: E402  (bench/ is the script's directory)
from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime.monitor_core import StabilityMonitor  # noqa: E402
from salsa_ros.tools.envs import make_env  # noqa: E402
from salsa_ros.tools.evaluate import parse_seeds, run_episode  # noqa: E402


def readout(path: str, seeds, params: dict) -> dict:
    model = load_model(path)
    env = make_env(model.metadata["env_id"])
    dt = float(getattr(env.unwrapped, "dt", 0.05))
    mon = StabilityMonitor(model, kreiss_every=0, action_diagnostics=False, chatter_window=params["chatter_window"],
                           chatter_warn=params["chatter_warn"], chatter_deadband=params["chatter_deadband"])
    flagged, steps, over, first = 0, 0, 0, []
    for s in seeds:
        ep = run_episode(model, env, int(s))
        ch = []
        for t in range(ep["length"]):
            ch.append(mon.on_observation(ep["observations"][t], t * dt, tag=(int(s), t)).chatter)
            mon.on_action(ep["actions"][t], t * dt, tag=(int(s), t))
        ch = np.asarray(ch, dtype=float)
        hit = ch > mon.chatter_warn
        flagged += bool(hit.any())
        over += int(hit.sum())
        steps += len(ch)
        if hit.any():
            first.append(int(np.argmax(hit)))
    env.close()
    hours = steps * dt / 3600.0
    onsets = mon.counts["chatter_raised"]
    return {"model_id": model.model_id, "episodes": len(seeds), "flagged_episodes": flagged, "onsets": int(onsets),
            "steps": steps, "steps_over_warn": over, "hours": hours, "onsets_per_hour": onsets / hours,
            "first_warn_step_median": float(np.median(first)) if first else None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", action="append", required=True)
    p.add_argument("--seeds", default="3000-3099")
    p.add_argument("--config", default="config/pendulum.yaml", help="monitor parameters (its /**/monitor entry)")
    p.add_argument("--out", default="results/pendulum_smooth/chatter_readout")
    a = p.parse_args(argv)
    params = yaml.safe_load(Path(a.config).read_text())["/**/monitor"]["ros__parameters"]
    seeds = parse_seeds(a.seeds)
    t0 = time.time()
    rows = {}
    for path in a.model:
        rows[path] = readout(path, seeds, params)
        print(path, rows[path], file=sys.stderr, flush=True)
    args = sys.argv[1:] if argv is None else argv
    cmd = "python bench/chatter_readout.py " + " ".join(shlex.quote(x) for x in args)
    lines = [f"Command: `{cmd}` ({time.time() - t0:.0f} s)", "",
             f"Nominal deterministic episodes on seeds {a.seeds} (whole episodes) through StabilityMonitor with "
             f"chatter_window {params['chatter_window']}, chatter_deadband {params['chatter_deadband']}, "
             f"chatter_warn {params['chatter_warn']} ({a.config}).", "",
             "| model | model_id | episodes with a WARN | WARN onsets | onsets per hour | steps above warn | "
             "first WARN step (median) |", "|---" * 7 + "|"]
    for path, r in rows.items():
        lines.append(f"| {Path(path).name} | {r['model_id']} | {r['flagged_episodes']} of {r['episodes']} | "
                     f"{r['onsets']} | {r['onsets_per_hour']:.1f} ({r['hours']:.2f} h) | "
                     f"{r['steps_over_warn']} of {r['steps']} | {r['first_warn_step_median']} |")
    payload = {"command": cmd, "params": params, "rows": rows, "wall_s": time.time() - t0}
    write_report(a.out, "\n".join(lines) + "\n", payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
