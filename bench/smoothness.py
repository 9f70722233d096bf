# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Smoothness of shipped (or given) SALSA models: mean |a_t - a_{t-1}| per step in steady operation, beside the return.

    python bench/smoothness.py [--model PATH ...] [--seeds 0-99] [--robust g=12 --robust m=1.4]
        [--robust-seeds 0-99] [--out results/pendulum_smooth/smoothness_0-99]

Default models: every salsa_ros/models/*.npz. Deterministic episodes (salsa_ros.tools.evaluate.run_episode,
the loaded model file in float64) on each model's own env. Steady operation:
  Pendulum (env id contains "Pendulum"): steps 150-199 of each episode on which the pole is upright,
    |theta_t| < 0.5 rad (issue 26's window; results/pendulum_smooth/selection_rule.txt);
  any other env: the second half of each episode (steps T//2 .. T-1).
|Δa| is per action dimension; figures are the mean over the steady steps and dimensions, in env units and as a
share of the half-range (high - low) / 2, with the standard deviation over those steps and the share of
sign reversals of Δa between consecutive steady steps (the monitor's chatter measure, without its deadband).
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robustness import write_report  # noqa: E402  (bench/ is the script's directory)
from salsa_ros.tools.evaluate import parse_env_kwargs, parse_seeds, run_episode  # noqa: E402

UPRIGHT_RAD = 0.5
PENDULUM_WINDOW = (150, 200)


def steady_mask(env_id: str, observations: np.ndarray, length: int) -> np.ndarray:
    """Boolean (T,) mask of the steady steps t (Δa_t = a_t - a_{t-1} counted there); t >= 1."""
    t = np.arange(length)
    if "pendulum" in env_id.lower():
        theta = np.arctan2(observations[:length, 1], observations[:length, 0])  # the state the action answered
        return (t >= PENDULUM_WINDOW[0]) & (t < PENDULUM_WINDOW[1]) & (np.abs(theta) < UPRIGHT_RAD) & (t >= 1)
    return (t >= length // 2) & (t >= 1)


def episode_steps(env_id: str, ep: dict) -> tuple[np.ndarray, np.ndarray, int]:
    """(|Δa| at the steady steps (k, m), sign-reversal flags between consecutive steady steps, window size)."""
    a = ep["actions"]
    da = a - ep["prev_actions"]  # a_t - a_{t-1}; the first row is against the reset action, masked out
    mask = steady_mask(env_id, ep["observations"], ep["length"])
    pair = mask[1:] & mask[:-1]
    rev = (da[1:] * da[:-1] < 0)[pair]
    t = np.arange(ep["length"])
    if "pendulum" in env_id.lower():
        window = int(np.sum((t >= PENDULUM_WINDOW[0]) & (t < PENDULUM_WINDOW[1])))
    else:
        window = ep["length"] - max(1, ep["length"] // 2)
    return np.abs(da[mask]), rev, window


def measure(model, env_id: str, seeds, env_kwargs=None, keep=False) -> dict:
    from salsa_ros.tools.envs import make_env
    env = make_env(env_id, **(env_kwargs or {}))
    half = (np.asarray(env.action_space.high, float) - np.asarray(env.action_space.low, float)) / 2
    returns, steps, revs, per_ep, n_steady, n_window = [], [], [], [], 0, 0
    try:
        for s in seeds:
            ep = run_episode(model, env, int(s))
            returns.append(ep["return"])
            d, r, w = episode_steps(env_id, ep)
            steps.append(d)
            revs.append(r)
            per_ep.append(float(d.mean()) if d.size else float("nan"))
            n_steady += len(d)
            n_window += w
    finally:
        env.close()
    d = np.concatenate(steps) if steps else np.zeros((0, len(half)))
    r = np.concatenate(revs) if revs else np.zeros((0, len(half)), bool)
    out = {"env_id": env_id, "env_kwargs": dict(env_kwargs or {}), "seeds": [int(s) for s in seeds],
           "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)), "returns": returns,
           "steady_steps": int(n_steady), "steady_share": float(n_steady / max(1, n_window)),
           "da_mean": float(d.mean()) if d.size else float("nan"),
           "da_std": float(d.std()) if d.size else float("nan"),
           "da_p95": float(np.percentile(d, 95)) if d.size else float("nan"),
           "da_mean_half_range": float((d / half).mean()) if d.size else float("nan"),
           "sign_reversal_share": float(r.mean()) if r.size else float("nan"),
           "da_episode_means": per_ep}
    return out


def main(argv=None) -> int:
    from salsa_ros import load_model
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", action="append", default=[], help="model file (default: every salsa_ros/models/*.npz)")
    p.add_argument("--seeds", default="0-99")
    p.add_argument("--robust", action="append", default=[], help="e.g. g=12 (Pendulum models only)")
    p.add_argument("--robust-seeds", default=None, help="default: --seeds")
    p.add_argument("--out", default="results/pendulum_smooth/smoothness")
    a = p.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    paths = a.model or sorted(str(x.relative_to(root)) for x in (root / "salsa_ros/models").glob("*.npz"))
    seeds = parse_seeds(a.seeds)
    rseeds = parse_seeds(a.robust_seeds) if a.robust_seeds else seeds
    t0 = time.time()
    rows = {}
    try:
        from tqdm import tqdm
        it = tqdm(paths, desc="models", unit="model", file=sys.stderr)
    except ImportError:  # pragma: no cover
        it = paths
    for path in it:
        m = load_model(path)
        env_id = m.metadata["env_id"]
        t = time.time()
        row = {"model_id": m.model_id, "nominal": measure(m, env_id, seeds)}
        if "pendulum" in env_id.lower():
            for ch in a.robust:
                row[ch] = measure(m, env_id, rseeds, parse_env_kwargs(ch))
        row["wall_s"] = time.time() - t
        rows[path] = row
        n = row["nominal"]
        print(f"{path}: return {n['return_mean']:.1f} ± {n['return_std']:.1f}, |Δa| {n['da_mean']:.3f} ± "
              f"{n['da_std']:.3f} ({n['da_mean_half_range']:.3f} of the half-range), reversals "
              f"{n['sign_reversal_share']:.2f}, steady {n['steady_share']:.2f} " +
              " ".join(f"{ch} {row[ch]['return_mean']:.1f}" for ch in a.robust if ch in row),
              file=sys.stderr, flush=True)
    cmd = "python bench/smoothness.py " + " ".join(shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    robust = [ch for ch in a.robust]
    lines = [f"Command: `{cmd}` ({time.time() - t0:.0f} s)", "",
             f"Deterministic episodes, nominal physics on seeds {a.seeds}" +
             (f", {', '.join(robust)} (whole episode) on seeds {a.robust_seeds or a.seeds} (Pendulum models)"
              if robust else "")
             + ". |Δa| = |a_t - a_{t-1}| per step and action dimension in steady operation (Pendulum: upright steps of "
             "150-199; others: second halves), mean ± std over those steps, env units and share of the half-range; "
             "reversals: share of consecutive steady steps whose Δa changes sign.", "",
             "| model | model_id | return | " + "".join(f"{ch} | " for ch in robust) +
             "mean abs Δa | share of half-range | p95 | reversals | steady share |",
             "|---" * (8 + len(robust)) + "|"]
    for path, r in rows.items():
        n = r["nominal"]
        cells = [f"{n['return_mean']:.1f} ± {n['return_std']:.1f}"] + \
                [f"{r[ch]['return_mean']:.1f} ± {r[ch]['return_std']:.1f}" if ch in r else "-" for ch in robust] + \
                [f"{n['da_mean']:.3f} ± {n['da_std']:.3f}", f"{n['da_mean_half_range']:.3f}", f"{n['da_p95']:.3f}",
                 f"{n['sign_reversal_share']:.2f}", f"{n['steady_share']:.2f}"]
        lines.append(f"| {Path(path).name} | {r['model_id']} | " + " | ".join(cells) + " |")
    write_report(a.out, "\n".join(lines) + "\n", {"command": cmd, "rows": rows, "wall_s": time.time() - t0})
    return 0


if __name__ == "__main__":
    sys.exit(main())
