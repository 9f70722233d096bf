# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""SALSA-PPO: Proximal Policy Optimisation (Stable-Baselines3) with the SALSA actor.

The policy's action distribution is a diagonal Gaussian whose mean is the
SALSA action, in environment units:

    z    = Enc(u_{t-1})                 u_{t-1}: the previous *executed* action, normalised
    A_t  = 2 tanh(N(s_t)),  z' = (I + A_t) z
    mean = from_unit(clip(Dec(z')))     the action the model file's kernel computes
    std  = exp(log_std) * (high - low) / 2

with a state-independent ``log_std`` (one parameter per action, SB3's PPO
default). Why state-independent: the SALSA structure is about the mean (the
monitor reads A_t, the mean's latent step); a state-dependent std would add a
second head the exported model does not carry, and plain SB3 PPO, the
baseline, uses the same parametrisation, so the two differ in the mean only.
gSDE (the RL Zoo's Pendulum setting) is not used for the same reason.

The previous action reaches the policy as SB3's off-policy SALSA algorithms
get it (salsa_ros.tools.sb3_salsa.PrevActionWrapper): each of the vectorised
environments appends its own a_{t-1}, taken from the action PPO passes to
``env.step`` (sampled, then clipped to the box): the executed action. PPO's
rollout buffer stores the unclipped sample for the likelihood ratio; the
observation carries the clipped one, which is what the robot executed.

Observation normalisation (``normalize_obs``) lives inside the policy, in the
SalsaNet's ``obs_offset``/``obs_scale`` buffers, so that the exported model
file normalises exactly as the trained policy did (VecNormalize would keep it
outside the model and also normalise the appended previous action). The
running mean and variance are accumulated from the states of each rollout and
applied at the start of the next one, so that a rollout and the PPO update on
it use one normalisation. The value network sees the same normalised state.

The SALSA regularisers (manifold, spectral, free penalties; salsa_ros.tools.model.salsa_regulariser)
are added on the minibatch the PPO loss used, through the optimiser step (as SalsaSAC does): their
gradient is added after PPO's gradient-norm clipping.

:func:`salsa_ros.tools.train.train_ppo` is ``salsa-train`` for ``algo: ppo``: the same run folder,
autoencoder stage, periodic evaluation, checkpoints, model file and provenance as the other algorithms.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from salsa_ros.tools.model import SalsaConfig, SalsaNet, clamp_unit, salsa_regulariser
from salsa_ros.tools.sb3_salsa import freeze_autoencoder

__all__ = ["PPOConfig", "SalsaPPOPolicy", "SalsaPPO", "ObsNormCallback", "make_vec_env", "build_ppo",
           "train_plain_ppo", "PPO_ZOO_PENDULUM", "PPO_HUMANOID"]


@dataclass
class PPOConfig:
    """PPO's own settings (``ppo:`` in a training config); the shared ones (lr, gamma, steps) are TrainConfig's."""

    n_envs: int = 4
    """Vectorised environments (DummyVecEnv: one process); env i is seeded seed + i."""
    n_steps: int = 1024
    """Steps per environment per rollout."""
    batch_size: int = 64
    """Minibatch size."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus."""
    vf_coef: float = 0.5
    """Value-loss weight."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip of the PPO loss."""
    log_std_init: float = 0.0
    """Initial log std, in normalised action units (std = exp(log_std) * half the box)."""
    normalize_obs: bool = False
    """Running observation normalisation inside the policy (see the module docstring)."""
    normalize_reward: bool = False
    """VecNormalize's return-based reward scaling (rewards only; the policy never sees it)."""
    critic_activation: str = "tanh"
    """Activation of the value network (tanh: SB3 PPO's default; relu)."""

    @classmethod
    def from_dict(cls, d: dict | None) -> "PPOConfig":
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown ppo config keys {unknown}; known: {sorted(names)}")
        cfg = cls(**d)
        if cfg.n_envs < 1 or cfg.n_steps < 1 or cfg.batch_size < 1 or cfg.n_epochs < 1:
            raise ValueError(f"ppo: n_envs, n_steps, batch_size and n_epochs must be >= 1, got {asdict(cfg)}")
        if cfg.critic_activation not in ("tanh", "relu"):
            raise ValueError(f"ppo: critic_activation must be tanh or relu, got {cfg.critic_activation!r}")
        return cfg


PPO_ZOO_PENDULUM = dict(n_envs=4, n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0,
                        learning_rate=1e-3, clip_range=0.2, use_sde=True, sde_sample_freq=4, n_timesteps=100_000)
"""RL Zoo hyperparams/ppo.yml, Pendulum-v1 (read at rl-baselines3-zoo 00128b5); batch_size is SB3's 64."""

PPO_HUMANOID = dict(n_envs=4, n_steps=512, batch_size=64, n_epochs=10, gae_lambda=0.95, gamma=0.99,
                    learning_rate=3e-4, clip_range=0.2, ent_coef=0.0, normalize=True,
                    policy_kwargs=dict(net_arch=dict(pi=[400, 200, 100], vf=[400, 200, 100]), log_std_init=-1.0))
"""Plain PPO beside config/train/humanoid_ppo.yaml: the same PPO settings and the paper's Humanoid networks
(its actor and critic [400, 200, 100]); VecNormalize of observations and rewards (SALSA-PPO normalises
observations inside the policy). log_std_init -1 in SB3's units: std 0.37 on a box of half-width 0.4."""


# --------------------------------------------------------------------------- policy
class SalsaPPOPolicy(ActorCriticPolicy):
    """ActorCriticPolicy whose Gaussian mean is the SALSA action; ``self.salsa`` is a SalsaNet.

    Extra kwargs: ``salsa_config`` (a SalsaConfig dict), ``critic`` (value-network hidden sizes).
    Observations are ``[s_t, u_{t-1}]`` (PrevActionWrapper).
    """

    def __init__(self, observation_space, action_space, lr_schedule, salsa_config: dict | None = None,
                 critic: list | None = None, log_std_init: float = 0.0, activation_fn=nn.Tanh, **kwargs):
        if salsa_config is None:
            raise ValueError("SalsaPPOPolicy needs salsa_config (a SalsaConfig dict)")
        if kwargs.get("use_sde"):
            raise ValueError("SalsaPPOPolicy does not support gSDE (state-independent log std; module docstring)")
        self.salsa_config = dict(salsa_config)
        self.critic = list(critic if critic is not None else [64, 64])
        cfg = SalsaConfig(**self.salsa_config)
        if observation_space.shape != (cfg.obs_dim + cfg.action_dim,):
            raise ValueError(f"observation shape {observation_space.shape} != (obs_dim {cfg.obs_dim} + action_dim "
                             f"{cfg.action_dim},); wrap the env in PrevActionWrapper")
        kwargs.pop("net_arch", None)
        super().__init__(observation_space, action_space, lr_schedule, net_arch=dict(pi=[], vf=self.critic),
                         activation_fn=activation_fn, log_std_init=log_std_init, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        cfg = SalsaConfig(**self.salsa_config)
        self.salsa = freeze_autoencoder(SalsaNet(cfg))
        self.action_net = nn.Identity()  # the mean is the SALSA step, not a linear head
        half = 0.5 * (torch.tensor(cfg.action_high) - torch.tensor(cfg.action_low))
        self.register_buffer("log_half_range", torch.log(half).float())
        # running statistics of s_t (normalize_obs): count, mean, M2 (Chan et al.'s parallel update)
        self.register_buffer("obs_count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("obs_mean", torch.zeros(cfg.obs_dim, dtype=torch.float64))
        self.register_buffer("obs_m2", torch.zeros(cfg.obs_dim, dtype=torch.float64))
        trainable = [p for p in self.parameters() if p.requires_grad]
        self.optimizer = self.optimizer_class(trainable, lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("net_arch", None)
        data.update(salsa_config=self.salsa_config, critic=self.critic)
        return data

    # --- the SALSA step and the two heads ------------------------------------------------
    def salsa_extras(self, obs: torch.Tensor):
        """(mean action in env units, A, z, z', raw) of a batch of wrapped observations."""
        n = self.salsa.config.obs_dim
        s, prev = obs[..., :n].float(), obs[..., n:].float()
        z = self.salsa.encode(prev)
        A = self.salsa.dynamics_matrix(s, prev)
        z_next = z + (A @ z.unsqueeze(-1)).squeeze(-1)
        raw = self.salsa.decode(z_next)
        return self.salsa.from_unit(clamp_unit(raw, straight_through=True)), A, z, z_next, raw

    def _value(self, obs: torch.Tensor) -> torch.Tensor:
        """V([normalised s_t, u_{t-1}]): the critic sees the state as the dynamics network does."""
        n = self.salsa.config.obs_dim
        s = (obs[..., :n].float() - self.salsa.obs_offset) / self.salsa.obs_scale
        return self.value_net(self.mlp_extractor.forward_critic(torch.cat([s, obs[..., n:].float()], dim=-1)))

    def _dist(self, mean: torch.Tensor) -> DiagGaussianDistribution:
        return self.action_dist.proba_distribution(mean, self.log_std + self.log_half_range)

    def forward(self, obs: torch.Tensor, deterministic: bool = False):
        mean = self.salsa_extras(obs)[0]
        dist = self._dist(mean)
        actions = dist.get_actions(deterministic=deterministic)
        return actions, self._value(obs), dist.log_prob(actions)

    def get_distribution(self, obs: torch.Tensor) -> DiagGaussianDistribution:
        return self._dist(self.salsa_extras(obs)[0])

    def predict_values(self, obs: torch.Tensor) -> torch.Tensor:
        return self._value(obs)

    def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor):
        mean = self.salsa_extras(obs)[0]
        if torch.is_grad_enabled():
            self._last_obs = obs  # the regulariser's batch, at the optimiser step
        dist = self._dist(mean)
        return self._value(obs), dist.log_prob(actions), dist.entropy()

    # --- observation normalisation ---------------------------------------------------------
    def accumulate_obs_stats(self, s: np.ndarray) -> None:
        """Merge a batch of states (B, n) into the running mean and variance (not applied yet)."""
        s = torch.as_tensor(np.asarray(s, dtype=np.float64).reshape(-1, self.salsa.config.obs_dim))
        nb, mb = float(s.shape[0]), s.mean(0)
        m2b = ((s - mb) ** 2).sum(0)
        na = float(self.obs_count)
        tot = na + nb
        delta = mb - self.obs_mean
        self.obs_mean.copy_(self.obs_mean + delta * nb / tot)
        self.obs_m2.copy_(self.obs_m2 + m2b + delta ** 2 * na * nb / tot)
        self.obs_count.fill_(tot)

    def apply_obs_stats(self) -> None:
        """Set the SalsaNet's obs_offset/obs_scale (and its config, which the model file stores) to the stats."""
        if float(self.obs_count) < 2:
            return
        var = self.obs_m2 / self.obs_count
        offset = self.obs_mean.float()
        scale = torch.sqrt(var + 1e-8).float()
        self.salsa.obs_offset.copy_(offset)
        self.salsa.obs_scale.copy_(scale)
        self.sync_config()

    def sync_config(self) -> None:
        """Make the SalsaNet's config (what the model file stores) hold its obs_offset/obs_scale buffers.

        The float32 values exactly: the reader checks the config against the stored float32 arrays.
        """
        self.salsa.config.obs_offset = [float(x) for x in self.salsa.obs_offset.tolist()]
        self.salsa.config.obs_scale = [float(x) for x in self.salsa.obs_scale.tolist()]
        self.salsa_config = self.salsa.config.to_dict()


class SalsaPPO(PPO):
    """PPO with :class:`SalsaPPOPolicy` and the SALSA regularisers (see the module docstring)."""

    def __init__(self, *args, manifold_penalty: float = 0.0, spectral_penalty: float = 0.0,
                 free_penalty: float = 0.0, **kwargs):
        self.manifold_penalty = float(manifold_penalty)
        self.spectral_penalty = float(spectral_penalty)
        self.free_penalty = float(free_penalty)
        super().__init__(*args, **kwargs)

    @property
    def actor(self):
        """Return the module holding ``salsa`` (export_salsa_net reads ``model.actor.salsa``)."""
        return self.policy

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.manifold_penalty > 0 or self.spectral_penalty > 0 or self.free_penalty > 0:
            policy, algo = self.policy, self
            opt = policy.optimizer
            orig_step = opt.step

            # PPO.train has back-propagated (and freed) the loss's graph when the optimiser steps: the
            # regulariser's gradient comes from a fresh forward on the same minibatch.
            def step(*a, **k):
                obs = getattr(policy, "_last_obs", None)
                if obs is not None:
                    _mean, A, z, z_next, raw = policy.salsa_extras(obs)
                    reg, _ = salsa_regulariser(policy.salsa, A, z_next, raw, algo.manifold_penalty,
                                               algo.spectral_penalty, algo.free_penalty, z)
                    if reg.requires_grad:
                        reg.backward()
                    policy._last_obs = None
                return orig_step(*a, **k)
            opt.step = step


class ObsNormCallback(BaseCallback):
    """Accumulate the states the policy acts on, step by step; apply the statistics when the next rollout starts.

    Per step (the rollout's observations, as the buffer stores them) rather than at the rollout's end, and
    first among the callbacks: a checkpoint saved at a rollout's last step then holds that rollout's states.
    """

    def _on_rollout_start(self) -> None:
        self.model.policy.apply_obs_stats()

    def _on_step(self) -> bool:
        obs = self.locals["obs_tensor"]
        n = self.model.policy.salsa.config.obs_dim
        self.model.policy.accumulate_obs_stats(obs.detach().cpu().numpy().reshape(-1, obs.shape[-1])[:, :n])
        return True


# --------------------------------------------------------------------------- training
def make_vec_env(make_one, n_envs: int, seed: int, normalize_reward: bool = False, gamma: float = 0.99):
    """Build a DummyVecEnv of ``make_one(i)`` for i < n_envs, env i (and its action space) seeded seed + i.

    ``normalize_reward``: VecNormalize's return-based reward scaling only (observations untouched).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    venv = DummyVecEnv([(lambda i=i: make_one(i)) for i in range(n_envs)])
    venv.seed(int(seed))
    for i, e in enumerate(venv.envs):
        e.action_space.seed(int(seed) + i)
    if normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=gamma)
    return venv


def build_ppo(cfg, venv, scfg: SalsaConfig, ae_net: SalsaNet | None, pcfg: PPOConfig) -> SalsaPPO:
    """Build SalsaPPO on ``venv`` from a TrainConfig and its PPOConfig; the pretrained autoencoder installed, frozen."""
    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[pcfg.critic_activation]
    pk = dict(salsa_config=scfg.to_dict(), critic=list(cfg.critic), log_std_init=pcfg.log_std_init,
              activation_fn=act)
    model = SalsaPPO(SalsaPPOPolicy, venv, learning_rate=cfg.learning_rate, n_steps=pcfg.n_steps,
                     batch_size=pcfg.batch_size, n_epochs=pcfg.n_epochs, gamma=cfg.gamma, gae_lambda=pcfg.gae_lambda,
                     clip_range=pcfg.clip_range, ent_coef=pcfg.ent_coef, vf_coef=pcfg.vf_coef,
                     max_grad_norm=pcfg.max_grad_norm, seed=cfg.seed, device="cpu", verbose=0, policy_kwargs=pk,
                     manifold_penalty=cfg.manifold_penalty, spectral_penalty=cfg.spectral_penalty,
                     free_penalty=cfg.free_penalty)
    if ae_net is not None:
        model.policy.salsa.encoder.load_state_dict(ae_net.encoder.state_dict())
        model.policy.salsa.decoder.load_state_dict(ae_net.decoder.state_dict())
        freeze_autoencoder(model.policy.salsa)
    return model


# --------------------------------------------------------------------------- the plain-PPO baseline
def train_plain_ppo(env_id: str, seed: int, steps: int, out, hyper: dict, env_kwargs: dict | None = None,
                    eval_seeds=range(100)) -> dict:
    """Plain SB3 PPO ("MlpPolicy") with ``hyper`` (RL Zoo keys; n_envs, n_timesteps read here), evaluated.

    The same DummyVecEnv seeding as :func:`make_vec_env` (env i: seed + i), no previous action in the
    observation; ``normalize`` (the zoo's VecNormalize of observations and rewards) is applied and its
    frozen statistics are used for the evaluation. Writes ``out`` (.zip), ``<out>.json`` and, beside it,
    ``<stem>_log/progress.csv``. Returns the record.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    from salsa_ros.tools.checkpoints import log_progress_to
    from salsa_ros.tools.envs import make_env
    from salsa_ros.tools.evaluate import evaluate_policy

    torch.set_num_threads(1)
    hp = {k: v for k, v in hyper.items() if k not in ("n_timesteps", "n_envs", "normalize")}
    n_envs, normalize = int(hyper.get("n_envs", 1)), bool(hyper.get("normalize", False))
    venv = make_vec_env(lambda i: make_env(env_id, **dict(env_kwargs or {})), n_envs, seed)  # PPO(seed=) seeds torch
    if normalize:
        venv = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)))
    model = PPO("MlpPolicy", venv, seed=int(seed), device="cpu", verbose=0, **hp)
    out = Path(out)
    log_progress_to(model, out.with_name(out.stem + "_log"), resumed=False)
    t0 = time.time()
    model.learn(int(steps), log_interval=1)
    wall = time.time() - t0
    model.save(str(out))
    if normalize:
        venv.training = False

        def policy(obs, prev_action):
            o = venv.normalize_obs(np.asarray(obs, dtype=np.float32))
            return model.predict(o, deterministic=True)[0]
    else:
        policy = model
    ev = evaluate_policy(policy, env_id, list(eval_seeds))
    record = {"kind": "sb3_baseline", "algo": "ppo", "env_id": env_id, "seed": int(seed), "steps": int(steps),
              "hyperparams": dict(hyper), "train_wall_s": wall, "env_steps_per_s": steps / max(wall, 1e-9),
              "evaluation": {k: ev[k] for k in ("mean", "std", "returns", "seeds")}}
    out.with_suffix(".json").write_text(json.dumps(record, indent=1))
    venv.close()
    return record
