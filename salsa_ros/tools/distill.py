# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""Fit a SALSA model to an existing policy, non-invasively; ``salsa-distill``.

The source policy is only observed: (obs, action) sequences are collected by
rolling out a Stable-Baselines3 model, or read from logs (npz or CSV). Then

1. the action autoencoder is pretrained on the logged actions (normalised to
   [-1, 1]; a share of uniform actions is mixed in so that actions just
   outside the logged range still reconstruct), with a hinge that keeps
   ||Enc(u)|| away from the absorbing latent 0;
2. with the autoencoder frozen, the dynamics network N is fitted by Adam on

       L = mean_t || clip(Dec((I + A(s_t)) Enc(u_{t-1}))) - u_t ||^2,
       A(s) = 2 tanh(N(s)),

   in normalised units, with u_{-1} the reset action (the box centre) at
   episode starts. The clip is the executed clip (one-sided
   straight-through, see salsa_ros.tools.model.clamp_unit), so a saturated source
   action is matched by any output beyond the bound.

Fidelity is reported as the per-step action RMSE on held-out episodes (the
last ``holdout`` fraction of episodes, never seen in training), next to the
RMSE of simply repeating the previous action, and, from the command line,
as the distilled policy's closed-loop return next to the source's on the
same evaluation seeds.

Sources
-------
A policy file rolled out on ``--env`` (salsa_ros.tools.policies): ``--sb3`` (a
Stable-Baselines3 zip; the algorithm is read from it), ``--torchscript`` (preferred for
torch: ``torch.jit.load`` runs no pickled Python), ``--torch`` (a ``state_dict`` into
``--torch-class module:Name``, tensors only; or, with ``--trust-pickle``, a whole module
saved with ``torch.save``, which executes code from the file), ``--onnx`` (onnxruntime).
Or logged data, where ``--env`` is optional: the action box then comes from
``--action-low``/``--action-high`` or, failing those, from the logged actions' range.

Data formats
------------
npz: observations (N, n), actions (N, m) in env units, and either episode
(N,) ids or episode_start (N,) flags; optionally the action executed before
each step (N, m) (default: the previous row's action, the reset action at
episode starts). Key names are found among ``NPZ_KEYS`` (``obs`` or ``observations``,
``action`` or ``actions``, ...) or named with ``--obs-key``, ``--action-key``,
``--episode-key``, ``--episode-start-key``, ``--prev-action-key``.
CSV: a header naming columns ``obs_0..obs_{n-1}``, ``action_0..``, and
``episode`` or ``episode_start`` (``prev_action_*`` optional); the same flags
rename the prefixes and columns.

Command line::

    salsa-distill --sb3 results/baselines/pendulum_td3.zip --env Pendulum-v1 \
        --episodes 60 --noise 0.1 --out runs/distill/pendulum_td3_h3.npz
    salsa-distill --onnx policy.onnx --env my_envs:PointMass-v0 --out model.npz
    salsa-distill --npz logs.npz --obs-key states --action-key commands --out model.npz   # no env needed
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shlex
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
import torch

from salsa_ros.tools.model import (SalsaConfig, SalsaNet, check_zero_latent, paper_architecture, pretrain_autoencoder,
                                   salsa_regulariser)


class SequenceData(NamedTuple):
    """Logged sequences, all in environment units, N rows."""

    obs: np.ndarray
    """(N, n) observations s_t."""
    actions: np.ndarray
    """(N, m) source actions a_t (the targets)."""
    episode_starts: np.ndarray
    """(N,) bool, True where an episode begins."""
    prev_actions: np.ndarray | None
    """(N, m) action executed before row t, or None (derive from ``actions``)."""


@dataclass
class DistillReport:
    """What a distillation achieved; RMSEs are in normalised action units."""

    heldout_rmse: float
    """Per-step action RMSE on the held-out episodes (teacher-forced prev action)."""
    train_rmse: float
    """The same on the training episodes."""
    heldout_rmse_env: list
    """Held-out RMSE per action dimension, in environment units."""
    copy_prev_rmse: float
    """Held-out RMSE of predicting a_t = a_{t-1}, for scale."""
    n_train: int
    """Training rows."""
    n_heldout: int
    """Held-out rows (0 when there is a single episode: then heldout = train)."""
    n_episodes_train: int
    n_episodes_heldout: int
    ae_recon_mse: float
    """Autoencoder MSE over a grid of the action box."""
    zero_latent_ok: bool
    """min ||Enc(u)|| over the box and ||Enc(reset)|| stay above the threshold."""
    heldout_gap_median: float
    """Median manifold gap ||Enc(Dec(z')) - z'|| on the held-out steps (readouts mean something below ~0.05)."""
    manifold_penalty: float
    free_penalty: float
    steps: int
    ae_steps: int
    latent_dim: int
    seed: int
    wall_s: float

    def to_dict(self) -> dict:
        return asdict(self)


# --- data ---------------------------------------------------------------------------
def _starts_from(episode=None, episode_start=None, n: int = 0) -> np.ndarray:
    if episode_start is not None:
        s = np.asarray(episode_start).astype(bool).reshape(-1)
    elif episode is not None:
        e = np.asarray(episode).reshape(-1)
        s = np.ones(len(e), dtype=bool)
        s[1:] = e[1:] != e[:-1]
    else:
        raise ValueError("need 'episode' ids or 'episode_start' flags")
    if len(s) != n:
        raise ValueError(f"episode markers have length {len(s)}, expected {n}")
    if n:
        s = s.copy()
        s[0] = True
    return s


def validate_sequences(obs, actions, episode_starts, prev_actions=None) -> SequenceData:
    """Check shapes and finiteness; returns float64 SequenceData."""
    o = np.asarray(obs, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    if o.ndim != 2 or o.shape[0] == 0:
        raise ValueError(f"obs must be (N, n) with N >= 1, got shape {o.shape}")
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != o.shape[0]:
        raise ValueError(f"actions must be (N, m) with N = {o.shape[0]}, got shape {a.shape}")
    for name, x in (("obs", o), ("actions", a)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} contains NaN or Inf")
    s = np.asarray(episode_starts).astype(bool).reshape(-1)
    if s.shape != (o.shape[0],):
        raise ValueError(f"episode_starts must be ({o.shape[0]},), got shape {s.shape}")
    s = s.copy()
    s[0] = True
    p = None
    if prev_actions is not None:
        p = np.asarray(prev_actions, dtype=np.float64).reshape(a.shape)
        if not np.all(np.isfinite(p)):
            raise ValueError("prev_actions contains NaN or Inf")
    return SequenceData(o, a, s, p)


NPZ_KEYS = {"obs": ("obs", "observations", "observation", "states", "state"),
            "action": ("action", "actions"), "episode": ("episode", "episodes"),
            "episode_start": ("episode_start", "episode_starts"), "prev_action": ("prev_action", "prev_actions")}
"""The array names ``load_npz`` looks for, in order, when a key is not given (salsa-analyze accepts the same)."""


def _key(keys: set, kind: str, given: str | None, path, required: bool) -> str | None:
    if given:
        if given not in keys:
            raise ValueError(f"{path}: no array {given!r} (--{kind.replace('_', '-')}-key); it has {sorted(keys)}")
        return given
    for k in NPZ_KEYS[kind]:
        if k in keys:
            return k
    if required:
        raise ValueError(f"{path}: no {kind} array: expected one of {list(NPZ_KEYS[kind])} or "
                         f"--{kind.replace('_', '-')}-key NAME; it has {sorted(keys)}")
    return None


def load_npz(path, keys: dict | None = None) -> SequenceData:
    """Read logged sequences from an npz file (see the module docstring); never unpickles.

    ``keys`` maps ``obs``, ``action``, ``episode``, ``episode_start``, ``prev_action`` to the
    array names of this file (missing ones are looked up among ``NPZ_KEYS``). With neither
    episode ids nor start flags the whole file is one episode.
    """
    keys = dict(keys or {})
    try:
        f = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable npz file ({e})") from None
    with f:
        have = set(f.files)
        k = {kind: _key(have, kind, keys.get(kind), path, kind in ("obs", "action"))
             for kind in ("obs", "action", "episode", "episode_start", "prev_action")}
        obs, act = f[k["obs"]], f[k["action"]]
        ep = f[k["episode"]] if k["episode"] else None
        es = f[k["episode_start"]] if k["episode_start"] else None
        if ep is None and es is None:
            es = np.zeros(len(obs), dtype=bool)  # one episode
        starts = _starts_from(ep, es, len(obs))
        prev = f[k["prev_action"]] if k["prev_action"] else None
        return validate_sequences(obs, act, starts, prev)


def load_csv(path, keys: dict | None = None) -> SequenceData:
    """Read logged sequences from a CSV with obs_i, action_j, episode / episode_start columns.

    ``keys`` renames the column prefixes (``obs``, ``action``, ``prev_action``) and the
    ``episode`` / ``episode_start`` columns.
    """
    keys = dict(keys or {})
    pre = {k: keys.get(k) or k for k in ("obs", "action", "prev_action", "episode", "episode_start")}
    import csv
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        raise ValueError(f"{path}: CSV needs a header row and at least one data row")
    header = [h.strip() for h in rows[0]]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=np.float64)

    def cols(prefix):
        idx = sorted((int(h[len(prefix):]), i) for i, h in enumerate(header)
                     if h.startswith(prefix) and h[len(prefix):].isdigit())
        return [i for _, i in idx]
    oi, ai, pi = cols(pre["obs"] + "_"), cols(pre["action"] + "_"), cols(pre["prev_action"] + "_")
    if not oi or not ai:
        raise ValueError(f"{path}: CSV header needs {pre['obs']}_0.. and {pre['action']}_0.. columns, got {header}")
    ep = data[:, header.index(pre["episode"])] if pre["episode"] in header else None
    es = data[:, header.index(pre["episode_start"])] if pre["episode_start"] in header else None
    if ep is None and es is None:
        es = np.zeros(len(data), dtype=bool)  # one episode
    starts = _starts_from(ep, es, len(data))
    return validate_sequences(data[:, oi], data[:, ai], starts, data[:, pi] if pi else None)


def save_npz(path, data: SequenceData) -> None:
    arrays = dict(obs=data.obs, action=data.actions, episode_start=data.episode_starts)
    if data.prev_actions is not None:
        arrays["prev_action"] = data.prev_actions
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def collect_rollouts(policy, env_id: str, seeds: Sequence[int], noise_std: float = 0.0, env_kwargs=None,
                     noise_seed: int = 0, progress: bool = False) -> SequenceData:
    """Roll ``policy(obs, prev_action)`` out and log (obs, clean action) sequences.

    With ``noise_std`` > 0, Gaussian noise of that standard deviation times
    the half-width of the action box is added to the executed action, for
    state coverage. The logged target is always the policy's own (clean,
    clipped) action; ``prev_actions`` holds what was executed before each
    step (noisy), so the student also learns to return to the source's
    action after a perturbed previous action.
    """
    from salsa_ros.tools.envs import make_env
    from salsa_ros.tools.evaluate import as_policy
    fn, _ = as_policy(policy)
    env = make_env(env_id, **dict(env_kwargs or {}))
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    centre, half = (low + high) / 2, (high - low) / 2
    rng = np.random.default_rng(noise_seed)
    obs_l, act_l, prev_l, start_l = [], [], [], []
    it = seeds
    if progress:
        from tqdm import tqdm
        it = tqdm(list(seeds), desc=f"collect {env_id}", unit="ep", file=sys.stderr)
    for s in it:
        obs, _ = env.reset(seed=int(s))
        prev = centre.copy()
        done, first = False, True
        while not done:
            o = np.asarray(obs, dtype=np.float64)
            a = np.clip(np.asarray(fn(o, prev), dtype=np.float64).reshape(-1), low, high)
            executed = a
            if noise_std > 0:
                executed = np.clip(a + rng.normal(0.0, noise_std, a.shape) * half, low, high)
            obs_l.append(o)
            act_l.append(a)
            prev_l.append(prev)
            start_l.append(first)
            obs, _, te, tr, _ = env.step(executed.astype(env.action_space.dtype))
            prev, first, done = executed, False, te or tr
    env.close()
    return validate_sequences(np.array(obs_l), np.array(act_l), np.array(start_l), np.array(prev_l))


# --- fitting -------------------------------------------------------------------------
def _episode_ids(starts: np.ndarray) -> np.ndarray:
    return np.cumsum(starts) - 1


def distill(obs, actions, episode_starts, env_id: str, action_low, action_high, latent_dim: int = 3,
            steps: int = 4000, seed: int = 0, prev_actions=None, ae_steps: int = 3000,
            ae_uniform_frac: float = 0.25, min_latent_norm: float = 0.2, holdout: float = 0.2,
            batch_size: int = 256, lr: float = 1e-3, arch: dict | None = None,
            manifold_penalty: float = 10.0, free_penalty: float = 1.0, uses_prev: bool = True,
            progress: bool = False) -> tuple[SalsaNet, DistillReport]:
    """Fit a SalsaNet to logged (obs, action) sequences.

    Parameters
    ----------
    obs, actions : array_like
        (N, n) and (N, m), environment units.
    episode_starts : array_like
        (N,) flags; row 0 always starts an episode.
    env_id : str
        Only used to pick the paper's architecture when ``arch`` is None.
    action_low, action_high : array_like
        The action box (m,), environment units.
    latent_dim : int
        h.
    steps, ae_steps : int
        Adam steps for the dynamics network and the autoencoder.
    ae_uniform_frac : float
        Share of uniform actions in [-1, 1] (normalised units) in the autoencoder's training data,
        the rest being the logged actions of the training episodes.
    min_latent_norm : float
        Hinge on ||Enc(u)|| below this value in the autoencoder pretraining (see
        ``salsa_ros.tools.model.pretrain_autoencoder``), away from the absorbing latent 0.
    batch_size : int
        Minibatch size of the dynamics fit (the autoencoder's is twice this).
    lr : float
        Adam learning rate of the dynamics fit (cosine decay to 2% of it).
    seed : int
        Seeds torch and numpy; equal seeds give equal models.
    prev_actions : array_like, optional
        (N, m) executed previous actions (see ``collect_rollouts``).
    holdout : float
        Fraction of episodes (the last ones) held out for the RMSE.
    arch : dict, optional
        ``encoder``, ``decoder``, ``actor`` hidden sizes.
    uses_prev : bool
        Let the dynamics network see a_{t-1} as well as s_t (SalsaConfig.dynamics_uses_prev_action).
        A source policy's a_t does not depend on a_{t-1}; with z' held on the autoencoder's image,
        (I + A(s)) z = Enc(pi(s)) must hold for every z the data visits at s, which a matrix of s
        alone cannot do (measured: held-out RMSE 0.16 and a closed-loop return of -510 against the
        source's -141); A(s, a_{t-1}) can.
    manifold_penalty, free_penalty : float
        λ and ν of salsa_ros.tools.model.salsa_regulariser, added to the action loss.
        Without the manifold condition (λ = 0) a fit reaches the same actions
        with z' off the autoencoder's image, and rho(I + A_t) then reads about
        2 on every step (measured: gap 0.70, rho 2.05); ν removes the part of
        A_t the step never uses, so rho(A_t) is not seed noise.
    progress : bool
        Show a progress bar (tqdm, on stderr).

    Returns
    -------
    (SalsaNet, DistillReport)

    Notes
    -----
    The autoencoder is frozen while the dynamics network is fitted, as in
    SALSA training, so the latent keeps the meaning it was pretrained with.

    """
    t0 = time.time()
    data = validate_sequences(obs, actions, episode_starts, prev_actions)
    low = np.asarray(action_low, dtype=np.float64).reshape(-1)
    high = np.asarray(action_high, dtype=np.float64).reshape(-1)
    n, m = data.obs.shape[1], data.actions.shape[1]
    if low.shape != (m,) or high.shape != (m,) or not np.all(high > low):
        raise ValueError(f"action_low/action_high must be ({m},) with high > low, got {low}, {high}")
    if not (0.0 <= holdout < 1.0):
        raise ValueError(f"holdout must be in [0, 1), got {holdout}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    # Split by episode: the last ones are held out.
    ep = _episode_ids(data.episode_starts)
    n_ep = int(ep[-1]) + 1
    n_hold = int(round(holdout * n_ep)) if n_ep > 1 else 0
    n_hold = min(max(n_hold, 1 if holdout > 0 and n_ep > 1 else 0), n_ep - 1)
    train_mask = ep < n_ep - n_hold

    # Normalisation: actions to [-1, 1]; observations by the training mean/std.
    def to_unit(a):
        return 2.0 * (a - low) / (high - low) - 1.0
    u = np.clip(to_unit(data.actions), -1.0, 1.0)
    if data.prev_actions is not None:
        u_prev = np.clip(to_unit(data.prev_actions), -1.0, 1.0)
    else:
        u_prev = np.vstack([np.zeros((1, m)), u[:-1]])
    u_prev[data.episode_starts] = 0.0   # reset action = box centre
    o_tr = data.obs[train_mask]
    offset = o_tr.mean(axis=0)
    scale = np.maximum(o_tr.std(axis=0), 1e-3)

    a = arch or paper_architecture(env_id)
    cfg = SalsaConfig(obs_dim=n, action_dim=m, latent_dim=int(latent_dim), action_low=low.tolist(),
                      action_high=high.tolist(), encoder_hidden=list(a["encoder"]),
                      decoder_hidden=list(a["decoder"]), dynamics_hidden=list(a["actor"]),
                      dynamics_uses_prev_action=bool(uses_prev),
                      obs_offset=offset.tolist(), obs_scale=scale.tolist())
    net = SalsaNet(cfg)

    # 1. autoencoder on the logged actions (plus a uniform share).
    ae_data = u[train_mask]
    n_uni = int(round(ae_uniform_frac / max(1e-9, 1 - ae_uniform_frac) * len(ae_data)))
    if n_uni:
        ae_data = np.vstack([ae_data, rng.uniform(-1, 1, (n_uni, m))])
    bar = _bar(ae_steps + steps, progress)
    with warnings.catch_warnings():   # pretrain_autoencoder's progress hook calls float() on the loss
        warnings.filterwarnings("ignore", message=".*requires_grad.*")
        ae = pretrain_autoencoder(net, steps=ae_steps, batch_size=batch_size * 2, actions_unit=ae_data,
                                  seed=seed, min_latent_norm=min_latent_norm,
                                  progress=(lambda i, loss: bar.update(1)) if bar else None)
    for p in list(net.encoder.parameters()) + list(net.decoder.parameters()):
        p.requires_grad_(False)

    # 2. dynamics network.
    f32 = torch.float32
    S, Up, U = (torch.as_tensor(x, dtype=f32) for x in (data.obs, u_prev, u))
    idx_tr = torch.as_tensor(np.flatnonzero(train_mask))
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.dynamics_net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, steps), eta_min=lr * 0.02)
    for it in range(steps):
        b = idx_tr[torch.randint(0, len(idx_tr), (batch_size,), generator=gen)]
        pred, A, z, z_next, raw = net.step_unit(S[b], Up[b], straight_through=True)
        reg, _ = salsa_regulariser(net, A, z_next, raw, manifold_penalty, 0.0, free_penalty, z)
        loss = ((pred - U[b]) ** 2).mean() + reg
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if bar:
            bar.update(1)
            if it % 200 == 0:
                bar.set_postfix(loss=f"{float(loss):.2e}")
    if bar:
        bar.close()
    for p in net.encoder.parameters():
        p.requires_grad_(True)
    for p in net.decoder.parameters():
        p.requires_grad_(True)
    net.eval()

    with torch.no_grad():
        pred, _, _, z_next, raw = net.step_unit(S, Up, straight_through=False)
        gap = (net.encode(raw) - z_next).norm(dim=-1).numpy().astype(np.float64)
        pred = pred.numpy().astype(np.float64)
    err = pred - u
    hold = ~train_mask if n_hold else train_mask
    rmse = lambda mask: float(np.sqrt(np.mean(err[mask] ** 2)))  # noqa: E731
    env_err = err[hold] * (high - low) / 2
    copy_err = u_prev[hold] - u[hold]
    report = DistillReport(
        heldout_rmse=rmse(hold), train_rmse=rmse(train_mask),
        heldout_rmse_env=np.sqrt(np.mean(env_err ** 2, axis=0)).tolist(),
        copy_prev_rmse=float(np.sqrt(np.mean(copy_err ** 2))), n_train=int(train_mask.sum()),
        n_heldout=int((~train_mask).sum()), n_episodes_train=n_ep - n_hold, n_episodes_heldout=n_hold,
        ae_recon_mse=float(ae["recon_mse"]), zero_latent_ok=bool(check_zero_latent(net).ok),
        heldout_gap_median=float(np.median(gap[hold])), manifold_penalty=float(manifold_penalty),
        free_penalty=float(free_penalty),
        steps=int(steps), ae_steps=int(ae_steps), latent_dim=int(latent_dim), seed=int(seed),
        wall_s=round(time.time() - t0, 1))
    return net, report


def _bar(total, progress):
    if not progress:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc="distill", unit="step", file=sys.stderr, mininterval=2.0)


# --- command line ---------------------------------------------------------------------
def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def action_box(data: SequenceData, low=None, high=None) -> tuple[np.ndarray, np.ndarray, str]:
    """Return the action box for logged data without an environment: the flags' values, else the data's range.

    One value is broadcast over the action dimensions. A dimension the data never moves gets
    ±1 around its value (a box must have high > low). Returns (low, high, where it came from).
    """
    m = data.actions.shape[1]

    def fit(v, name):
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.size not in (1, m):
            raise ValueError(f"--action-{name} needs 1 or {m} values, got {v.size}")
        return np.broadcast_to(v, (m,)).copy()
    if low is not None and high is not None:
        lo, hi, src = fit(low, "low"), fit(high, "high"), "--action-low/--action-high"
    elif low is None and high is None:
        lo, hi = data.actions.min(axis=0), data.actions.max(axis=0)
        flat = hi - lo <= 1e-12
        lo, hi = np.where(flat, lo - 1.0, lo), np.where(flat, hi + 1.0, hi)
        src = "the logged actions' range"
    else:
        raise ValueError("give both --action-low and --action-high, or neither (then the data's range is used)")
    if not np.all(hi > lo):
        raise ValueError(f"--action-high must exceed --action-low in every dimension, got {lo} and {hi}")
    return lo, hi, src


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    from salsa_ros.tools.cli import checked_env_id, fail
    from salsa_ros.tools.evaluate import evaluate_policy, parse_env_kwargs, parse_seeds
    from salsa_ros.tools.policies import PolicyFileError, load_policy
    from salsa_ros.runtime.model_file import load_model, save_model

    prog = "salsa-distill"
    p = argparse.ArgumentParser(
        prog=prog, description="Fit a SALSA model to an existing policy.",
        epilog="Safety: an SB3 zip and a --trust-pickle torch file are unpickled, which runs code from the file; "
               "TorchScript (torch.jit.load), ONNX, a --torch state_dict (weights_only) and npz/CSV logs run none. "
               "Prefer TorchScript or ONNX for files you did not make.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sb3", help="Stable-Baselines3 model (.zip) to roll out (unpickles: trusted files only)")
    src.add_argument("--torchscript", help="TorchScript policy (torch.jit.save) to roll out: obs batch -> action")
    src.add_argument("--torch", help="torch file to roll out: a state_dict with --torch-class (tensors only), or a "
                                     "whole module saved with torch.save with --trust-pickle (executes its code)")
    src.add_argument("--onnx", help="ONNX policy to roll out with onnxruntime: first input obs (N, n) float32")
    src.add_argument("--npz", help="logged sequences (observations, actions, episode ids or starts)")
    src.add_argument("--csv", help="logged sequences as CSV (obs_i, action_j, episode|episode_start)")
    p.add_argument("--algo", default=None, help="SB3 algorithm of --sb3 (default: read from the zip)")
    p.add_argument("--torch-class", default=None, metavar="MODULE:NAME",
                   help="the torch.nn.Module class a --torch state_dict is loaded into (built with no arguments)")
    p.add_argument("--trust-pickle", action="store_true",
                   help="allow --torch to unpickle a whole module (torch.load weights_only=False runs code from it)")
    p.add_argument("--env", default=None,
                   help="environment id or module:Id (action box, rollouts, evaluation); required for a policy "
                        "file, optional for --npz/--csv")
    p.add_argument("--env-kwargs", default=None, help="e.g. g=15,m=1.1 (collection and evaluation)")
    p.add_argument("--action-low", type=_floats, default=None, help="logged data without --env: action box low "
                   "(one value or one per dimension; default: the data's minimum)")
    p.add_argument("--action-high", type=_floats, default=None, help="see --action-low (default: the data's maximum)")
    for kind in ("obs", "action", "episode", "episode_start", "prev_action"):
        p.add_argument(f"--{kind.replace('_', '-')}-key", default=None, dest=f"{kind}_key", metavar="NAME",
                       help=f"name of the {kind} array in --npz (CSV: column prefix/name); default: "
                            f"one of {list(NPZ_KEYS[kind])}")
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument("--episodes", type=int, default=60, help="episodes to collect from a policy file")
    p.add_argument("--noise", type=float, default=0.1,
                   help="exploration noise std (fraction of the half action range) for policy-file collection")
    p.add_argument("--clean-episodes", type=int, default=None,
                   help="of --episodes, how many to collect without noise (default: a third)")
    p.add_argument("--save-data", default=None, help="write the collected sequences to this npz")
    p.add_argument("--latent-dim", type=int, default=3)
    p.add_argument("--steps", type=int, default=6000, help="dynamics-network Adam steps")
    p.add_argument("--ae-steps", type=int, default=4000, help="autoencoder Adam steps")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--holdout", type=float, default=0.2, help="fraction of episodes held out")
    p.add_argument("--manifold-penalty", type=float, default=10.0,
                   help="λ on ||Enc(Dec(z')) - z'||^2 (keeps the readouts meaningful; 0 turns it off)")
    p.add_argument("--free-penalty", type=float, default=1.0, help="ν on ||A_t (I - ẑẑᵀ)||_F^2 (0 turns it off)")
    p.add_argument("--state-only-dynamics", action="store_true",
                   help="A_t from s_t alone (default: from s_t and a_{t-1}; see salsa_ros.tools.distill.distill)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seeds", default="0-19", help="closed-loop comparison seeds ('' to skip; needs --env)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    progress = not a.no_progress
    log = lambda msg: print(f"[{prog}] {msg}", file=sys.stderr)  # noqa: E731
    policy_file = a.sb3 or a.torchscript or a.torch or a.onnx
    try:
        env_kwargs = parse_env_kwargs(a.env_kwargs)
    except ValueError as e:
        fail(prog, str(e))
    if policy_file and a.env is None:
        fail(prog, "a policy file is rolled out on an environment: give --env ID (or module:Id)")
    low = high = None
    if a.env is not None:
        checked_env_id(prog, a.env)
        from salsa_ros.tools.envs import make_env
        try:
            env = make_env(a.env, **env_kwargs)
        except Exception as e:  # bad keyword arguments and the like: one line
            fail(prog, f"cannot make {a.env} with {env_kwargs}: {type(e).__name__}: {e}")
        low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
        env.close()

    source_model = None
    if policy_file:
        kind = {"sb3": "sb3", "torchscript": "torchscript", "torch": "torch", "onnx": "onnx"}[
            next(k for k in ("sb3", "torchscript", "torch", "onnx") if getattr(a, k))]
        try:
            source_model = load_policy(policy_file, kind=kind, algo=a.algo, torch_class=a.torch_class,
                                       trust_pickle=a.trust_pickle, action_low=low, action_high=high)
        except PolicyFileError as e:
            fail(prog, str(e))
        n_clean = a.clean_episodes if a.clean_episodes is not None else a.episodes // 3
        base = 100_000 + 1000 * a.seed   # collection seeds never overlap the evaluation seeds 0..99999
        seeds = list(range(base, base + a.episodes))
        log(f"collecting {a.episodes} episodes of {policy_file} ({kind}) on {a.env} "
            f"({n_clean} clean, the rest with noise {a.noise}), seeds {seeds[0]}-{seeds[-1]}")
        try:
            parts = [collect_rollouts(source_model, a.env, seeds[:n_clean], 0.0, env_kwargs, a.seed, progress)] \
                if n_clean else []
            if a.episodes > n_clean:
                parts.append(collect_rollouts(source_model, a.env, seeds[n_clean:], a.noise, env_kwargs,
                                              a.seed, progress))
        except (PolicyFileError, ValueError) as e:  # e.g. a policy whose output does not fit the action box
            fail(prog, str(e))
        # held-out episodes are the last ones: interleave so both kinds are held out
        data = _concat(parts)
        source = {"kind": kind, "path": policy_file, "sha256": _sha256(policy_file),
                  "collect_seeds": [seeds[0], seeds[-1]], "noise_std": a.noise, "clean_episodes": n_clean}
        if kind == "sb3":
            source["algo"] = source_model.algo
    else:
        path = a.npz or a.csv
        keys = {k: getattr(a, f"{k}_key") for k in ("obs", "action", "episode", "episode_start", "prev_action")}
        try:
            if not Path(path).is_file():
                raise ValueError(f"no such file: {path}")
            data = load_npz(path, keys) if a.npz else load_csv(path, keys)
            if low is None:
                low, high, box_src = action_box(data, a.action_low, a.action_high)
                log(f"action box {low.tolist()} .. {high.tolist()} from {box_src}")
            elif a.action_low is not None or a.action_high is not None:
                raise ValueError("--action-low/--action-high are for logged data without --env (the env's box "
                                 "is used with --env)")
        except ValueError as e:
            fail(prog, str(e))
        source = {"kind": "npz" if a.npz else "csv", "path": path, "sha256": _sha256(path),
                  "keys": {k: v for k, v in keys.items() if v}, "action_low": low.tolist(),
                  "action_high": high.tolist()}
    if a.save_data:
        save_npz(a.save_data, data)
        log(f"wrote {a.save_data}")
    log(f"{len(data.obs)} steps in {int(data.episode_starts.sum())} episodes; fitting h={a.latent_dim}")

    env_id = a.env or ""
    net, report = distill(data.obs, data.actions, data.episode_starts, env_id, low, high,
                          latent_dim=a.latent_dim, steps=a.steps, seed=a.seed, prev_actions=data.prev_actions,
                          ae_steps=a.ae_steps, holdout=a.holdout, batch_size=a.batch_size, lr=a.lr,
                          manifold_penalty=a.manifold_penalty, free_penalty=a.free_penalty,
                          uses_prev=not a.state_only_dynamics, progress=progress)
    log(f"held-out action RMSE {report.heldout_rmse:.4f} (normalised; train {report.train_rmse:.4f}, "
        f"repeat-previous {report.copy_prev_rmse:.4f}); AE recon MSE {report.ae_recon_mse:.2e}; "
        f"held-out manifold gap median {report.heldout_gap_median:.4f}")
    if report.heldout_gap_median > 0.05:
        log(f"WARNING: manifold gap {report.heldout_gap_median:.3f} > 0.05: rho(I+A_t) of this model does not "
            f"describe how its actions evolve; raise --manifold-penalty")

    provenance = {"tool": prog, "command": prog + " " + " ".join(shlex.quote(x) for x in argv),
                  "seed": a.seed, "source": source, "env_kwargs": env_kwargs, "report": report.to_dict(),
                  "heldout_rmse": report.heldout_rmse,
                  "distill": {"steps": a.steps, "ae_steps": a.ae_steps, "lr": a.lr, "batch_size": a.batch_size,
                              "holdout": a.holdout, "manifold_penalty": a.manifold_penalty,
                              "free_penalty": a.free_penalty, "uses_prev": not a.state_only_dynamics}}
    out = Path(a.out)
    save_model(out, net, env_id, provenance=provenance)
    line = ""
    if a.eval_seeds and a.env is None:
        log("no --env: closed-loop evaluation skipped")
    elif a.eval_seeds:
        try:
            eval_seeds = parse_seeds(a.eval_seeds)
        except ValueError as e:
            fail(prog, str(e))
        student = load_model(out)
        res_s = evaluate_policy(student, a.env, eval_seeds, env_kwargs, progress=progress)
        returns = {"seeds": eval_seeds, "distilled": {"mean": res_s["mean"], "std": res_s["std"],
                                                      "returns": res_s["returns"]}}
        line = f"closed-loop return on {len(eval_seeds)} seeds: distilled {res_s['mean']:.1f} +- {res_s['std']:.1f}"
        if source_model is not None:
            res_o = evaluate_policy(source_model, a.env, eval_seeds, env_kwargs, progress=progress)
            returns["source"] = {"mean": res_o["mean"], "std": res_o["std"], "returns": res_o["returns"]}
            line += f", source {res_o['mean']:.1f} +- {res_o['std']:.1f}"
        log(line)
        provenance["returns"] = returns
        save_model(out, net, env_id, provenance=provenance)   # rewrite with the returns included
    log(f"wrote {out}")
    print(f"{out}: held-out RMSE {report.heldout_rmse:.4f}" + (f"; {line.split(': ', 1)[1]}" if line else ""))
    return 0


def _concat(parts: list[SequenceData]) -> SequenceData:
    """Concatenate datasets, interleaving whole episodes so each part reaches the held-out tail."""
    episodes = []
    for d in parts:
        ep = _episode_ids(d.episode_starts)
        episodes.append([np.flatnonzero(ep == i) for i in range(int(ep[-1]) + 1)])
    order = []
    for i in range(max(len(e) for e in episodes)):
        for k, e in enumerate(episodes):
            if i < len(e):
                order.append((k, e[i]))
    obs = np.vstack([parts[k].obs[r] for k, r in order])
    act = np.vstack([parts[k].actions[r] for k, r in order])
    starts = np.concatenate([parts[k].episode_starts[r] for k, r in order])
    prev = np.vstack([parts[k].prev_actions[r] for k, r in order]) \
        if all(d.prev_actions is not None for d in parts) else None
    return validate_sequences(obs, act, starts, prev)


if __name__ == "__main__":
    sys.exit(main())
