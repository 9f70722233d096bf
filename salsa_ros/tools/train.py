# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Train a SALSA controller: autoencoder pretraining, then actor-critic (SB3).

    salsa-train --config config/train/pendulum.yaml [--algo td3|ddpg|sac|ppo] [--steps N]
                [--seed S] [--latent-dim H] [--manifold-penalty L] [--out runs/NAME] [--resume]
    salsa-train --env my_envs:PointMass-v0 [--steps N] ... --out runs/NAME   # any environment

``--env`` names any environment (a registered id or ``module:Id``, see
salsa_ros.tools.envs.resolve_env_id) and overrides a config's ``env_id``. Without
``--config`` the run uses the generic recipe: every TrainConfig default plus
``GENERIC_RECIPE`` (the manifold condition the shipped configs use). The recipe and
when to change it: docs/own_system.md.

Stage 1 trains the action autoencoder on uniform actions and reports its grid
reconstruction MSE and the zero-latent check. Stage 2 runs SB3 TD3/DDPG/SAC
with the SALSA actor (salsa_ros.tools.sb3_salsa) on the environment wrapped so that
the observation carries the previous executed action.

The run directory holds ``config.yaml`` (the resolved configuration),
``ae.json`` (stage-1 figures), ``progress.csv`` (SB3 losses and the periodic
evaluation), ``monitor.csv`` (training episode returns), ``checkpoints/``
(SB3 zip plus replay buffer, for ``--resume``), ``model.npz`` (the final
salsa_ros model file) and ``best.npz`` (the best periodic evaluation).
"""
from __future__ import annotations

import argparse
import json
import random
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import yaml

from salsa_ros import save_model
# run-folder helpers, shared with salsa-eval baseline (which imports them from checkpoints, not from here)
from salsa_ros.tools.checkpoints import latest_checkpoint, log_progress_to, read_progress, replay_buffer_of
from salsa_ros.tools.cli import checked_env_id, fail
from salsa_ros.tools.model import SalsaConfig, SalsaNet, check_zero_latent, pretrain_autoencoder


@dataclass
class TrainConfig:
    """Everything one training run needs; each field is settable from the YAML file."""

    env_id: str = "Pendulum-v1"
    """Gymnasium id (``salsa/...`` ids are registered by salsa_ros.tools.envs)."""
    env_kwargs: dict = field(default_factory=dict)
    """Keyword arguments for the environment."""
    algo: str = "td3"
    """td3, ddpg or sac."""
    steps: int = 40000
    """Environment steps of actor-critic training."""
    seed: int = 0
    """Seed for random, numpy, torch, the environment and the action space."""
    latent_dim: int = 3
    """Latent size h."""
    actor: list = field(default_factory=lambda: [100, 100, 100])
    """Hidden sizes of the latent-dynamics network N (the actor)."""
    critic: list = field(default_factory=lambda: [100, 100, 100])
    """Hidden sizes of each critic."""
    encoder: list = field(default_factory=lambda: [40, 40])
    """Encoder hidden sizes."""
    decoder: list = field(default_factory=lambda: [100, 100])
    """Decoder hidden sizes."""
    ae_steps: int = 30000
    """Autoencoder Adam steps (uniform actions, cosine decay)."""
    ae_batch_size: int = 1024
    """Autoencoder batch size."""
    ae_lr: float = 3e-3
    """Autoencoder initial learning rate."""
    min_latent_norm: float = 0.0
    """Hinge penalty keeping every ||Enc(u)|| above this (0: off)."""
    centre_latent: bool = False
    """Anchor Enc(centre action) = 0 so contracting dynamics settle on it (needs a non-centre reset action)."""
    reset_action: list = field(default_factory=list)
    """a_{-1} in environment units at episode start (empty: action box centre)."""
    learning_rate: float = 1e-3
    """Adam learning rate of actor and critic."""
    buffer_size: int = 200000
    """Replay buffer capacity."""
    learning_starts: int = 10000
    """Uniform-random steps before learning starts."""
    batch_size: int = 256
    """Minibatch size."""
    gamma: float = 0.98
    """Discount factor."""
    tau: float = 0.005
    """Polyak coefficient of the target networks."""
    action_noise: float = 0.1
    """Std of Gaussian exploration noise, in normalised action units (TD3/DDPG)."""
    train_freq: int = 1
    """Environment steps between gradient phases."""
    gradient_steps: int = 1
    """Gradient steps per phase."""
    policy_delay: int = 2
    """TD3 actor-update delay (DDPG uses 1)."""
    manifold_penalty: float = 0.0
    """λ in λ·||Enc(Dec(z')) − z'||² on the actor loss."""
    spectral_penalty: float = 0.0
    """μ in μ·||A_t||_F² on the actor loss (pins rho(I+A) near 1 by construction)."""
    free_penalty: float = 0.0
    """ν in ν·||A_t (I - ẑẑᵀ)||_F²: removes the part of A_t the policy does not use (salsa_ros.tools.sb3_salsa)."""
    ppo: dict = field(default_factory=dict)
    """algo ppo only: salsa_ros.tools.sb3_salsa_ppo.PPOConfig fields (n_envs, n_steps, batch_size, ...)."""
    dynamics_uses_prev_action: bool = False
    """The paper's A_t = N(s_t, a_{t-1}): the latent-dynamics network also sees the previous action (normalised)."""
    smooth_temporal: float = 0.0
    """λ_T of CAPS's temporal term λ_T·‖π(s_t, u_{t-1}) − π(s_{t+1}, u_t)‖ on the actor loss (model.Smoothness)."""
    smooth_spatial: float = 0.0
    """λ_S of CAPS's spatial term λ_S·‖π(s, u_{t-1}) − π(s̃, u_{t-1})‖, s̃ ~ N(s, σ²)."""
    smooth_sigma: float = 0.05
    """σ of the spatial term's state perturbation (times the model's obs_scale)."""
    smooth_latent_step: float = 0.0
    """κ of the relative latent step κ·‖A_t z‖/‖z‖ on the actor loss."""
    sac_log_std_init: float = -1.0
    """SAC only: initial log std of the exploration Gaussian (pre-tanh)."""
    sac_saturation_margin: float = 1e-6
    """SAC only: the mode is u (1 - margin) before atanh; a larger margin bounds atanh's slope at saturation."""
    eval_freq: int = 5000
    """Steps between periodic evaluations (0: off)."""
    eval_episodes: int = 10
    """Episodes per periodic evaluation, seeds 1000, 1001, ... (disjoint from the final 0-99)."""
    final_eval_seeds: int = 100
    """Final evaluation on seeds 0 .. N-1."""
    checkpoint_freq: int = 10000
    """Steps between SB3 checkpoints (with replay buffer) for --resume."""
    ship: str = "final"
    """Which weights model.npz holds: final or best (by periodic evaluation)."""
    out: str = ""
    """Run directory (default runs/<env>_<algo>_s<seed>)."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown training config keys {unknown}; known: {sorted(names)}")
        cfg = cls(**d)
        if not isinstance(cfg.dynamics_uses_prev_action, bool):
            raise ValueError("dynamics_uses_prev_action must be true or false, got "
                             f"{cfg.dynamics_uses_prev_action!r}")
        if cfg.algo not in ("td3", "ddpg", "sac", "ppo"):
            raise ValueError(f"algo must be td3, ddpg, sac or ppo, got {cfg.algo!r}")
        return cfg


GENERIC_RECIPE = {"manifold_penalty": 10.0}
"""What ``salsa-train --env ID`` without ``--config`` sets on top of the TrainConfig defaults.

TD3, h = 3, the paper's Pendulum networks (actor and critics 100-100-100), 40000 steps after 10000
random ones, and the manifold condition λ = 10 that every shipped config uses: without it z' leaves
the autoencoder's image and rho(I + A_t) stops describing the actions (docs/readouts.md). No
spectral or free penalty (a spectral penalty pins rho(I + A) at 1 by construction, docs/readouts.md).
"""

AE_FIELDS = ("latent_dim", "encoder", "decoder", "ae_steps", "ae_batch_size", "ae_lr", "min_latent_norm",
             "centre_latent", "reset_action", "actor", "critic", "seed", "env_id", "env_kwargs", "algo",
             "dynamics_uses_prev_action")
"""Fields fixed by the first run of a run directory (a resume cannot change them)."""


# --------------------------------------------------------------------------- seeding / envs
def legacy_module_names() -> None:
    """Let pickles that name the flat layout's modules (salsa_ros.sb3_salsa, salsa_ros.model) load.

    SB3 checkpoints pickle the policy class by its module path; those written before the package was
    grouped into runtime/, tools/ and ros/ name ``salsa_ros.sb3_salsa``. Only ``--resume`` reads them.
    """
    import sys

    from salsa_ros.tools import model, sb3_salsa
    sys.modules.setdefault("salsa_ros.sb3_salsa", sb3_salsa)
    sys.modules.setdefault("salsa_ros.model", model)


def seed_everything(seed: int, env=None) -> None:
    """Seed random, numpy, torch and, given ``env``, its reset and action space: the one seed function."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if env is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)


def make_raw_env(env_id: str, env_kwargs: dict | None = None):
    """Make the unwrapped training environment: any id ``salsa_ros.tools.envs.make_env`` resolves."""
    from salsa_ros.tools.envs import make_env
    return make_env(env_id, **(env_kwargs or {}))


def make_wrapped_env(cfg: TrainConfig, reset_action, monitor_path: str | None = None, append: bool = False):
    from stable_baselines3.common.monitor import Monitor
    from salsa_ros.tools.sb3_salsa import PrevActionWrapper
    env = PrevActionWrapper(make_raw_env(cfg.env_id, cfg.env_kwargs), reset_action)
    return Monitor(env, monitor_path, override_existing=not append) if monitor_path else env


def salsa_config_for(cfg: TrainConfig, env) -> SalsaConfig:
    ob, ac = env.observation_space, env.action_space
    low, high = ac.low.astype(float).tolist(), ac.high.astype(float).tolist()
    reset = list(cfg.reset_action) if cfg.reset_action else [(a + b) / 2 for a, b in zip(low, high)]
    return SalsaConfig(obs_dim=int(np.prod(ob.shape)), action_dim=int(np.prod(ac.shape)),
                       latent_dim=int(cfg.latent_dim), action_low=low, action_high=high,
                       encoder_hidden=list(cfg.encoder), decoder_hidden=list(cfg.decoder),
                       dynamics_hidden=list(cfg.actor), reset_action=[float(x) for x in reset],
                       dynamics_uses_prev_action=bool(cfg.dynamics_uses_prev_action))


# --------------------------------------------------------------------------- stage 1
def probed_salsa_config(cfg: TrainConfig) -> SalsaConfig:
    """salsa_config_for from a raw environment opened (and closed) for its spaces: what both training loops need."""
    probe = make_raw_env(cfg.env_id, cfg.env_kwargs)
    try:
        return salsa_config_for(cfg, probe)
    finally:
        probe.close()


def train_autoencoder(cfg: TrainConfig, scfg: SalsaConfig, log=print) -> tuple[SalsaNet, dict]:
    torch.manual_seed(cfg.seed)
    net = SalsaNet(scfg)
    t0 = time.time()
    if cfg.centre_latent:
        from salsa_ros.tools.sb3_salsa import pretrain_autoencoder_centred
        centre = net.to_unit(torch.tensor([(a + b) / 2 for a, b in zip(scfg.action_low, scfg.action_high)]))
        pretrain_autoencoder_centred(net, steps=cfg.ae_steps, batch_size=cfg.ae_batch_size, lr=cfg.ae_lr,
                                     seed=cfg.seed, centre_unit=centre)
        from salsa_ros.tools.model import action_grid
        with torch.no_grad():
            g = torch.as_tensor(action_grid(scfg.action_dim), dtype=torch.float32)
            err = ((net.reconstruct(g) - g) ** 2)
        stats = {"recon_mse": float(err.mean()), "recon_max_mse": float(err.mean(-1).max()),
                 "zero_latent": check_zero_latent(net)._asdict(),
                 "enc_centre_norm": float(net.encode(centre.reshape(1, -1)).norm())}
    else:
        stats = pretrain_autoencoder(net, steps=cfg.ae_steps, batch_size=cfg.ae_batch_size, lr=cfg.ae_lr,
                                     seed=cfg.seed, min_latent_norm=cfg.min_latent_norm)
    stats["zero_latent"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                            for k, v in stats["zero_latent"].items()}
    stats["wall_s"] = time.time() - t0
    log(f"[ae] grid MSE {stats['recon_mse']:.2e} (max {stats['recon_max_mse']:.2e}), "
        f"min ||Enc(u)|| {stats['zero_latent']['min_norm']:.3f}, ||Enc(reset)|| "
        f"{stats['zero_latent']['enc_reset_norm']:.3f}, {stats['wall_s']:.0f} s")
    return net, stats


# --------------------------------------------------------------------------- stage 2
def build_algo(cfg: TrainConfig, env, scfg: SalsaConfig, ae_net: SalsaNet | None):
    from stable_baselines3.common.noise import NormalActionNoise
    from salsa_ros.tools import sb3_salsa as S
    m = scfg.action_dim
    common = dict(learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
                  learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, gamma=cfg.gamma,
                  tau=cfg.tau, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                  seed=cfg.seed, verbose=0, device="cpu", manifold_penalty=cfg.manifold_penalty,
                  spectral_penalty=cfg.spectral_penalty, free_penalty=cfg.free_penalty,
                  smoothness=smoothness_of(cfg))
    pk = dict(net_arch=dict(pi=[], qf=list(cfg.critic)), salsa_config=scfg.to_dict())
    if cfg.algo == "sac":
        pk["log_std_init"] = cfg.sac_log_std_init
        pk["saturation_margin"] = cfg.sac_saturation_margin
        model = S.SalsaSAC(S.SalsaSACPolicy, env, policy_kwargs=pk, **common)
    else:
        noise = NormalActionNoise(np.zeros(m), cfg.action_noise * np.ones(m)) if cfg.action_noise > 0 else None
        if cfg.algo == "td3":
            model = S.SalsaTD3(S.SalsaTD3Policy, env, policy_kwargs=pk, action_noise=noise,
                               policy_delay=cfg.policy_delay, **common)
        else:
            model = S.SalsaDDPG(S.SalsaTD3Policy, env, policy_kwargs=pk, action_noise=noise, **common)
    if ae_net is not None:
        S.install_autoencoder(model, ae_net)
    return model


def smoothness_of(cfg: TrainConfig):
    """Return the config's smoothness weights as the algorithms take them."""
    from salsa_ros.tools.model import Smoothness
    return Smoothness(cfg.smooth_temporal, cfg.smooth_spatial, cfg.smooth_sigma, cfg.smooth_latent_step)


def algo_class(algo: str):
    from salsa_ros.tools import sb3_salsa as S
    return {"td3": S.SalsaTD3, "ddpg": S.SalsaDDPG, "sac": S.SalsaSAC}[algo]


def quick_eval(model, cfg: TrainConfig, reset_action, seeds) -> list[float]:
    """Deterministic returns of an SB3 SALSA model on the given seeds (training-time check only)."""
    env = make_wrapped_env(cfg, reset_action)
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        done, ret = False, 0.0
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(a)
            ret += float(r)
            done = term or trunc
        out.append(ret)
    env.close()
    return out


def final_evaluation(path: str, cfg: TrainConfig, seeds) -> dict:
    """Evaluate a saved model file with salsa_ros.tools.evaluate (the project's evaluator)."""
    from salsa_ros.tools.evaluate import evaluate_model
    r = evaluate_model(path, cfg.env_id, list(seeds), env_kwargs=cfg.env_kwargs or None)
    returns = [float(x) for x in r["returns"]]
    return {"seeds": [int(s) for s in seeds], "mean": float(np.mean(returns)), "std": float(np.std(returns)),
            "min": float(np.min(returns)), "max": float(np.max(returns)), "returns": returns,
            "evaluator": "salsa_ros.tools.evaluate.evaluate_model"}


def make_callbacks(cfg: TrainConfig, run: Path, reset_action, scfg, state: dict):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from salsa_ros.tools.sb3_salsa import export_salsa_net

    class EvalAndBest(BaseCallback):
        def _on_step(self) -> bool:
            if cfg.eval_freq > 0 and self.num_timesteps % cfg.eval_freq == 0:
                seeds = range(1000, 1000 + cfg.eval_episodes)
                rets = quick_eval(self.model, cfg, reset_action, seeds)
                mean = float(np.mean(rets))
                self.logger.record("eval/mean_return", mean)
                self.logger.record("eval/std_return", float(np.std(rets)))
                if mean > state.get("best_mean", -np.inf):
                    state.update(best_mean=mean, best_step=int(self.num_timesteps))
                    save_model(run / "best.npz", export_salsa_net(self.model), cfg.env_id,
                               provenance={"note": "intermediate best", "step": int(self.num_timesteps),
                                           "eval_seeds_1000": mean})
                    # now, not only when learn() returns: a run killed before its end and resumed must not
                    # let a worse evaluation replace best.npz
                    (run / "state.json").write_text(json.dumps({k: float(v) for k, v in state.items()}))
                print(f"[eval] step {self.num_timesteps}: {mean:.1f} ± {np.std(rets):.1f} "
                      f"(best {state['best_mean']:.1f} @ {state['best_step']})", flush=True)
            return True

    class TqdmBar(BaseCallback):
        def _on_training_start(self):
            from tqdm import tqdm
            self.bar = tqdm(total=self.locals["total_timesteps"] - self.model.num_timesteps,
                            dynamic_ncols=True, mininterval=5.0)

        def _on_step(self):
            self.bar.update(self.training_env.num_envs)  # PPO steps n_envs environments per call
            return True

        def _on_training_end(self):
            self.bar.close()

    cbs = [EvalAndBest(), CheckpointCallback(cfg.checkpoint_freq, str(run / "checkpoints"), name_prefix="sb3",
                                             save_replay_buffer=True)]
    if cfg.progress_bar:
        cbs.append(TqdmBar())
    return CallbackList(cbs)


def prepare_run(cfg: TrainConfig, command: str, resume: bool, log=print) -> tuple[Path, TrainConfig, list]:
    """Create the run folder, write config.yaml (config_resume.yaml on a resume) and append to commands.txt.

    Returns (run folder, the config to train with, every command of the run so far).
    """
    run = Path(cfg.out or f"runs/{cfg.env_id.replace('/', '_')}_{cfg.algo}_s{cfg.seed}")
    run.mkdir(parents=True, exist_ok=True)
    if resume and (run / "config.yaml").exists():
        # The autoencoder comes from the checkpoint: record the settings it was trained with.
        first = yaml.safe_load((run / "config.yaml").read_text())
        cfg = TrainConfig.from_dict({**asdict(cfg), **{k: first[k] for k in AE_FIELDS if k in first}})
        changed = {k: (first[k], v) for k, v in asdict(cfg).items()
                   if k in first and first[k] != v and k not in ("steps", "out", "progress_bar")}
        if changed:  # allowed (e.g. a lower learning rate to fine-tune), but never silently
            log("[resume] settings differ from the run's first segment: " +
                ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in sorted(changed.items())))
        (run / "config_resume.yaml").write_text(yaml.safe_dump(asdict(cfg), sort_keys=False))
    else:
        (run / "config.yaml").write_text(yaml.safe_dump(asdict(cfg), sort_keys=False))
    with open(run / "commands.txt", "a") as f:
        f.write(command + "\n")
    return run, cfg, (run / "commands.txt").read_text().splitlines()


def train(cfg: TrainConfig, command: str = "", resume: bool = False, log=print) -> dict:
    """Run both stages; returns the provenance written to the model file."""
    if cfg.algo == "ppo":  # on-policy and vectorised
        return train_ppo(cfg, command, resume, log)
    torch.set_num_threads(1)
    from salsa_ros.tools.sb3_salsa import export_salsa_net

    run, cfg, commands = prepare_run(cfg, command, resume, log)
    t0 = time.time()
    scfg = probed_salsa_config(cfg)
    reset_action = np.asarray(scfg.reset_action)

    ck = latest_checkpoint(run / "checkpoints") if resume else None
    env = make_wrapped_env(cfg, reset_action, str(run / "monitor.csv"), append=ck is not None)
    seed_everything(cfg.seed, env)
    state: dict = {"best_mean": -np.inf, "best_step": -1}
    if ck is not None:
        ae_stats = json.loads((run / "ae.json").read_text())
        from stable_baselines3.common.utils import ConstantSchedule
        legacy_module_names()  # checkpoints written before the runtime/tools/ros layout name the old modules
        # learning_rate may be changed on resume (fine-tuning at a lower rate).
        model = algo_class(cfg.algo).load(str(ck), env=env, device="cpu", custom_objects={
            "learning_rate": cfg.learning_rate, "lr_schedule": ConstantSchedule(cfg.learning_rate)})
        rb = replay_buffer_of(ck)
        if rb.exists():
            model.load_replay_buffer(str(rb))
        if (run / "state.json").exists():
            state.update(json.loads((run / "state.json").read_text()))
        log(f"[resume] from {ck} at step {model.num_timesteps}")
    else:
        ae_net, ae_stats = train_autoencoder(cfg, scfg, log)
        (run / "ae.json").write_text(json.dumps(ae_stats, indent=1))
        model = build_algo(cfg, env, scfg, ae_net)
    log_progress_to(model, run, resumed=ck is not None)
    remaining = cfg.steps - model.num_timesteps
    t1 = time.time()
    if remaining > 0:
        model.learn(remaining, callback=make_callbacks(cfg, run, reset_action, scfg, state),
                    reset_num_timesteps=ck is None, log_interval=1)
    train_wall = time.time() - t1 + float(state.get("train_wall_s", 0.0))  # summed over resumes
    state["train_wall_s"] = train_wall
    (run / "state.json").write_text(json.dumps({k: float(v) for k, v in state.items()}))
    if cfg.ship == "best" and not (run / "best.npz").exists():
        raise FileNotFoundError(f"ship=best but {run / 'best.npz'} does not exist (eval_freq 0?)")
    model.save(str(run / "sb3_final.zip"))

    net = export_salsa_net(model)
    if cfg.ship == "best" and (run / "best.npz").exists():
        from salsa_ros import load_model
        from salsa_ros.tools.model import torch_net
        net = torch_net(load_model(run / "best.npz")).float()  # load_model evaluates in float64; train in float32
    prov = {
        "command": commands[0] if resume and ck is not None else command,
        "resumed_with": commands[1:] if resume and ck is not None else [],
        **trained_provenance(cfg, ae_stats, net),
        "shipped_weights": cfg.ship, "best_periodic_eval": state, "train_wall_s": train_wall,
    }

    def sb3_loop(seeds):  # the project evaluator is missing: fall back to the SB3 loop
        rets = quick_eval(model, cfg, reset_action, seeds)
        return {"seeds": list(seeds), "mean": float(np.mean(rets)), "std": float(np.std(rets)),
                "min": float(np.min(rets)), "max": float(np.max(rets)), "returns": rets,
                "evaluator": "salsa_ros.tools.train.quick_eval"}
    add_final_evaluation(run / "model.npz", net, cfg, prov, log, fallback=sb3_loop)
    prov["wall_s"] = time.time() - t0 + float(state.get("wall_s_before", 0.0))  # summed over resumes
    (run / "state.json").write_text(json.dumps({**{k: float(v) for k, v in state.items()},
                                                "wall_s_before": prov["wall_s"]}))
    mid = save_model(run / "model.npz", net, cfg.env_id, provenance=prov)
    log(f"[done] {run / 'model.npz'} (model_id {mid}), wall {prov['wall_s']:.0f} s")
    prov["model_id"] = mid
    return prov


def train_ppo(cfg: TrainConfig, command: str = "", resume: bool = False, log=print) -> dict:
    """``train`` for ``algo: ppo`` (salsa_ros.tools.sb3_salsa_ppo): the same run folder, stages and model file.

    What differs: ``ppo.n_envs`` environments (monitor_<i>.monitor.csv each), no replay buffer,
    checkpoints every ``checkpoint_freq`` environment steps (SB3 counts callback calls, one per n_envs
    steps), and the observation statistics carried in the policy (so in the checkpoint and the model file).
    """
    from dataclasses import replace

    from salsa_ros.tools import sb3_salsa_ppo as P
    from salsa_ros.tools.sb3_salsa import export_salsa_net

    torch.set_num_threads(1)
    pcfg = P.PPOConfig.from_dict(cfg.ppo)
    if any((cfg.smooth_temporal, cfg.smooth_spatial, cfg.smooth_latent_step)):
        raise ValueError("smooth_temporal / smooth_spatial / smooth_latent_step are not implemented for algo ppo")
    if cfg.eval_freq % pcfg.n_envs or cfg.checkpoint_freq % pcfg.n_envs:
        raise ValueError(f"eval_freq {cfg.eval_freq} and checkpoint_freq {cfg.checkpoint_freq} must be multiples "
                         f"of ppo.n_envs {pcfg.n_envs} (SB3 counts steps n_envs at a time)")
    run, cfg, commands = prepare_run(cfg, command, resume, log)
    t0 = time.time()
    scfg = probed_salsa_config(cfg)
    reset_action = np.asarray(scfg.reset_action)
    ck = latest_checkpoint(run / "checkpoints") if resume else None
    seed_everything(cfg.seed)
    venv = P.make_vec_env(lambda i: make_wrapped_env(cfg, reset_action, str(run / f"monitor_{i}"), ck is not None),
                          pcfg.n_envs, cfg.seed, normalize_reward=pcfg.normalize_reward, gamma=cfg.gamma)
    state: dict = {"best_mean": -np.inf, "best_step": -1}
    if ck is not None:
        ae_stats = json.loads((run / "ae.json").read_text())
        model = P.SalsaPPO.load(str(ck), env=venv, device="cpu")
        model.policy.sync_config()  # the checkpoint's buffers hold the normalisation in use
        if (run / "state.json").exists():
            state.update(json.loads((run / "state.json").read_text()))
        log(f"[resume] from {ck} at step {model.num_timesteps}")
    else:
        ae_net, ae_stats = train_autoencoder(cfg, scfg, log)
        (run / "ae.json").write_text(json.dumps(ae_stats, indent=1))
        model = P.build_ppo(cfg, venv, scfg, ae_net, pcfg)
    log_progress_to(model, run, resumed=ck is not None)
    remaining = cfg.steps - model.num_timesteps
    t1 = time.time()
    if remaining > 0:
        cbs = make_callbacks(replace(cfg, checkpoint_freq=max(1, cfg.checkpoint_freq // pcfg.n_envs)), run,
                             reset_action, scfg, state)
        if pcfg.normalize_obs:  # first: a checkpoint taken at this step then holds its states
            cbs.callbacks.insert(0, P.ObsNormCallback())
        model.learn(remaining, callback=cbs, reset_num_timesteps=ck is None, log_interval=1)
    seg_wall = time.time() - t1
    state["train_wall_s"] = seg_wall + float(state.get("train_wall_s", 0.0))
    model.save(str(run / "sb3_final.zip"))
    net = export_salsa_net(model)
    if cfg.ship == "best":
        from salsa_ros import load_model
        from salsa_ros.tools.model import torch_net
        net = torch_net(load_model(run / "best.npz")).float()
    prov = {"command": commands[0] if ck is not None else command,
            "resumed_with": commands[1:] if ck is not None else [],
            **trained_provenance(cfg, ae_stats, net), "ppo": asdict(pcfg),
            "shipped_weights": cfg.ship, "best_periodic_eval": state, "train_wall_s": state["train_wall_s"],
            "env_steps_per_s": float(max(0, remaining) / max(seg_wall, 1e-9))}
    add_final_evaluation(run / "model.npz", net, cfg, prov, log)
    prov["wall_s"] = time.time() - t0 + float(state.get("wall_s_before", 0.0))
    (run / "state.json").write_text(json.dumps({**{k: float(v) for k, v in state.items()},
                                                "wall_s_before": prov["wall_s"]}))
    mid = save_model(run / "model.npz", net, cfg.env_id, provenance=prov)
    log(f"[done] {run / 'model.npz'} (model_id {mid}), wall {prov['wall_s']:.0f} s")
    prov["model_id"] = mid
    venv.close()
    return prov


def trained_provenance(cfg: TrainConfig, ae_stats: dict, net) -> dict:
    """Return the provenance fields of what was trained and how, as ``train`` and ``package_best`` write them."""
    zl = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in check_zero_latent(net)._asdict().items()}
    return {"algorithm": cfg.algo, "seed": cfg.seed, "steps": cfg.steps, "hyperparameters": asdict(cfg),
            "ae_recon_mse": ae_stats["recon_mse"], "ae_recon_max_mse": ae_stats["recon_max_mse"],
            "ae_wall_s": ae_stats.get("wall_s"), "zero_latent": zl, "torch_threads": 1}


def add_final_evaluation(path: Path, net, cfg: TrainConfig, prov: dict, log=print, fallback=None) -> None:
    """Write the model file without its evaluation, evaluate that file and put the result in ``prov``.

    The evaluation (seeds 0..final_eval_seeds-1, the project's evaluator) goes to ``prov['evaluation']``;
    the caller saves the file again. ``fallback(seeds)`` gives it if the evaluator cannot be imported.
    """
    save_model(path, net, cfg.env_id, provenance=dict(prov, evaluation=None))
    if cfg.final_eval_seeds <= 0:
        return
    seeds = range(cfg.final_eval_seeds)
    t = time.time()
    try:
        ev = final_evaluation(str(path), cfg, seeds)
    except ImportError:
        if fallback is None:
            raise
        ev = fallback(seeds)
    ev["wall_s"] = time.time() - t
    prov["evaluation"] = ev
    log(f"[eval] seeds 0-{cfg.final_eval_seeds - 1}: {ev['mean']:.1f} ± {ev['std']:.1f} (min {ev['min']:.1f})")


def train_wall_to(rows: list[dict], step: float) -> float:
    """Seconds of training up to ``step`` from a run's joined progress rows (``read_progress``).

    SB3's ``time/time_elapsed`` restarts at every resume, so the wall time is the sum, over the
    segments, of each one's last elapsed time at or before ``step``. Rows are logged per episode,
    so the figure stops at the last episode that ended by then.
    """
    last: dict = {}
    for r in rows:
        if float(r["time/total_timesteps"]) <= step:
            last[r.get("segment", 0)] = float(r["time/time_elapsed"])
    return float(sum(last.values()))


def package_best(run, out, command: str = "", log=print) -> dict:
    """Write a run's best periodic-evaluation weights as a model file with full provenance; trains nothing.

    For a run stopped before its ``steps``, or still training in another process: it reads only the
    run folder (config, commands, ae.json, best.npz, progress.csv) and evaluates the weights on seeds
    0..final_eval_seeds-1 as ``train`` does at the end of a run.
    """
    from salsa_ros import load_model
    from salsa_ros.tools.model import torch_net
    run, out = Path(run), Path(out)
    cfg_file = run / "config_resume.yaml" if (run / "config_resume.yaml").exists() else run / "config.yaml"
    cfg = TrainConfig.from_dict(yaml.safe_load(cfg_file.read_text()))
    best = load_model(run / "best.npz")
    bp = best.metadata["provenance"]
    rows = read_progress(run)
    trained = int(max(float(r["time/total_timesteps"]) for r in rows))
    ae_stats = json.loads((run / "ae.json").read_text())
    commands = (run / "commands.txt").read_text().splitlines()
    net = torch_net(best).float()
    train_wall = train_wall_to(rows, bp["step"])
    prov = {
        "command": commands[0], "resumed_with": commands[1:], "packaged_with": command,
        **trained_provenance(cfg, ae_stats, net),
        "trained_steps_when_packaged": trained,
        "shipped_weights": "best", "best_periodic_eval": {"best_mean": bp["eval_seeds_1000"], "best_step": bp["step"]},
        "train_wall_s": train_wall, "wall_s": train_wall + float(ae_stats.get("wall_s") or 0.0),
        "wall_note": "train_wall_s: SB3's elapsed time summed over the segments up to best_step; "
                     "wall_s: that plus the autoencoder's (train() gives the whole run's)",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    add_final_evaluation(out, net, cfg, prov, log)
    prov["model_id"] = save_model(out, net, cfg.env_id, provenance=prov)
    log(f"[package] {out} (model_id {prov['model_id']}): best weights of step {bp['step']} of a run at "
        f"{trained} of {cfg.steps} steps")
    return prov


# --------------------------------------------------------------------------- CLI
def load_config(path: str | None, overrides: dict) -> TrainConfig:
    """Return the YAML file's settings (the generic recipe without one) with ``overrides`` on top."""
    d: dict = dict(GENERIC_RECIPE)
    if path:
        d = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(d, dict):
            raise ValueError(f"{path} is not a YAML mapping of TrainConfig fields")
    d.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(d)


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="salsa-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="YAML training config (config/train/*.yaml); without it, the generic recipe "
                                    "(TrainConfig defaults + GENERIC_RECIPE, docs/own_system.md)")
    p.add_argument("--env", dest="env_id", metavar="ID",
                   help="environment: a registered id or module:Id for your own (imported from the working "
                        "directory or PYTHONPATH); overrides the config's env_id")
    p.add_argument("--algo", choices=["td3", "ddpg", "sac", "ppo"])
    p.add_argument("--steps", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--latent-dim", type=int, dest="latent_dim")
    p.add_argument("--manifold-penalty", type=float, dest="manifold_penalty")
    p.add_argument("--spectral-penalty", type=float, dest="spectral_penalty")
    p.add_argument("--free-penalty", type=float, dest="free_penalty")
    p.add_argument("--ae-steps", type=int, dest="ae_steps")
    p.add_argument("--out")
    p.add_argument("--set", action="append", default=[], metavar="KEY=YAML",
                   help="override any config field, e.g. --set centre_latent=true")
    p.add_argument("--resume", action="store_true", help="continue from the run directory's latest checkpoint")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--package-best", metavar="FILE",
                   help="train nothing: write the --out run's best weights (best.npz) to FILE with full provenance "
                        "and a 100-seed evaluation, e.g. for a run stopped before its steps or still training")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    argv_list = sys.argv[1:] if argv is None else list(argv)
    command = "salsa-train " + shlex.join(argv_list)
    if args.package_best:
        if not args.out:
            fail("salsa-train", "--package-best needs --out RUN (the run folder)")
        package_best(args.out, args.package_best, command=command)
        return 0
    ov = {k: getattr(args, k) for k in ("env_id", "algo", "steps", "seed", "latent_dim", "manifold_penalty",
                                        "spectral_penalty", "free_penalty", "ae_steps", "out")}
    for kv in args.set:
        k, _, v = kv.partition("=")
        try:
            ov[k.strip()] = yaml.safe_load(v)
        except yaml.YAMLError as e:
            fail("salsa-train", f"--set {kv!r}: the value is not YAML ({type(e).__name__})")
    if args.no_progress:
        ov["progress_bar"] = False
    run_cfg = Path(args.out or "") / "config.yaml"
    if args.config is not None and not Path(args.config).is_file():
        fail("salsa-train", f"--config {args.config}: no such file")
    try:
        if args.resume and args.config is None and args.out and run_cfg.exists():
            # `--resume --out RUN [--steps N]`: continue with the run's own settings, changing only what is given
            cfg = load_config(str(run_cfg), ov)
        else:
            cfg = load_config(args.config, ov)
    except (ValueError, TypeError, yaml.YAMLError) as e:
        fail("salsa-train", str(e))
    checked_env_id("salsa-train", cfg.env_id)  # before any training: an unknown id is one line, not a traceback
    train(cfg, command=command, resume=args.resume)
    return 0


if __name__ == "__main__":
    sys.exit(main())
