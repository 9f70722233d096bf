# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Which stability readout shows the paper's picture, over training seeds, and how robust each model is.

    python bench/phase_report.py --variant NAME=RUN[,RUN...] [--variant ...] [--seeds 0-99]
                                 [--robust g=12 --robust m=1.4 --robust-seeds 0-29]
                                 [--env salsa/Pendulum-v0] [--out bench/results/phase_report]

A RUN is a model file or a run directory (its model.npz, else model.pt). Each
variant should list one run per training seed: every figure is reported per
run and as mean ± std over the variant's runs.

Phases (Pendulum): each deterministic episode is split at the first step with
|θ| < 0.3 rad into "swing-up" (before) and "upright" (from then on). The
paper's picture is a readout above 1 in the swing-up and below 1 upright; for
each readout the report gives the fraction of upright steps below 1 and of
swing-up steps above 1 (target of the models issue: ≥ 90% and ≥ 50%).
CartPole (``--env salsa/ContinuousCartPole-v0``): θ is the pole angle, observation
index 2; its episodes start within 0.05 rad of upright, so every step is
"upright" and there is no swing-up phase (its cells read "–"): only the
upright half of the picture exists there. Other environments are refused.

Readouts (salsa_ros.runtime.kernel, one pass per step):
  rho_IA   ρ(I + A_t), what /salsa/spectral_radius publishes
  rho_A    ρ(A_t), the paper's Algorithm 2 (report field spectral_radius_a)
  rho_J    ρ(∂a_t/∂a_{t-1}), clipped rows zero (report field action_spectral_radius)
  rho_Jraw the same Jacobian before clipping (report field raw_action_spectral_radius)
  gap      manifold gap ‖Enc(Dec(z')) − z'‖ (median reported; it is not a radius)

Robustness: the return on ``--robust-seeds`` with each ``--robust`` parameter
change (whole episode), next to the nominal return on the same seeds.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools.envs import make_env  # noqa: E402
from salsa_ros.tools.evaluate import parse_env_kwargs, parse_seeds, run_episode  # noqa: E402

UPRIGHT = 0.3
READOUTS = ("rho_IA", "rho_A", "rho_J", "rho_Jraw")


def resolve_run(run: str) -> Path:
    p = Path(run)
    if p.is_dir():
        for name in ("model.npz", "model.pt"):
            if (p / name).is_file():
                return p / name
    return p


def pole_angle(env_id: str, obs: np.ndarray) -> np.ndarray:
    """θ (rad, 0 upright) of each observation row: Pendulum's from (cos θ, sin θ, θ̇), CartPole's is obs[:, 2]."""
    name = env_id.lower()
    if "pendulum" in name:
        return np.arctan2(obs[:, 1], obs[:, 0])
    if "cartpole" in name:
        return obs[:, 2]
    raise ValueError(f"phase_report: no pole angle for {env_id!r} (Pendulum or CartPole)")


def phase_stats(model, env_id: str, seeds) -> dict:
    pole_angle(env_id, np.zeros((1, 4)))  # refuse an environment without phases before running episodes
    env = make_env(env_id)
    per = {ph: {k: [] for k in READOUTS + ("gap",)} for ph in ("swing-up", "upright")}
    returns, never = [], 0
    for s in seeds:
        ep = run_episode(model, env, s)
        returns.append(ep["return"])
        obs = ep["observations"][:-1]
        prev = ep["prev_actions"]
        theta = pole_angle(env_id, obs)
        hit = np.flatnonzero(np.abs(theta) < UPRIGHT)
        t_up = int(hit[0]) if hit.size else len(obs)
        never += int(not hit.size)
        k = model.evaluate(obs, prev)
        vals = {"rho_IA": k.spectral_radius, "rho_A": k.spectral_radius_a, "rho_J": k.action_spectral_radius,
                "rho_Jraw": k.raw_action_spectral_radius, "gap": k.manifold_gap}
        for name, v in vals.items():
            per["swing-up"][name].append(v[:t_up])
            per["upright"][name].append(v[t_up:])
    out = {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
           "episodes_never_upright": never, "phases": {}}
    for ph, d in per.items():
        row = {"steps": int(sum(len(x) for x in d["rho_A"]))}
        for name, chunks in d.items():
            v = np.concatenate(chunks)
            row[name] = {"mean": float(v.mean()) if v.size else None,
                         "median": float(np.median(v)) if v.size else None,
                         "frac_below_1": float((v < 1).mean()) if v.size else None,
                         "frac_above_1": float((v > 1).mean()) if v.size else None}
        out["phases"][ph] = row
    return out


def robustness(model, env_id: str, seeds, changes: list[str]) -> dict:
    res = {}
    for ch in ["nominal"] + changes:
        env = make_env(env_id, **({} if ch == "nominal" else parse_env_kwargs(ch)))
        r = [run_episode(model, env, s)["return"] for s in seeds]
        res[ch] = {"mean": float(np.mean(r)), "std": float(np.std(r))}
    return res


def picture(st: dict, name: str) -> tuple[float, float]:
    """(fraction of upright steps below 1, fraction of swing-up steps above 1) of one readout."""
    return st["phases"]["upright"][name]["frac_below_1"], st["phases"]["swing-up"][name]["frac_above_1"]


def summarise(runs: list[dict]) -> dict:
    """Compute the mean and std over a variant's runs of every scalar the table shows."""
    def agg(vals):
        v = np.array([x for x in vals if x is not None], dtype=float)
        return {"mean": float(v.mean()) if v.size else None, "std": float(v.std()) if v.size else None,
                "n": int(v.size)}
    s = {"return": agg([r["phase"]["return_mean"] for r in runs]),
         "gap_median_upright": agg([r["phase"]["phases"]["upright"]["gap"]["median"] for r in runs]),
         "gap_median_swingup": agg([r["phase"]["phases"]["swing-up"]["gap"]["median"] for r in runs])}
    for name in READOUTS:
        s[f"{name}_upright_below1"] = agg([picture(r["phase"], name)[0] for r in runs])
        s[f"{name}_swingup_above1"] = agg([picture(r["phase"], name)[1] for r in runs])
    for ch in runs[0].get("robust", {}):
        s[f"robust_{ch}"] = agg([r["robust"][ch]["mean"] for r in runs])
    return s


def fmt(a: dict, pct: bool = False) -> str:
    if a["mean"] is None:
        return "–"
    if pct:
        return f"{100 * a['mean']:.0f}% ± {100 * a['std']:.0f}"
    return f"{a['mean']:.1f} ± {a['std']:.1f}"


def markdown(variants: dict, changes: list[str]) -> str:
    lines = ["| variant | runs | return | " + " | ".join(f"{n} up<1 / sw>1" for n in READOUTS)
             + " | gap median up / sw | " + " | ".join(changes) + " |",
             "|---" * (4 + len(READOUTS) + len(changes)) + "|"]
    for name, v in variants.items():
        s = v["summary"]
        cells = [f"{fmt(s[f'{n}_upright_below1'], True)} / {fmt(s[f'{n}_swingup_above1'], True)}" for n in READOUTS]
        gap = " / ".join("–" if g["mean"] is None else f"{g['mean']:.3f}"
                         for g in (s["gap_median_upright"], s["gap_median_swingup"]))
        rob = [fmt(s[f"robust_{c}"]) if f"robust_{c}" in s else "–" for c in changes]
        lines.append(f"| {name} | {len(v['runs'])} | {fmt(s['return'])} | " + " | ".join(cells) + f" | {gap} | "
                     + " | ".join(rob) + " |")
    lines += ["", "Per run:", "",
              "| variant | run | model_id | return | " + " | ".join(f"{n} up<1 / sw>1" for n in READOUTS)
              + " | " + " | ".join(["nominal"] + changes) + " |", "|---" * (5 + len(READOUTS) + 1 + len(changes)) + "|"]
    for name, v in variants.items():
        for r in v["runs"]:
            cells = [" / ".join("–" if x is None else f"{100 * x:.0f}%" for x in picture(r["phase"], n))
                     for n in READOUTS]
            rob = [f"{r['robust'][c]['mean']:.1f}" for c in ["nominal"] + changes] if r.get("robust") else []
            lines.append(f"| {name} | {r['run']} | {r['model_id']} | {r['phase']['return_mean']:.1f} | "
                         + " | ".join(cells) + " | " + " | ".join(rob) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variant", action="append", required=True, metavar="NAME=RUN[,RUN...]")
    p.add_argument("--seeds", default="0-99", help="phase and return seeds")
    p.add_argument("--robust", action="append", default=[], metavar="KEY=VALUE", help="e.g. g=12 (repeatable)")
    p.add_argument("--robust-seeds", default="0-29")
    p.add_argument("--env", default="salsa/Pendulum-v0")
    p.add_argument("--out", default="bench/results/phase_report")
    a = p.parse_args(argv)
    t0 = time.time()
    seeds, rseeds = parse_seeds(a.seeds), parse_seeds(a.robust_seeds)
    variants = {}
    for spec in a.variant:
        name, _, runs = spec.partition("=")
        rows = []
        for run in runs.split(","):
            path = resolve_run(run)
            model = load_model(path)
            row = {"run": run, "model": str(path), "model_id": model.model_id,
                   "phase": phase_stats(model, a.env, seeds)}
            if a.robust:
                row["robust"] = robustness(model, a.env, rseeds, a.robust)
            rows.append(row)
            print(f"{name}: {run} return {row['phase']['return_mean']:.1f}", flush=True)
        variants[name] = {"runs": rows, "summary": summarise(rows)}
    cmd = "python bench/phase_report.py " + " ".join(shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    md = markdown(variants, a.robust)
    print(md)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"command": cmd, "seeds": a.seeds, "robust_seeds": a.robust_seeds,
                                                    "upright_threshold_rad": UPRIGHT, "variants": variants,
                                                    "wall_s": time.time() - t0}, indent=1))
    out.with_suffix(".md").write_text(f"Command: `{cmd}`\n\nUpright = from the first step with |θ| < {UPRIGHT} rad "
                                      f"on; deterministic episodes, seeds {a.seeds}; robustness on seeds "
                                      f"{a.robust_seeds}. Cells: mean ± std over the variant's training seeds.\n\n"
                                      + md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
