# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The rule's M3 for CartPole (descriptive): share of steps with rho(I+A) < 1, rho(A) < 1 and rho(J) < 1 in the
first 50 steps after the reset and in the second half of each deterministic episode.

    python results/cartpole_prev_action/m3_split.py --seeds 0-99 --out DIR/m3 MODEL [MODEL ...]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools.envs import make_env  # noqa: E402
from salsa_ros.tools.evaluate import parse_seeds, run_episode  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("models", nargs="+")
p.add_argument("--seeds", default="0-99")
p.add_argument("--out", required=True)
a = p.parse_args()
t0 = time.time()
rows = {}
for path in a.models:
    model = load_model(path)
    env = make_env("salsa/ContinuousCartPole-v0")
    acc = {ph: {k: [] for k in ("rho_IA", "rho_A", "rho_J")} for ph in ("first_50", "second_half")}
    for s in parse_seeds(a.seeds):
        ep = run_episode(model, env, s)
        k = model.evaluate(ep["observations"][:-1], ep["prev_actions"])
        vals = {"rho_IA": k.spectral_radius, "rho_A": k.spectral_radius_a, "rho_J": k.action_spectral_radius}
        T = ep["length"]
        for name, v in vals.items():
            acc["first_50"][name].append(v[:50])
            acc["second_half"][name].append(v[T // 2:])
    rows[path] = {"model_id": model.model_id,
                  **{ph: {n: {"frac_below_1": float((np.concatenate(c) < 1).mean()),
                              "median": float(np.median(np.concatenate(c)))} for n, c in d.items()}
                     for ph, d in acc.items()}}
out = Path(a.out)
out.parent.mkdir(parents=True, exist_ok=True)
cmd = "python results/cartpole_prev_action/m3_split.py " + " ".join(sys.argv[1:])
lines = [f"Command: `{cmd}` ({time.time() - t0:.0f} s)", "",
         "| model | model_id | first 50 steps: ρ(I+A) <1, ρ(A) <1, ρ(J) <1 (median ρ(I+A)) | second half: the same |",
         "|---|---|---|---|"]
for path, r in rows.items():
    cells = [", ".join(f"{100 * r[ph][n]['frac_below_1']:.0f}%" for n in ("rho_IA", "rho_A", "rho_J"))
             + f" ({r[ph]['rho_IA']['median']:.3f})" for ph in ("first_50", "second_half")]
    lines.append(f"| {Path(path).name} | {r['model_id']} | " + " | ".join(cells) + " |")
out.with_suffix(".json").write_text(json.dumps({"command": cmd, "rows": rows, "wall_s": time.time() - t0}, indent=1))
out.with_suffix(".md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
