# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Thresholds of the rho_persistence detector for a model without an early-warning calibration.

The monitor's built-in detector raises when rho(I + A_t) stays above ``raise_threshold`` for
``raise_steps`` consecutive steps. For a model with no fault scenarios to calibrate on (the shipped
LunarLander model), this script sets the threshold from nominal closed-loop episodes and checks it
on held-out ones:

- calibration seeds: run the model, keep the *nominal* episodes (return >= --nominal-return and not
  failed: the last reward is not --fail-reward, -100 for LunarLander's crash and BipedalWalker's fall),
  and take the largest ``raise_steps``-step-sustained
  rho(I + A) over them (the max over t of min rho over t..t+k-1). The raise threshold is that value
  rounded up to two decimals; the clear threshold is the 95th percentile of their per-step rho,
  rounded up to --clear-round.
- held-out seeds: the shipped detector (``RiskFlag``) with those thresholds runs over every episode,
  nominal or not; the output counts the episodes in which it rose.

With --raise-threshold the held-out check uses the given thresholds (a config's, calibrated elsewhere).
This says how often nominal behaviour raises the flag, not whether the flag predicts failures.

    python bench/rho_thresholds.py salsa_ros/models/lunarlander_h3.npz --calibration 2000-2019 \
        --held-out 3000-3099 --out results/lunarlander_h3_seeds/thresholds.json
    python bench/rho_thresholds.py salsa_ros/models/cartpole_h3.npz --raise-steps 2 --clear-steps 5 \
        --nominal-return 999 --fail-reward none --raise-threshold 1.0685 \
        --out bench/results/cartpole_config_thresholds.json
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime.risk import RiskConfig, RiskFlag  # noqa: E402
from salsa_ros.tools.evaluate import evaluate_policy, parse_seeds  # noqa: E402

FAIL_REWARD = -100.0  # the last reward when LunarLander crashes and when BipedalWalker falls


def episode_rho(model, ep) -> np.ndarray:
    """rho(I + A_t) at every step of an episode, batched over t (the kernel the monitor runs)."""
    return model.evaluate(ep["observations"][:-1], ep["prev_actions"], diagnostics=False).spectral_radius


def sustained(rho: np.ndarray, k: int) -> float | None:
    """Return the largest level held for k consecutive steps, max over t of min(rho[t:t+k]); None if shorter."""
    if len(rho) < k:
        return None
    return float(np.lib.stride_tricks.sliding_window_view(rho, k).min(axis=1).max())


def run(model, env_id, seeds, fail_reward):
    res = evaluate_policy(model, env_id, seeds, keep_episodes=True)
    return [{"seed": ep["seed"], "return": ep["return"], "length": ep["length"],
             "failed": fail_reward is not None and bool(ep["rewards"][-1] == fail_reward),
             "rho": episode_rho(model, ep)}
            for ep in res["episodes"]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("--env", default=None, help="env id (default: the model's)")
    ap.add_argument("--calibration", default="2000-2019")
    ap.add_argument("--held-out", default="3000-3099")
    ap.add_argument("--raise-steps", type=int, default=3)
    ap.add_argument("--clear-steps", type=int, default=25)
    ap.add_argument("--nominal-return", type=float, default=200.0)
    ap.add_argument("--clear-round", type=float, default=0.05)
    ap.add_argument("--fail-reward", default=str(FAIL_REWARD),
                    help="an episode whose last reward is this failed (LunarLander's crash, BipedalWalker's fall: "
                         "-100); 'none' for an env without one")
    ap.add_argument("--raise-threshold", type=float, default=None,
                    help="check these thresholds on the held-out seeds instead of the calibrated ones "
                         "(e.g. a config's, calibrated elsewhere); the calibration is still reported")
    ap.add_argument("--clear-threshold", type=float, default=None)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    m = load_model(a.model)
    env_id = a.env or m.metadata["env_id"]
    k = a.raise_steps
    fail = None if a.fail_reward.lower() == "none" else float(a.fail_reward)

    cal = run(m, env_id, parse_seeds(a.calibration), fail)
    nominal = [e for e in cal if e["return"] >= a.nominal_return and not e["failed"] and len(e["rho"]) >= k]
    if not nominal:
        raise SystemExit(f"no nominal episode (of at least {k} steps) among the calibration seeds")
    top = max(nominal, key=lambda e: sustained(e["rho"], k))
    level = sustained(top["rho"], k)
    raise_thr = math.ceil(level * 100 + 1e-9) / 100
    steps = np.concatenate([e["rho"] for e in nominal])
    q95 = float(np.quantile(steps, 0.95))
    clear_thr = min(raise_thr, math.ceil(q95 / a.clear_round - 1e-9) * a.clear_round)

    given = a.raise_threshold is not None
    if given:
        raise_thr = a.raise_threshold
        clear_thr = a.clear_threshold if a.clear_threshold is not None else raise_thr
    held = run(m, env_id, parse_seeds(a.held_out), fail)
    cfg = RiskConfig(raise_thr, round(clear_thr, 4), k, a.clear_steps)
    rows = []
    for e in held:
        flag = RiskFlag(cfg)
        flags = flag.run(e["rho"])
        first = flags.index(True) if any(flags) else None
        level_e = sustained(e["rho"], k)
        rows.append({"seed": e["seed"], "return": round(e["return"], 2), "failed": e["failed"],
                     "raised": flag.raised_count, "first_raise_step": first, "length": e["length"],
                     "sustained_rho": None if level_e is None else round(level_e, 4)})
    held_nominal = [r for r in rows if r["return"] >= a.nominal_return and not r["failed"]]
    out = {
        "command": "python bench/rho_thresholds.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "model": a.model, "model_id": m.model_id, "env_id": env_id,
        "nominal": f"return >= {a.nominal_return}"
                   + ("" if fail is None else f" and not failed (last reward != {fail})"),
        "calibration": {"seeds": a.calibration, "n_episodes": len(cal), "nominal": len(nominal),
                        f"max_{k}_step_sustained_rho": round(level, 4), "at_seed": top["seed"],
                        "nominal_step_rho_median": round(float(np.median(steps)), 4),
                        "nominal_step_rho_q95": round(q95, 4),
                        "nominal_step_rho_max": round(float(steps.max()), 4)},
        "thresholds": {"raise_threshold": raise_thr, "clear_threshold": round(clear_thr, 4),
                       "raise_steps": k, "clear_steps": a.clear_steps,
                       "source": "given (--raise-threshold)" if given else "calibration above"},
        "held_out": {"seeds": a.held_out, "n_episodes": len(rows),
                     "episodes_raised": sum(r["raised"] > 0 for r in rows),
                     "nominal": len(held_nominal),
                     "nominal_raised": sum(r["raised"] > 0 for r in held_nominal),
                     "failures": sum(r["failed"] for r in rows),
                     "failures_raised": sum(r["failed"] and r["raised"] > 0 for r in rows),
                     f"max_{k}_step_sustained_rho": max((r["sustained_rho"] for r in rows
                                                         if r["sustained_rho"] is not None), default=None),
                     "mean_return": round(float(np.mean([r["return"] for r in rows])), 2),
                     "episodes": rows},
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    c, t, h = out["calibration"], out["thresholds"], out["held_out"]
    print(f"{m.model_id}: {c['nominal']}/{c['n_episodes']} nominal calibration episodes, largest {k}-step-sustained "
          f"rho {c[f'max_{k}_step_sustained_rho']} (seed {c['at_seed']}), step q95 {c['nominal_step_rho_q95']}; "
          f"{'given' if given else 'calibrated'}: "
          f"raise {t['raise_threshold']} clear {t['clear_threshold']}; held out: {h['episodes_raised']} of "
          f"{h['n_episodes']} episodes raised ({h['nominal_raised']} of {h['nominal']} nominal, "
          f"{h['failures_raised']} of {h['failures']} failed episodes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
