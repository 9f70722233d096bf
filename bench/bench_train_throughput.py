# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Training throughput: SALSA-TD3 against plain SB3 TD3, measured in one run.

    python bench/bench_train_throughput.py [--env salsa/Pendulum-v0] [--steps 3000] [--rounds 4]
                                           [--out bench/results/train_throughput.json]

Both use the same environment, critic sizes, actor hidden sizes (the SALSA
latent-dynamics network N has the plain actor's hidden layers), batch size,
buffer and hyperparameters; the SALSA one runs on the PrevActionWrapper'd env
(its cost is part of SALSA's). After ``learning_starts`` random steps each,
the two train in alternating chunks (``--rounds`` chunks of ``--steps``/rounds
each), so load from other processes on a shared machine hits both alike.
The figure is training steps per second during learning; the ratio is
SALSA / plain (1.0 = no cost).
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

from stable_baselines3 import TD3  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise  # noqa: E402

from salsa_ros.tools.train import (TrainConfig, build_algo, make_raw_env, make_wrapped_env,  # noqa: E402
                                   salsa_config_for, train_autoencoder)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="salsa/Pendulum-v0")
    p.add_argument("--steps", type=int, default=3000, help="learning steps per algorithm")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--manifold-penalty", type=float, default=10.0,
                   help="SALSA actor regulariser (shipped Pendulum: 10)")
    p.add_argument("--spectral-penalty", type=float, default=0.5,
                   help="SALSA actor regulariser (shipped Pendulum: 0.5)")
    p.add_argument("--out", default="bench/results/train_throughput.json")
    a = p.parse_args(argv)
    cfg = TrainConfig.from_dict(dict(env_id=a.env, learning_starts=a.learning_starts, ae_steps=200,
                                     eval_freq=0, progress_bar=False,
                                     manifold_penalty=a.manifold_penalty, spectral_penalty=a.spectral_penalty))
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    ae, _ = train_autoencoder(cfg, scfg, log=lambda *_: None)
    salsa = build_algo(cfg, make_wrapped_env(cfg, scfg.reset_action), scfg, ae)
    m = scfg.action_dim
    plain = TD3("MlpPolicy", make_raw_env(cfg.env_id), learning_rate=cfg.learning_rate,
                buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts, batch_size=cfg.batch_size,
                gamma=cfg.gamma, tau=cfg.tau, policy_delay=cfg.policy_delay, seed=cfg.seed, device="cpu",
                action_noise=NormalActionNoise(np.zeros(m), cfg.action_noise * np.ones(m)),
                policy_kwargs=dict(net_arch=dict(pi=list(cfg.actor), qf=list(cfg.critic))))
    for mdl in (salsa, plain):
        mdl.learn(cfg.learning_starts)  # fill the buffer with random steps (not timed)
    chunk = a.steps // a.rounds
    t = {"salsa": 0.0, "plain": 0.0}
    for _ in range(a.rounds):
        for name, mdl in (("plain", plain), ("salsa", salsa)):
            t0 = time.perf_counter()
            mdl.learn(chunk, reset_num_timesteps=False)
            t[name] += time.perf_counter() - t0
    sps = {k: chunk * a.rounds / v for k, v in t.items()}
    ratio = sps["salsa"] / sps["plain"]
    cmd = "python bench/bench_train_throughput.py " + " ".join(sys.argv[1:] if argv is None else argv)
    res = {"command": cmd, "env": a.env, "learning_steps_each": chunk * a.rounds, "rounds": a.rounds,
           "actor_hidden": cfg.actor, "critic_hidden": cfg.critic, "batch_size": cfg.batch_size,
           "steps_per_s": sps, "manifold_penalty": a.manifold_penalty, "spectral_penalty": a.spectral_penalty,
           "ratio_salsa_over_plain": ratio, "torch_threads": 1}
    print(cmd)
    print(f"plain TD3: {sps['plain']:.1f} steps/s, SALSA-TD3: {sps['salsa']:.1f} steps/s, "
          f"ratio {ratio:.2f} (target >= 0.8)")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
