# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The SALSA latent-action policy in torch.

One control step (paper Algorithm 1, with the executed action re-encoded):

    z   = Enc(a_{t-1})            encoder ends in tanh, so z is in (-1, 1)^h
    A_t = 2 tanh(N(s_t))          every entry of A_t is in (-2, 2)
    z'  = (I + A_t) z             the one-step propagator M_t = I + A_t
    a_t = clip(Dec(z'))           clipped only after decoding

Actions are handled in normalised units u in [-1, 1]^m inside the networks and
converted from and to environment units with the action box's bounds.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from salsa_ros.runtime.model_file import SalsaConfig, StepResult  # noqa: F401  (the schema lives with the file format)

# The paper's network-architecture table (appendix 'Experimental and
# Implementation Details'). Keys are the environment families.
PAPER_ARCHITECTURES = {
    "Pendulum": dict(actor=[100, 100, 100], critic=[100, 100, 100], encoder=[40, 40], decoder=[100, 100]),
    "LunarLander": dict(actor=[40, 40, 40], critic=[40, 40, 40], encoder=[40, 40], decoder=[100, 100]),
    "CartPole": dict(actor=[100, 100], critic=[100, 100], encoder=[40, 40], decoder=[100, 100]),
    "BipedalWalker": dict(actor=[400, 300], critic=[400, 300], encoder=[100, 100], decoder=[200, 200]),
    "Humanoid": dict(actor=[400, 200, 100], critic=[400, 200, 100], encoder=[256, 256], decoder=[256, 256]),
}


def paper_architecture(env_id: str) -> dict:
    """Return the paper's architecture for an environment id (Pendulum's if unknown)."""
    for family, arch in PAPER_ARCHITECTURES.items():
        if family.lower() in env_id.lower():
            return {k: list(v) for k, v in arch.items()}
    return {k: list(v) for k, v in PAPER_ARCHITECTURES["Pendulum"].items()}


def mlp(sizes: Sequence[int], out_activation: nn.Module | None = None) -> nn.Sequential:
    """Build a ReLU MLP through ``sizes``; the last layer is linear unless ``out_activation``."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


def apply_mlp(seq: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """Run an :func:`mlp` layer by layer, the same as ``seq(x)``.

    It calls the layers' functions directly: SB3 runs the actor on one observation per
    environment step, where nn.Module's call machinery cost more than these small layers
    (bench/bench_train_throughput.py). Module hooks on the layers do not fire.
    """
    for layer in seq:
        kind = type(layer)
        if kind is nn.Linear:
            x = F.linear(x, layer.weight, layer.bias)
        elif kind is nn.ReLU:
            x = torch.relu(x)
        elif kind is nn.Tanh:
            x = torch.tanh(x)
        else:
            x = layer(x)
    return x


class _OneSidedStraightThroughClamp(torch.autograd.Function):
    """clamp(x, -1, 1) with a one-sided straight-through backward.

    The backward passes the gradient unless x is already outside the box and
    the descent step would push it further out.

    A hard clamp has zero gradient outside [-1, 1], so once the decoder
    overshoots the critic can no longer pull it back (the prototype saw 16-22%
    of states stuck there and raw outputs drifting to 3.5). Plain
    straight-through lets it drift further out instead. This keeps the
    gradient that moves it back towards the box.
    """

    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return x.clamp(-1.0, 1.0)

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        # Descent moves x by -grad: outward above +1 when grad < 0, below -1 when grad > 0.
        outward = ((x > 1.0) & (grad < 0)) | ((x < -1.0) & (grad > 0))
        return grad.masked_fill(outward, 0.0)


def clamp_unit(x: torch.Tensor, straight_through: bool = True) -> torch.Tensor:
    """Clip normalised actions to [-1, 1] (see _OneSidedStraightThroughClamp)."""
    if straight_through and x.requires_grad:
        return _OneSidedStraightThroughClamp.apply(x)
    return x.clamp(-1.0, 1.0)


class SalsaNet(nn.Module):
    """Autoencoder plus latent-dynamics network, with the action box as buffers."""

    def __init__(self, config: SalsaConfig):
        super().__init__()
        self.config = config
        m, h, n = config.action_dim, config.latent_dim, config.obs_dim
        self.encoder = mlp([m, *config.encoder_hidden, h], nn.Tanh())
        self.decoder = mlp([h, *config.decoder_hidden, m])
        n_in = n + (m if config.dynamics_uses_prev_action else 0)
        self.dynamics_net = mlp([n_in, *config.dynamics_hidden, h * h])
        f32 = torch.float32
        self.register_buffer("action_low", torch.tensor(config.action_low, dtype=f32))
        self.register_buffer("action_high", torch.tensor(config.action_high, dtype=f32))
        self.register_buffer("obs_offset", torch.tensor(config.obs_offset, dtype=f32))
        self.register_buffer("obs_scale", torch.tensor(config.obs_scale, dtype=f32))

    def train(self, mode: bool = True) -> "SalsaNet":
        """Set the training flag of this net and all its layers, like ``nn.Module.train``, but flatly.

        Every layer here (Linear, ReLU, Tanh) computes the same in both modes, and SB3 switches the
        policy's mode two or three times per environment step; nn.Module's recursive walk over the
        actor's and the target actor's SalsaNet layers was about a tenth of a SALSA-TD3 training step
        (bench/bench_train_throughput.py).
        """
        if not isinstance(mode, bool):
            raise ValueError("training mode is expected to be boolean")
        for layer in self.modules():
            object.__setattr__(layer, "training", mode)  # the flag only: nn.Module.__setattr__'s checks are the cost
        return self

    # --- action normalisation -------------------------------------------------
    def to_unit(self, action: torch.Tensor) -> torch.Tensor:
        """Environment units -> [-1, 1]."""
        return 2.0 * (action - self.action_low) / (self.action_high - self.action_low) - 1.0

    def from_unit(self, u: torch.Tensor) -> torch.Tensor:
        """[-1, 1] -> environment units."""
        return self.action_low + (u + 1.0) * 0.5 * (self.action_high - self.action_low)

    # --- networks ---------------------------------------------------------------
    def encode(self, u: torch.Tensor) -> torch.Tensor:
        return apply_mlp(self.encoder, u)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return apply_mlp(self.decoder, z)

    def dynamics_input(self, obs: torch.Tensor, prev_unit: torch.Tensor | None) -> torch.Tensor:
        x = (obs - self.obs_offset) / self.obs_scale
        if self.config.dynamics_uses_prev_action:
            if prev_unit is None:
                raise ValueError("this model's dynamics network needs prev_action")
            x = torch.cat([x, prev_unit], dim=-1)
        return x

    def dynamics_matrix(self, obs: torch.Tensor, prev_unit: torch.Tensor | None = None) -> torch.Tensor:
        """A_t = 2 tanh(N(s_t)), shape (..., h, h)."""
        h = self.config.latent_dim
        out = apply_mlp(self.dynamics_net, self.dynamics_input(obs, prev_unit))
        return 2.0 * torch.tanh(out).reshape(*out.shape[:-1], h, h)

    def step_unit(self, obs: torch.Tensor, prev_unit: torch.Tensor,
                  straight_through: bool = True
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Take the latent step in normalised units; return (u_t, A, z, z', raw u_t)."""
        z = self.encode(prev_unit)
        A = self.dynamics_matrix(obs, prev_unit)
        z_next = z + (A @ z.unsqueeze(-1)).squeeze(-1)
        raw = self.decode(z_next)
        return clamp_unit(raw, straight_through), A, z, z_next, raw

    def step(self, obs: torch.Tensor, prev_action: torch.Tensor) -> StepResult:
        """One control step from environment-unit inputs (batched)."""
        prev_unit = self.to_unit(prev_action)
        u, A, z, z_next, raw = self.step_unit(obs, prev_unit)
        return StepResult(self.from_unit(u), A, z, z_next, raw)

    def reconstruct(self, u: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(u))


def torch_net(model) -> SalsaNet:
    """Build the torch SalsaNet of a loaded model file's weights (``salsa_ros.load_model``), float64, frozen."""
    net = SalsaNet(model.config)
    net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in model.arrays.items()})
    net = net.double().eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net


def salsa_regulariser(salsa: SalsaNet, A: torch.Tensor, z_next: torch.Tensor, raw: torch.Tensor,
                      manifold_penalty: float, spectral_penalty: float, free_penalty: float = 0.0,
                      z: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """Compute the SALSA regularisers (salsa_ros.tools.sb3_salsa describes each); return (loss term, scalars to log).

    ``raw`` is Dec(z') from the forward pass, so the gap costs one encoder pass.
    """
    term = torch.zeros((), dtype=A.dtype)
    logs = {}
    if manifold_penalty > 0:
        gap2 = (salsa.encode(raw) - z_next).pow(2).sum(-1).mean()
        term = term + manifold_penalty * gap2
        logs["manifold_gap2"] = float(gap2.detach())
    if spectral_penalty > 0:
        fro2 = A.pow(2).sum((-2, -1)).mean()
        term = term + spectral_penalty * fro2
        logs["A_fro2"] = float(fro2.detach())
    if free_penalty > 0:
        zh = z / z.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        free = A - (A @ zh.unsqueeze(-1)) * zh.unsqueeze(-2)     # A (I - zh zh^T)
        free2 = free.pow(2).sum((-2, -1)).mean()
        term = term + free_penalty * free2
        logs["A_free_fro2"] = float(free2.detach())
    return term, logs


class Smoothness(NamedTuple):
    """Weights of the smoothness terms on the actor loss (all 0: off); salsa_ros.tools.sb3_salsa applies them."""

    temporal: float = 0.0
    """λ_T in λ_T·E‖π(s_t, u_{t-1}) − π(s_{t+1}, π(s_t, u_{t-1}))‖ (CAPS's temporal term)."""
    spatial: float = 0.0
    """λ_S in λ_S·E‖π(s, u_{t-1}) − π(s̃, u_{t-1})‖, s̃ ~ N(s, (σ·obs_scale)²) (CAPS's spatial term)."""
    sigma: float = 0.05
    """σ of the spatial term's state perturbation, in units of the model's obs_scale."""
    latent_step: float = 0.0
    """κ in κ·E‖A_t z‖ / ‖z‖: the relative latent step (z' − z = A_t z; 0 for a steady action)."""

    @property
    def active(self) -> bool:
        return self.temporal > 0 or self.spatial > 0 or self.latent_step > 0


def smoothness_regulariser(policy, s: torch.Tensor, prev_u: torch.Tensor, next_s: torch.Tensor | None,
                           u: torch.Tensor, weights: Smoothness, obs_scale: torch.Tensor | float = 1.0,
                           z: torch.Tensor | None = None, z_next: torch.Tensor | None = None,
                           generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict]:
    """Return (loss term, scalars to log) of the smoothness terms; batched over the leading dim.

    ``policy(s, prev_u) -> u`` is the deterministic action in normalised units and ``u`` its value at
    (s, prev_u). The SALSA action depends on the previous action, so π(s_{t+1}) of CAPS's temporal
    term is fed the next state *and the action the policy took at t* (``u``, not the replay buffer's
    noisy executed one): a policy that alternates its command, u_{t+1} = −u_t, is then penalised even
    where the state barely moves, which is the chatter at the equilibrium. Distances are Euclidean
    norms, not squared, as in CAPS (Mysore et al. 2021), so a per-step |Δu| is what is penalised.
    The spatial term perturbs the state only, the previous action stays.
    """
    term = torch.zeros((), dtype=u.dtype)
    logs = {}
    if weights.temporal > 0:
        if next_s is None:
            raise ValueError("the temporal smoothness term needs the next states")
        lt = (policy(next_s, u) - u).norm(dim=-1).mean()
        term = term + weights.temporal * lt
        logs["smooth_temporal"] = float(lt.detach())
    if weights.spatial > 0:
        noise = torch.randn(s.shape, generator=generator, dtype=s.dtype)
        ls = (policy(s + weights.sigma * obs_scale * noise, prev_u) - u).norm(dim=-1).mean()
        term = term + weights.spatial * ls
        logs["smooth_spatial"] = float(ls.detach())
    if weights.latent_step > 0:
        if z is None or z_next is None:
            raise ValueError("the latent-step term needs z and z'")
        ll = ((z_next - z).norm(dim=-1) / z.norm(dim=-1).clamp_min(1e-6)).mean()
        term = term + weights.latent_step * ll
        logs["smooth_latent_step"] = float(ll.detach())
    return term, logs


def action_grid(action_dim: int, points_per_dim: int | None = None, max_points: int = 20000) -> np.ndarray:
    """Return a regular grid over [-1, 1]^m (normalised units), at most ``max_points``."""
    if points_per_dim is None:
        points_per_dim = max(2, int(np.floor(max_points ** (1.0 / action_dim))))
    axes = [np.linspace(-1.0, 1.0, points_per_dim)] * action_dim
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, action_dim)


class ZeroLatentCheck(NamedTuple):
    min_norm: float
    """min over the grid of ||Enc(u)||."""
    argmin_action: np.ndarray
    """The grid action (environment units) closest to encoding to 0."""
    enc_reset_norm: float
    """||Enc(reset action)||; the first step of an episode starts from it."""
    ok: bool
    """min_norm >= threshold."""
    threshold: float


def check_zero_latent(net: SalsaNet, threshold: float = 0.05, points_per_dim: int | None = None) -> ZeroLatentCheck:
    """Catch the z = 0 pitfall: z = 0 is a fixed point of z' = (I + A) z.

    Any action whose encoding is near 0 is (nearly) absorbing: whatever A_t the
    dynamics network outputs, the next latent stays near 0, so the policy gets
    stuck at Dec(0). Reports the minimum ||Enc(u)|| over a grid of valid
    actions and ||Enc(reset action)||.
    """
    grid = action_grid(net.config.action_dim, points_per_dim)
    with torch.no_grad():
        u = torch.as_tensor(grid, dtype=torch.float32)
        norms = net.encode(u).norm(dim=-1).numpy()
        reset = torch.tensor(net.config.reset_action, dtype=torch.float32)
        reset_norm = float(net.encode(net.to_unit(reset)).norm())
        i = int(np.argmin(norms))
        arg = net.from_unit(u[i]).numpy()
    mn = float(norms[i])
    return ZeroLatentCheck(mn, arg, reset_norm, bool(min(mn, reset_norm) >= threshold), threshold)


def pretrain_autoencoder(net: SalsaNet, steps: int = 20000, batch_size: int = 1024, lr: float = 3e-3,
                         actions_unit: np.ndarray | None = None, seed: int = 0,
                         min_latent_norm: float = 0.0, progress=None) -> dict:
    """Train the action autoencoder on uniform actions (or the given ones).

    Adam with cosine decay, MSE in normalised units. ``min_latent_norm`` adds a
    hinge penalty on ||Enc(u)|| below that value, keeping every valid action
    away from the absorbing latent z = 0. Returns the final grid MSE and the
    zero-latent check.
    """
    gen = torch.Generator().manual_seed(seed)
    m = net.config.action_dim
    params = list(net.encoder.parameters()) + list(net.decoder.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, steps), eta_min=lr * 1e-3)
    data = None if actions_unit is None else torch.as_tensor(actions_unit, dtype=torch.float32)
    for it in range(steps):
        if data is None:
            u = torch.rand(batch_size, m, generator=gen) * 2 - 1
        else:
            u = data[torch.randint(0, len(data), (batch_size,), generator=gen)]
        z = net.encode(u)
        loss = ((net.decode(z) - u) ** 2).mean()
        if min_latent_norm > 0:
            loss = loss + torch.relu(min_latent_norm - z.norm(dim=-1)).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None:
            progress(it, loss.item())
    with torch.no_grad():
        grid = torch.as_tensor(action_grid(m), dtype=torch.float32)
        mse = float(((net.reconstruct(grid) - grid) ** 2).mean())
        max_err = float(((net.reconstruct(grid) - grid) ** 2).mean(-1).max())
    return {"recon_mse": mse, "recon_max_mse": max_err, "zero_latent": check_zero_latent(net)._asdict()}
