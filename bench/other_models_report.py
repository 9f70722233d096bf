# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Readouts and robustness of the shipped CartPole and LunarLander-hover models, and the hover crash figure.

    python bench/other_models_report.py [--seeds 0-29] [--out bench/results/other_models]

CartPole (`cartpole_h3.npz`, a balancing task: there is no swing-up phase): the share of steps with
each readout below 1 on nominal episodes, and the return with changed physics (pole mass x2, pole
half-length x1.5, force x0.7) on the same seeds.

LunarLander hover (`lunarlander_hover_h4.npz`): the paper's hovering figure asks whether regions with
rho > 1 come before a crash. Episodes of the early-warning scenario `lander_main_engine_cut` (main
engine off from a random onset; salsa_ros.tools.ew_scenarios.simulate_lander, test seeds fixed here:
900000 + seed) are aligned on their crash step; the figure shows each readout's share above 1 at
every step before the crash, against nominal hovering (`lander_nominal`, same seeds). Readouts as in
bench/phase_report.py (rho(I+A), rho(A), rho(J)).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools.envs import make_env  # noqa: E402
from salsa_ros.tools.evaluate import parse_seeds, run_episode  # noqa: E402

READOUTS = {"rho_IA": "spectral_radius", "rho_A": "spectral_radius_a", "rho_J": "action_spectral_radius"}


def readouts(model, obs, prev) -> dict:
    k = model.evaluate(obs, prev)
    return {name: getattr(k, field) for name, field in READOUTS.items()} | {"gap": k.manifold_gap}


def cartpole(seeds) -> dict:
    m = load_model(REPO / "salsa_ros" / "models" / "cartpole_h3.npz")
    env_id = m.metadata["env_id"]
    out = {"model_id": m.model_id, "robust": {}}
    vals = {k: [] for k in list(READOUTS) + ["gap"]}
    changes = {"nominal": {}, "masspole x2": {"masspole": 0.2}, "length x1.5": {"length": 0.75},
               "force x0.7": {"force_mag": 7.0}}
    for name, ch in changes.items():
        env = make_env(env_id)
        rets = []
        for s in seeds:
            ep = _episode_with_params(m, env, int(s), ch)
            rets.append(ep["return"])
            if name == "nominal":
                obs = ep["observations"][:-1]
                prev = ep["prev_actions"]
                for k, v in readouts(m, obs, prev).items():
                    vals[k].append(v)
        out["robust"][name] = {"mean": float(np.mean(rets)), "std": float(np.std(rets))}
    out["readouts"] = {k: {"frac_below_1": float((np.concatenate(v) < 1).mean()),
                           "median": float(np.median(np.concatenate(v)))} for k, v in vals.items()}
    return out


def _episode_with_params(model, env, seed, params):
    """run_episode with physics changed right after the seeded reset (ContinuousCartPole.set_params)."""
    base = env.unwrapped
    orig_reset = base.reset

    def reset(*a, **k):
        r = orig_reset(*a, **k)
        if params:
            base.set_params(**params)
        return r
    base.reset = reset
    try:
        return run_episode(model, env, seed)
    finally:
        base.reset = orig_reset


def hover(seeds, out_png: Path) -> dict:
    from salsa_ros.tools import ew_scenarios as S  # noqa: N812
    m = load_model(REPO / "salsa_ros" / "models" / "lunarlander_hover_h4.npz")
    seeds = 900000 + np.asarray(seeds)
    res = {"model_id": m.model_id}
    before = 100  # steps (2 s) before the crash
    crash = S.simulate_lander("lander_main_engine_cut", m, seeds)
    nom = S.simulate_lander("lander_nominal", m, seeds)
    fr = {k: np.zeros(before) for k in READOUTS}
    cnt = np.zeros(before)
    n_events = 0
    for i in range(len(seeds)):
        tf = int(crash.t_fail[i])
        if tf < 0 or not crash.valid[i]:
            continue
        n_events += 1
        r = readouts(m, crash.obs[i, :tf], crash.prev_action[i, :tf])
        for j in range(1, before + 1):
            t = tf - j
            if t < max(0, int(crash.t_onset[i])):
                continue
            cnt[before - j] += 1
            for k in READOUTS:
                fr[k][before - j] += r[k][t] > 1
    nominal = {}
    for k in READOUTS:
        vals = []
        for i in range(len(seeds)):
            if nom.valid[i] and nom.t_fail[i] < 0:
                vals.append(readouts(m, nom.obs[i, S.LANDER_WINDOW_START:],
                                     nom.prev_action[i, S.LANDER_WINDOW_START:])[k])
        nominal[k] = float((np.concatenate(vals) > 1).mean()) if vals else float("nan")
    with np.errstate(invalid="ignore"):
        share = {k: (fr[k] / cnt) for k in READOUTS}
    res.update({"events": n_events, "nominal_share_above_1": nominal,
                "share_above_1_last_0.5s": {k: float(np.nansum(fr[k][-25:]) / max(cnt[-25:].sum(), 1))
                                            for k in READOUTS},
                "share_above_1_1to2s_before": {k: float(np.nansum(fr[k][:50]) / max(cnt[:50].sum(), 1))
                                               for k in READOUTS}})
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    t = (np.arange(before) - before) * S.LANDER_DT
    for k, lab in (("rho_IA", "ρ(I+A)"), ("rho_A", "ρ(A)"), ("rho_J", "ρ(J)")):
        line, = ax.plot(t, share[k], label=f"{lab} > 1 before a crash")
        ax.axhline(nominal[k], color=line.get_color(), ls=":", lw=1, label=f"{lab} > 1, nominal hover")
    ax.set_xlabel("time before the crash, s (main engine off from a random onset)")
    ax.set_ylabel("share of episodes")
    ax.set_title(f"LunarLander hover (model {m.model_id}): readouts above 1 before {n_events} crashes")
    ax.legend(fontsize=7)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0-29")
    p.add_argument("--out", default="bench/results/other_models")
    a = p.parse_args(argv)
    t0 = time.time()
    seeds = parse_seeds(a.seeds)
    out = Path(a.out)
    res = {"command": "python bench/other_models_report.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:])),
           "cartpole": cartpole(seeds), "hover": hover(seeds, out.with_name(out.name + "_hover.png"))}
    res["wall_s"] = time.time() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
