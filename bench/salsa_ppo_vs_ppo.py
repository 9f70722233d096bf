# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""SALSA-PPO against plain SB3 PPO: the same environment, steps, seeds and evaluation seeds.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/salsa_ppo_vs_ppo.py \
        --config config/train/pendulum_ppo.yaml --seeds 0,1,2 --steps 100000 --out runs/ppo_pendulum

Per training seed: ``salsa-train --config CONFIG --seed S --steps N`` (SALSA-PPO, the model file's
100-seed evaluation) and :func:`salsa_ros.tools.sb3_salsa_ppo.train_plain_ppo` with the RL Zoo
hyperparameters given by --zoo (default: Pendulum-v1's, gSDE on as in the zoo; --no-sde for the
ablation with SB3's state-independent log std, the SALSA actor's parametrisation), evaluated on the same
seeds 0-99. Writes OUT/results.json and prints a markdown table (mean of each run's 100-episode mean,
spread over training seeds). Runs already finished (their result file exists) are read, not retrained.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(REPO / "config/train/pendulum_ppo.yaml"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--zoo", default="pendulum", choices=["pendulum", "humanoid"],
                    help="plain PPO's hyperparameters: PPO_ZOO_PENDULUM or PPO_HUMANOID (sb3_salsa_ppo)")
    ap.add_argument("--no-sde", action="store_true", help="plain PPO without gSDE")
    ap.add_argument("--out", default="runs/ppo_pendulum")
    a = ap.parse_args(argv)
    from salsa_ros import load_model
    from salsa_ros.tools.sb3_salsa_ppo import PPO_HUMANOID, PPO_ZOO_PENDULUM, train_plain_ppo
    from salsa_ros.tools.train import load_config, train
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in a.seeds.split(",")]
    zoo = dict(PPO_ZOO_PENDULUM if a.zoo == "pendulum" else PPO_HUMANOID)
    if a.no_sde:
        zoo.pop("use_sde", None), zoo.pop("sde_sample_freq", None)
    cfg0 = load_config(a.config, {})
    rows = {"salsa_ppo": [], "ppo": []}
    for s in seeds:
        run = out / f"salsa_s{s}"
        if not (run / "model.npz").exists() or "evaluation" not in load_model(run / "model.npz").metadata["provenance"]:
            cmd = f"salsa-train --config {a.config} --seed {s} --steps {a.steps} --out {run} --no-progress"
            train(load_config(a.config, {"seed": s, "steps": a.steps, "out": str(run), "progress_bar": False}),
                  command=cmd)
        prov = load_model(run / "model.npz").metadata["provenance"]
        rows["salsa_ppo"].append({"seed": s, "mean": prov["evaluation"]["mean"], "std": prov["evaluation"]["std"],
                                  "train_wall_s": prov["train_wall_s"], "steps_per_s": prov["env_steps_per_s"]})
        base = out / f"ppo{'_nosde' if a.no_sde else ''}_s{s}.zip"
        if not base.with_suffix(".json").exists():
            train_plain_ppo(cfg0.env_id, s, a.steps, base, zoo, cfg0.env_kwargs)
        rec = json.loads(base.with_suffix(".json").read_text())
        rows["ppo"].append({"seed": s, "mean": rec["evaluation"]["mean"], "std": rec["evaluation"]["std"],
                            "train_wall_s": rec["train_wall_s"], "steps_per_s": rec["env_steps_per_s"]})
    machine = f"{platform.machine()} cpus={os.cpu_count()} torch threads 1"
    print(f"| {cfg0.env_id}, {a.steps} steps | " + " | ".join(f"seed {s}" for s in seeds) +
          " | mean ± sd over seeds | env steps/s |")
    print("|---|" + "---|" * (len(seeds) + 2))
    for name, rs in rows.items():
        means = [r["mean"] for r in rs]
        print(f"| {name} | " + " | ".join(f"{m:.1f}" for m in means) +
              f" | {np.mean(means):.1f} ± {np.std(means):.1f} | {np.mean([r['steps_per_s'] for r in rs]):.0f} |")
    (out / "results.json").write_text(json.dumps({"command": " ".join(sys.argv), "machine": machine,
                                                  "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                  "zoo": zoo, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
