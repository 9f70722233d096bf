# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""SALSA actors for Stable-Baselines3 (TD3, DDPG and SAC).

The SALSA policy a_t = clip(Dec((I + A(s_t)) Enc(a_{t-1}))) needs the previous
*executed* action. SB3 policies see only the observation, so
:class:`PrevActionWrapper` appends a_{t-1} (normalised to [-1, 1]) to it:

    obs' = [s_t, u_{t-1}],   u_{-1} = to_unit(reset_action)

The wrapper recovers a_{t-1} from the action SB3 passes to ``env.step``: that
is the action after exploration noise and clipping, the same one the replay
buffer stores (in normalised units), so the buffer's (obs', action, next_obs')
triples agree with what the policy saw.

The actor holds a :class:`salsa_ros.tools.model.SalsaNet` under ``actor.salsa``
with the pretrained autoencoder frozen (``requires_grad=False``): Adam skips
parameters without gradients, and the soft target update copies frozen
weights onto identical frozen weights, so the autoencoder never changes.
Because the module is a plain SalsaNet with the library's module names,
:func:`export_salsa_net` hands it to ``salsa_ros.save_model`` unchanged and
``load_model(path).act(s, a_prev)`` reproduces the SB3 actor's deterministic
action.

Regularisers (added to the actor loss by :class:`SalsaTD3` / :class:`SalsaSAC`):

* ``manifold_penalty`` λ: λ·‖Enc(Dec(z')) − z'‖², keeps z' on the
  autoencoder's image so that ρ(I + A_t) describes how actions evolve.
* ``spectral_penalty`` μ: μ·‖A_t‖_F², a cheap upper bound on ρ(A_t)² that
  pulls A_t towards 0 wherever the return does not need it. It also pulls
  I + A_t towards I, so it pins ρ(I + A_t) near 1 by construction.
* ``free_penalty`` ν: ν·‖A_t (I − ẑẑᵀ)‖_F², ẑ = z/‖z‖. The step
  z' = (I + A_t) z depends on A_t only through A_t z, so A_t's action on the
  directions orthogonal to z is not determined by the policy at all: its
  eigenvalues are whatever training left there, and they make ρ(A_t) differ
  from seed to seed with the same actions. This removes that free part and
  leaves every action unchanged (the gradient never touches A_t z). With it
  A_t tends to the rank-one (A_t z) ẑᵀ/‖z‖, whose only non-zero eigenvalue is
  ⟨ẑ, z' − z⟩/‖z‖: ρ(A_t) becomes the latent step relative to the latent.
* ``smoothness`` (:class:`salsa_ros.tools.model.Smoothness`): CAPS's temporal and spatial terms and the
  relative latent step ‖A_t z‖/‖z‖ (:func:`salsa_ros.tools.model.smoothness_regulariser`). The temporal
  term's π(s_{t+1}) is the deterministic SALSA action at the buffer's next state with the action the
  policy took at t as its previous action; for SAC the policy is the mode (the SALSA action).

SAC (stochastic actor): the deterministic SALSA action u = clip(Dec(z')) is
the mode; the sample is tanh(atanh(u·(1−ε)) + σ(s)·ξ), ξ ~ N(0, I), i.e. SB3's
squashed diagonal Gaussian centred (in pre-tanh space) on the SALSA action,
with a state-dependent log σ from a linear head on s_t. The log-probability
is the usual tanh-corrected Gaussian one. The deterministic action differs
from the SALSA action by at most ε = 1e-6 (only at saturation, |u| = 1).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from salsa_ros.tools.model import SalsaConfig, SalsaNet, Smoothness, salsa_regulariser, smoothness_regulariser

__all__ = ["PrevActionWrapper", "SalsaActor", "SalsaTD3Policy", "SalsaTD3", "SalsaDDPG",
           "SalsaSACActor", "SalsaSACPolicy", "SalsaSAC", "export_salsa_net", "install_autoencoder",
           "freeze_autoencoder", "pretrain_autoencoder_centred"]


# --------------------------------------------------------------------------- wrapper
class PrevActionWrapper(gym.Wrapper):
    """Append the previous executed action (normalised to [-1, 1]) to the observation.

    Parameters
    ----------
    env : gymnasium.Env with a Box observation and a Box action space.
    reset_action : array_like, optional
        a_{-1} in environment units (default: the action box centre).

    """

    def __init__(self, env: gym.Env, reset_action=None):
        super().__init__(env)
        if not isinstance(env.action_space, spaces.Box) or not isinstance(env.observation_space, spaces.Box):
            raise ValueError(f"PrevActionWrapper needs Box spaces, got {env.observation_space} / {env.action_space}")
        self.low = np.asarray(env.action_space.low, dtype=np.float64)
        self.high = np.asarray(env.action_space.high, dtype=np.float64)
        ra = (self.low + self.high) / 2 if reset_action is None else np.asarray(reset_action, dtype=np.float64)
        if ra.shape != self.low.shape:
            raise ValueError(f"reset_action must have shape {self.low.shape}, got {ra.shape}")
        self.reset_action = np.clip(ra, self.low, self.high)
        ob = env.observation_space
        m = self.low.shape[0]
        self.observation_space = spaces.Box(
            low=np.concatenate([ob.low.astype(np.float32), -np.ones(m, np.float32)]),
            high=np.concatenate([ob.high.astype(np.float32), np.ones(m, np.float32)]),
            dtype=np.float32)
        self.prev_action = self.reset_action.copy()

    def to_unit(self, a) -> np.ndarray:
        return (2.0 * (np.asarray(a, np.float64) - self.low) / (self.high - self.low) - 1.0).astype(np.float32)

    def _obs(self, obs) -> np.ndarray:
        return np.concatenate([np.asarray(obs, np.float32).ravel(), self.to_unit(self.prev_action)])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.prev_action = self.reset_action.copy()
        return self._obs(obs), info

    def step(self, action):
        executed = np.clip(np.asarray(action, np.float64).reshape(self.low.shape), self.low, self.high)
        obs, reward, terminated, truncated, info = self.env.step(executed.astype(self.env.action_space.dtype))
        self.prev_action = executed
        info = dict(info)
        info["executed_action"] = executed
        return self._obs(obs), reward, terminated, truncated, info


# --------------------------------------------------------------------------- helpers
def freeze_autoencoder(net: SalsaNet) -> SalsaNet:
    for p in list(net.encoder.parameters()) + list(net.decoder.parameters()):
        p.requires_grad_(False)
    return net


def _split(salsa: SalsaNet, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    n = salsa.config.obs_dim
    return obs[..., :n], obs[..., n:]


def as_smoothness(value) -> Smoothness:
    """Return a Smoothness from None, a dict, or the list SB3's JSON save turns the NamedTuple into."""
    if value is None:
        return Smoothness()
    if isinstance(value, dict):
        return Smoothness(**value)
    return Smoothness(*value)


def _smoothness_term(salsa: SalsaNet, weights: Smoothness, obs: torch.Tensor, next_obs: torch.Tensor,
                     u: torch.Tensor, z: torch.Tensor, z_next: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """Return the smoothness terms for a batch of wrapped observations (obs' = [s, u_{t-1}]) and the actor's u there."""
    s, prev = _split(salsa, obs)
    next_s = _split(salsa, next_obs)[0]

    def policy(s_, prev_):
        return salsa.step_unit(s_, prev_, straight_through=True)[0]
    return smoothness_regulariser(policy, s, prev, next_s, u, weights, salsa.obs_scale, z, z_next)


# --------------------------------------------------------------------------- TD3 / DDPG actor
class SalsaActor(Actor):
    """TD3 actor whose output is the SALSA step; ``self.salsa`` is a SalsaNet."""

    def __init__(self, observation_space, action_space, net_arch, features_extractor, features_dim,
                 activation_fn=nn.ReLU, normalize_images=True, salsa_config: dict | None = None):
        super().__init__(observation_space, action_space, net_arch, features_extractor, features_dim,
                         activation_fn, normalize_images)
        del self.mu
        if salsa_config is None:
            raise ValueError("SalsaActor needs salsa_config (a SalsaConfig dict)")
        self.salsa_config = dict(salsa_config)
        self.salsa = freeze_autoencoder(SalsaNet(SalsaConfig(**self.salsa_config)))
        cfg = self.salsa.config
        if features_dim != cfg.obs_dim + cfg.action_dim:
            raise ValueError(f"observation length {features_dim} != obs_dim {cfg.obs_dim} + action_dim "
                             f"{cfg.action_dim}; wrap the env in PrevActionWrapper")

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(salsa_config=self.salsa_config)
        return data

    def forward_extras(self, obs: torch.Tensor):
        """(u_t, A_t, z, z', raw) for a batch of wrapped observations."""
        features = self.extract_features(obs, self.features_extractor)
        s, prev = _split(self.salsa, features)
        return self.salsa.step_unit(s, prev, straight_through=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.forward_extras(obs)[0]


class _SalsaPolicyMixin:
    """An SB3 policy whose actor is ``actor_class``, built with the extra kwarg ``salsa_config`` (dict).

    Put before the SB3 policy class in the bases: only ``make_actor`` and the
    constructor parameters (so that save/load keep ``salsa_config``) change.
    """

    actor_class: type

    def __init__(self, *args, salsa_config: dict | None = None, **kwargs):
        self.salsa_config = salsa_config  # before super().__init__: _build runs inside it
        super().__init__(*args, **kwargs)

    def _salsa_actor_kwargs(self) -> dict[str, Any]:
        """Return the actor's extra constructor kwargs (also saved with the policy, so load rebuilds it)."""
        return {"salsa_config": self.salsa_config}

    def make_actor(self, features_extractor=None):
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return self.actor_class(**actor_kwargs, **self._salsa_actor_kwargs()).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._salsa_actor_kwargs())
        return data


class SalsaTD3Policy(_SalsaPolicyMixin, TD3Policy):
    """TD3Policy (also DDPG's) with :class:`SalsaActor`. Extra kwarg: ``salsa_config`` (dict)."""

    actor_class = SalsaActor


class SalsaTD3(TD3):
    """TD3 with optional SALSA actor regularisers (see module docstring).

    Only the actor loss differs from ``stable_baselines3.TD3.train``.
    """

    def __init__(self, *args, manifold_penalty: float = 0.0, spectral_penalty: float = 0.0,
                 free_penalty: float = 0.0, smoothness: Smoothness | dict | None = None, **kwargs):
        self.manifold_penalty = float(manifold_penalty)
        self.spectral_penalty = float(spectral_penalty)
        self.free_penalty = float(free_penalty)
        self.smoothness = as_smoothness(smoothness)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.smoothness = as_smoothness(getattr(self, "smoothness", None))  # load() restores it as a list
        # The frozen autoencoder is the same in the actor and its target (install_autoencoder copies it into
        # both): the soft update averages only the trained weights, which also keeps the two copies equal bit for bit.
        pairs = [(p, q) for p, q in zip(self.actor.parameters(), self.actor_target.parameters()) if p.requires_grad]
        self._actor_trained = [p for p, _ in pairs]
        self._actor_target_trained = [q for _, q in pairs]

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses, reg_logs = [], [], {}
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            with torch.no_grad():
                noise = replay_data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(replay_data.next_observations) + noise).clamp(-1, 1)
                next_q = torch.cat(self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q, _ = torch.min(next_q, dim=1, keepdim=True)
                target_q = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q
            current_q = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                u, A, z, z_next, raw = self.actor.forward_extras(replay_data.observations)
                actor_loss = -self.critic.q1_forward(replay_data.observations, u).mean()
                actor_losses.append(actor_loss.item())
                reg, logs = salsa_regulariser(self.actor.salsa, A, z_next, raw, self.manifold_penalty,
                                              self.spectral_penalty, self.free_penalty, z)
                if self.smoothness.active:
                    sm, sm_logs = _smoothness_term(self.actor.salsa, self.smoothness, replay_data.observations,
                                                   replay_data.next_observations, u, z, z_next)
                    reg = reg + sm
                    logs.update(sm_logs)
                for k, v in logs.items():
                    reg_logs.setdefault(k, []).append(v)
                self.actor.optimizer.zero_grad()
                (actor_loss + reg).backward()
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self._actor_trained, self._actor_target_trained, self.tau)
                polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        for k, v in reg_logs.items():
            self.logger.record(f"train/{k}", np.mean(v))


class SalsaDDPG(SalsaTD3):
    """DDPG as SB3 defines it: TD3 with one critic, policy_delay=1 and no target smoothing."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("policy_kwargs", {})
        kwargs["policy_kwargs"] = dict(kwargs["policy_kwargs"], n_critics=1)
        super().__init__(*args, policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0, **kwargs)


# --------------------------------------------------------------------------- SAC
class SalsaSACActor(SACActor):
    """Squashed Gaussian actor centred (pre-tanh) on the SALSA action (see module docstring)."""

    EPS = 1e-6

    def __init__(self, observation_space, action_space, net_arch, features_extractor, features_dim,
                 activation_fn=nn.ReLU, use_sde=False, log_std_init=-3.0, full_std=True,
                 use_expln=False, clip_mean=2.0, normalize_images=True, salsa_config: dict | None = None,
                 saturation_margin: float = EPS):
        if use_sde:
            raise ValueError("SalsaSACActor does not support gSDE")
        if salsa_config is None:
            raise ValueError("SalsaSACActor needs salsa_config")
        super().__init__(observation_space, action_space, [], features_extractor, features_dim,
                         activation_fn, False, log_std_init, full_std, use_expln, clip_mean, normalize_images)
        del self.mu, self.log_std, self.latent_pi
        self.net_arch = net_arch
        self.salsa_config = dict(salsa_config)
        self.salsa = freeze_autoencoder(SalsaNet(SalsaConfig(**self.salsa_config)))
        cfg = self.salsa.config
        if features_dim != cfg.obs_dim + cfg.action_dim:
            raise ValueError(f"observation length {features_dim} != obs_dim + action_dim; use PrevActionWrapper")
        # the mode is u (1 - margin): atanh's slope 1 / (1 - u^2) at a saturated u is what the margin bounds
        self.saturation_margin = float(saturation_margin)
        if not 0.0 < self.saturation_margin < 1.0:
            raise ValueError(f"saturation_margin must be in (0, 1), got {saturation_margin!r}")
        self.log_std_head = nn.Linear(cfg.obs_dim, cfg.action_dim)
        nn.init.zeros_(self.log_std_head.weight)
        nn.init.constant_(self.log_std_head.bias, float(log_std_init))
        self._last_obs = None

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(salsa_config=self.salsa_config, net_arch=self.net_arch, saturation_margin=self.saturation_margin)
        return data

    def forward_extras(self, obs):
        features = self.extract_features(obs, self.features_extractor)
        s, prev = _split(self.salsa, features)
        return (s,) + tuple(self.salsa.step_unit(s, prev, straight_through=True))

    def get_action_dist_params(self, obs):
        s, u, A, z, z_next, raw = self.forward_extras(obs)
        u = u * (1.0 - self.saturation_margin)
        mean = 0.5 * (torch.log1p(u) - torch.log1p(-u))  # atanh
        log_std = self.log_std_head(s).clamp(-20.0, 2.0)
        return mean, log_std, {"A": A, "z_next": z_next, "raw": raw}

    def forward(self, obs, deterministic: bool = False):
        mean, log_std, _ = self.get_action_dist_params(obs)
        return self.action_dist.actions_from_params(mean, log_std, deterministic=deterministic)

    def action_log_prob(self, obs):
        mean, log_std, extras = self.get_action_dist_params(obs)
        if torch.is_grad_enabled():  # the actor-loss call, not the no-grad target computation
            self._last_obs = obs
        return self.action_dist.log_prob_from_params(mean, log_std)


class SalsaSACPolicy(_SalsaPolicyMixin, SACPolicy):
    """SACPolicy with :class:`SalsaSACActor`. Extra kwargs: ``salsa_config``, ``saturation_margin``."""

    actor_class = SalsaSACActor

    def __init__(self, *args, saturation_margin: float = SalsaSACActor.EPS, **kwargs):
        self.saturation_margin = float(saturation_margin)  # before super().__init__: _build runs inside it
        super().__init__(*args, **kwargs)

    def _salsa_actor_kwargs(self) -> dict[str, Any]:
        return {**super()._salsa_actor_kwargs(), "saturation_margin": self.saturation_margin}


class SalsaSAC(SAC):
    """SAC whose actor loss carries the SALSA regularisers."""

    def __init__(self, *args, manifold_penalty: float = 0.0, spectral_penalty: float = 0.0,
                 free_penalty: float = 0.0, smoothness: Smoothness | dict | None = None, **kwargs):
        self.manifold_penalty = float(manifold_penalty)
        self.spectral_penalty = float(spectral_penalty)
        self.free_penalty = float(free_penalty)
        self.smoothness = as_smoothness(smoothness)
        super().__init__(*args, **kwargs)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        # SAC.train does not hand the batch's next observations to the actor loss; keep the last sample's
        # for the temporal smoothness term (the buffer is re-wrapped when --resume loads a new one).
        rb = self.replay_buffer
        if getattr(rb, "_salsa_sample_kept", None) is not rb:
            orig_sample, actor = rb.sample, self.actor

            def sample(*a, **k):
                data = orig_sample(*a, **k)
                actor._last_next_obs = data.next_observations
                return data
            rb.sample = sample
            rb._salsa_sample_kept = rb
        super().train(gradient_steps, batch_size)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.smoothness = as_smoothness(getattr(self, "smoothness", None))  # load() restores it as a list
        opt = self.actor.optimizer
        actor = self.actor
        algo = self
        orig_step = opt.step

        # SAC.train builds the actor loss from action_log_prob and has already
        # back-propagated it (freeing that graph) when the actor optimiser steps;
        # add the regulariser's gradient from a fresh forward on the same batch.
        # The weights are read at each step (set after construction, or restored by load).
        def step(*a, **k):
            obs = getattr(actor, "_last_obs", None)
            if obs is not None and algo.regularised:
                _s, u, A, z, z_next, raw = actor.forward_extras(obs)
                reg, _ = salsa_regulariser(actor.salsa, A, z_next, raw, algo.manifold_penalty,
                                           algo.spectral_penalty, algo.free_penalty, z)
                if algo.smoothness.active:
                    reg = reg + _smoothness_term(actor.salsa, algo.smoothness, obs, actor._last_next_obs,
                                                 u, z, z_next)[0]
                if reg.requires_grad:
                    reg.backward()
            actor._last_obs = None
            return orig_step(*a, **k)
        opt.step = step

    @property
    def regularised(self) -> bool:
        """Whether any term is added to the actor loss."""
        return self.manifold_penalty > 0 or self.spectral_penalty > 0 or self.free_penalty > 0 or self.smoothness.active


# --------------------------------------------------------------------------- export
def export_salsa_net(model) -> SalsaNet:
    """Return a standalone copy of the trained actor's SalsaNet (same module names)."""
    actor = model.actor if hasattr(model, "actor") else model
    src = actor.salsa
    net = SalsaNet(SalsaConfig(**src.config.to_dict()))
    net.load_state_dict({k: v.detach().cpu().clone() for k, v in src.state_dict().items()})
    return net.eval()


def install_autoencoder(model, ae_net: SalsaNet) -> None:
    """Copy a pretrained autoencoder into the actor (and its target), frozen."""
    enc = ae_net.encoder.state_dict()
    dec = ae_net.decoder.state_dict()
    for actor in (model.actor, getattr(model, "actor_target", None)):
        if actor is None:
            continue
        actor.salsa.encoder.load_state_dict(enc)
        actor.salsa.decoder.load_state_dict(dec)
        freeze_autoencoder(actor.salsa)


def pretrain_autoencoder_centred(net: SalsaNet, steps: int = 20000, batch_size: int = 1024, lr: float = 3e-3,
                                 seed: int = 0, centre_unit=None, centre_weight: float = 1.0,
                                 progress=None) -> float:
    """Autoencoder training with an anchor ‖Enc(u_c)‖² so that Dec(0) ≈ u_c.

    Used by the ``centre_latent`` option: with Enc(u_c) = 0, contracting
    latent dynamics (ρ(I + A_t) < 1) drive the action to u_c (e.g. zero torque
    upright), instead of requiring an eigenvalue 1 to hold a steady action.
    z = 0 is then a fixed point, so the reset action must be away from u_c.
    Returns the final training reconstruction loss.
    """
    gen = torch.Generator().manual_seed(seed)
    m = net.config.action_dim
    uc = torch.zeros(1, m) if centre_unit is None else torch.as_tensor(centre_unit, dtype=torch.float32).reshape(1, m)
    params = list(net.encoder.parameters()) + list(net.decoder.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, steps), eta_min=lr * 1e-3)
    rec = float("nan")
    for it in range(steps):
        u = torch.rand(batch_size, m, generator=gen) * 2 - 1
        recl = ((net.decode(net.encode(u)) - u) ** 2).mean()
        loss = recl + centre_weight * net.encode(uc).pow(2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        rec = float(recl)
        if progress is not None:
            progress(it, float(loss))
    return rec
