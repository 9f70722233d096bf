"""Does ρ separate swing-up from upright? Phase statistics of a Pendulum SALSA model.

    python bench/rho_phase_study.py MODEL.pt [MODEL.pt ...] [--labels a,b] [--seeds 0-99]
                                    [--out bench/results/rho_phase_study]

Each episode (seeds 0-99 by default, deterministic, salsa_ros.evaluate.run_episode)
is split at the first step with |θ| < 0.3 into "swing-up" (before) and
"upright" (from then on). For each phase the script reports the mean and the
fraction of steps below 1 of

* ρ(I + A_t)  (the propagator the paper's equations define),
* ρ(A_t)      (what the paper's Algorithm 2 computes),
* ρ(J_t)      the action-to-action Jacobian ∂a_t/∂a_{t-1} (basis-free),
* the manifold gap ‖Enc(Dec(z')) − z'‖ (below 1 is not meaningful; its mean is what matters),

plus the return (mean ± std). Results go to OUT.json and OUT.md.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
torch.set_num_threads(1)

from salsa_ros import load_model  # noqa: E402
from salsa_ros.envs import make_env  # noqa: E402
from salsa_ros.evaluate import run_episode  # noqa: E402
from salsa_ros.stability import action_jacobian, local_stability, manifold_gap  # noqa: E402

UPRIGHT = 0.3
METRICS = ("rho_IA", "rho_A", "rho_J", "gap")


def parse_seeds(s: str) -> list[int]:
    if "-" in s:
        a, b = s.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in s.split(",")]


def study(path: str, seeds, env_id: str = "salsa/Pendulum-v0") -> dict:
    model = load_model(path)
    env = make_env(env_id)
    per = {ph: {k: [] for k in METRICS} for ph in ("swing-up", "upright")}
    returns, never = [], 0
    for s in seeds:
        ep = run_episode(model, env, s)
        returns.append(ep["return"])
        obs = ep["observations"][:-1]  # s_t for t = 0..T-1
        acts = ep["actions"]
        prev = np.vstack([model.reset_action[None], acts[:-1]])
        theta = np.arctan2(obs[:, 1], obs[:, 0])
        hit = np.flatnonzero(np.abs(theta) < UPRIGHT)
        t_up = int(hit[0]) if hit.size else len(obs)
        never += int(not hit.size)
        loc = local_stability(model.dynamics(obs, prev))
        vals = {"rho_IA": loc.spectral_radius, "rho_A": loc.spectral_radius_A,
                "rho_J": action_jacobian(model, obs, prev).spectral_radius,
                "gap": manifold_gap(model, obs, prev)}
        for k, v in vals.items():
            per["swing-up"][k].append(np.asarray(v[:t_up]))
            per["upright"][k].append(np.asarray(v[t_up:]))
    out = {"model": str(path), "model_id": model.model_id, "seeds": [int(s) for s in seeds],
           "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
           "return_min": float(np.min(returns)), "episodes_never_upright": never,
           "manifold_penalty": model.metadata.get("provenance", {}).get("hyperparameters", {}).get("manifold_penalty"),
           "phases": {}}
    for ph, d in per.items():
        row = {"steps": int(sum(len(x) for x in d["rho_A"]))}
        for k, chunks in d.items():
            v = np.concatenate(chunks) if chunks else np.zeros(0)
            row[k] = {"mean": float(v.mean()) if v.size else None,
                      "frac_below_1": float((v < 1).mean()) if v.size else None}
        out["phases"][ph] = row
    return out


def markdown(results: list[dict], labels: list[str]) -> str:
    head = ("| variant | return | phase | steps | ρ(I+A) mean | <1 | ρ(A) mean | <1 | "
            "ρ(J) mean | <1 | gap mean |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for lab, r in zip(labels, results):
        for ph in ("swing-up", "upright"):
            p = r["phases"][ph]
            f = lambda k, q: "–" if p[k][q] is None else (f"{p[k][q]:.2f}" if q == "mean" else f"{100 * p[k][q]:.0f}%")
            ret = f"{r['return_mean']:.1f} ± {r['return_std']:.1f}" if ph == "swing-up" else ""
            rows.append(f"| {lab if ph == 'swing-up' else ''} | {ret} | {ph} | {p['steps']} | {f('rho_IA', 'mean')} | "
                        f"{f('rho_IA', 'frac_below_1')} | {f('rho_A', 'mean')} | {f('rho_A', 'frac_below_1')} | "
                        f"{f('rho_J', 'mean')} | {f('rho_J', 'frac_below_1')} | {f('gap', 'mean')} |")
    return head + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+")
    p.add_argument("--labels", help="comma-separated names, one per model")
    p.add_argument("--seeds", default="0-99")
    p.add_argument("--env", default="salsa/Pendulum-v0")
    p.add_argument("--out", default="bench/results/rho_phase_study")
    a = p.parse_args(argv)
    labels = a.labels.split(",") if a.labels else [Path(m).parent.name or Path(m).stem for m in a.models]
    seeds = parse_seeds(a.seeds)
    t0 = time.time()
    results = [study(m, seeds, a.env) for m in a.models]
    md = markdown(results, labels)
    cmd = "python bench/rho_phase_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    print(cmd)
    print(md)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"command": cmd, "labels": labels, "results": results,
                                                    "upright_threshold_rad": UPRIGHT,
                                                    "wall_s": time.time() - t0}, indent=1))
    out.with_suffix(".md").write_text(f"Command: `{cmd}`\n\nUpright = from the first step with |θ| < {UPRIGHT} "
                                      f"rad on; deterministic episodes, seeds {a.seeds}.\n\n" + md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
