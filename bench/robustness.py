# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Returns under changed physics for SALSA models and plain SB3 baselines, on the same seeds.

    python bench/robustness.py --policy NAME=salsa:PATH --policy NAME=td3:PATH.zip ... \
        [--env salsa/Pendulum-v0] [--seeds 0-99] [--robust g=12 --robust m=1.4 --robust-seeds 0-29]
        [--out bench/results/robustness]

Every policy runs deterministic episodes (salsa_ros.tools.evaluate.evaluate_policy) on ``--seeds`` with
nominal physics and on ``--robust-seeds`` with each ``--robust`` change for the whole episode.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from salsa_ros.tools.evaluate import evaluate_policy, load_sb3, parse_env_kwargs, parse_seeds  # noqa: E402


def load_policy(spec: str):
    kind, _, path = spec.partition(":")
    if kind == "salsa":
        from salsa_ros import load_model
        m = load_model(path)
        return m, {"kind": "salsa", "path": path, "model_id": m.model_id}
    return load_sb3(path, kind), {"kind": kind, "path": path}


def write_report(out, md: str, payload: dict) -> None:
    """Print the markdown table and write it as OUT.md, with the numbers behind it as OUT.json."""
    print(md)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md)
    out.with_suffix(".json").write_text(json.dumps(payload, indent=1, default=float))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", action="append", required=True, metavar="NAME=KIND:PATH")
    p.add_argument("--env", default="salsa/Pendulum-v0")
    p.add_argument("--seeds", default="0-99")
    p.add_argument("--robust", action="append", default=[])
    p.add_argument("--robust-seeds", default="0-29")
    p.add_argument("--out", default="bench/results/robustness")
    a = p.parse_args(argv)
    t0 = time.time()
    rows = {}
    for spec in a.policy:
        name, _, rest = spec.partition("=")
        pol, info = load_policy(rest)
        row = {**info, "nominal": evaluate_policy(pol, a.env, parse_seeds(a.seeds))}
        for ch in a.robust:
            row[ch] = evaluate_policy(pol, a.env, parse_seeds(a.robust_seeds), parse_env_kwargs(ch))
        rows[name] = row
        print(f"{name}: nominal {row['nominal']['mean']:.1f} " +
              " ".join(f"{ch} {row[ch]['mean']:.1f}" for ch in a.robust), flush=True)
    cmd = "python bench/robustness.py " + " ".join(shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    lines = [f"Command: `{cmd}`", "",
             f"Deterministic episodes on {a.env}; nominal on seeds {a.seeds}, changed physics (whole episode) on "
             f"seeds {a.robust_seeds}. Mean ± std of the return.", "",
             "| policy | nominal | " + " | ".join(a.robust) + " |", "|---" * (2 + len(a.robust)) + "|"]
    for name, r in rows.items():
        cells = [f"{r[k]['mean']:.1f} ± {r[k]['std']:.1f}" for k in ["nominal"] + a.robust]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    write_report(a.out, "\n".join(lines) + "\n", {"command": cmd, "rows": rows, "wall_s": time.time() - t0})
    return 0


if __name__ == "__main__":
    sys.exit(main())
