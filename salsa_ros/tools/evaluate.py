# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""Closed-loop evaluation of SALSA and Stable-Baselines3 policies; ``salsa-eval``.

Every policy, SALSA or not, is run through the same loop (``run_episode``):
the policy sees (obs, prev_action), its action is clipped to the action box,
and the clipped (executed) action is what the next step sees as prev_action.
Episode ``i`` of an evaluation resets the env with ``seeds[i]``, so two
policies evaluated on the same seeds start from the same states.

Command line::

    salsa-eval --model salsa_ros/models/pendulum_h3.npz --seeds 0-99 [--env ID]
               [--env-kwargs g=15,m=1.1] [--json out.json]
    salsa-eval --sb3 results/baselines/pendulum_td3.zip --algo td3 --env Pendulum-v1 --seeds 0-99
    salsa-eval baseline --env Pendulum-v1 --algo td3 --steps 20000 --seed 0 \
               --out results/baselines/pendulum_td3.zip

The baseline command trains an SB3 agent with RL Zoo hyperparameters, then
evaluates it and writes ``<out>.json`` (command, seed, steps, hyperparameters,
returns). Baseline figures live in results files only, never in a model file.
For an environment the zoo table (``ZOO_HYPERPARAMS``) does not list, it uses
Stable-Baselines3's own defaults of the algorithm (``MlpPolicy``, no action
noise) and needs ``--steps``; ``--hyperparams '{learning_starts: 1000, ...}'``
(YAML, the SB3 constructor's keyword arguments plus ``noise_type``/``noise_std``)
overrides either, and the record says which values came from where. Every
``--env`` is any id ``salsa_ros.tools.envs.resolve_env_id`` accepts
(``module:Id`` for your own environment).
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from salsa_ros.tools.cli import checked_env_id, fail

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]

# RL Zoo (DLR-RM/rl-baselines3-zoo, hyperparams/td3.yml, Pendulum-v1 entry of
# the 2.x releases: train_freq 1, gradient_steps 1; older releases used
# train_freq [1, "episode"], gradient_steps -1 with the same other values).
# The continuous CartPole has no zoo entry; it reuses the Pendulum values.
_TD3_PENDULUM = dict(gamma=0.98, buffer_size=200_000, learning_starts=10_000, noise_type="normal",
                     noise_std=0.1, gradient_steps=1, train_freq=1, learning_rate=1e-3,
                     policy_kwargs=dict(net_arch=[400, 300]), n_timesteps=20_000)
_SAC_PENDULUM = {"n_timesteps": 20000, "learning_rate": 1e-3}  # RL Zoo hyperparams/sac.yml, Pendulum-v1
# RL Zoo hyperparams/td3.yml, LunarLanderContinuous-v3 entry (= its Pendulum-v1 values, 3e5 steps)
_TD3_LUNAR = dict(_TD3_PENDULUM, n_timesteps=300_000)
# RL Zoo hyperparams/td3.yml, BipedalWalker-v3 entry (= its Pendulum-v1 values, 1e6 steps; read at
# rl-baselines3-zoo 22e3ff2, April 2026)
_TD3_WALKER = dict(_TD3_PENDULUM, n_timesteps=1_000_000)
# RL Zoo hyperparams/sac.yml, LunarLanderContinuous entry ("lin_": a linear decay to 0 over training)
_SAC_LUNAR = dict(n_timesteps=500_000, batch_size=256, learning_rate="lin_7.3e-4", buffer_size=1_000_000,
                  ent_coef="auto", gamma=0.99, tau=0.01, train_freq=1, gradient_steps=1, learning_starts=10_000,
                  policy_kwargs=dict(net_arch=[400, 300]))
ZOO_HYPERPARAMS = {
    ("td3", "Pendulum-v1"): _TD3_PENDULUM,
    ("td3", "salsa/Pendulum-v0"): _TD3_PENDULUM,
    ("sac", "Pendulum-v1"): _SAC_PENDULUM,
    ("sac", "salsa/Pendulum-v0"): _SAC_PENDULUM,
    ("td3", "salsa/ContinuousCartPole-v0"): _TD3_PENDULUM,
    ("td3", "LunarLanderContinuous-v3"): _TD3_LUNAR,
    ("sac", "LunarLanderContinuous-v3"): _SAC_LUNAR,
    ("td3", "BipedalWalker-v3"): _TD3_WALKER,
}
_HP_SOURCE = {
    ("td3", "Pendulum-v1"): "RL Zoo hyperparams/td3.yml, Pendulum-v1",
    ("td3", "salsa/Pendulum-v0"): "RL Zoo hyperparams/td3.yml, Pendulum-v1",
    ("sac", "Pendulum-v1"): "RL Zoo hyperparams/sac.yml, Pendulum-v1",
    ("sac", "salsa/Pendulum-v0"): "RL Zoo hyperparams/sac.yml, Pendulum-v1",
    ("td3", "salsa/ContinuousCartPole-v0"): "RL Zoo hyperparams/td3.yml, Pendulum-v1 values reused (no zoo entry)",
    ("td3", "LunarLanderContinuous-v3"): "RL Zoo hyperparams/td3.yml, LunarLanderContinuous-v3",
    ("sac", "LunarLanderContinuous-v3"): "RL Zoo hyperparams/sac.yml, LunarLanderContinuous",
    ("td3", "BipedalWalker-v3"): "RL Zoo hyperparams/td3.yml, BipedalWalker-v3",
}
SB3_ALGOS = ("td3", "sac", "ddpg", "ppo", "a2c")


# --- policies ----------------------------------------------------------------------
def as_policy(policy) -> tuple[Policy, np.ndarray | None]:
    """(callable policy(obs, prev_action), its reset action or None).

    Accepts a SalsaModel (its ``act`` and ``reset_action``), a SalsaNet
    (evaluated on a frozen copy, so a net in training is left untouched), a loaded SB3
    model (deterministic ``predict``; prev_action ignored) or any callable
    ``policy(obs, prev_action) -> action``. A callable with a
    ``reset_action`` attribute (or a bound method of an object with one)
    starts from that action.
    """
    from salsa_ros.tools.model import SalsaNet
    from salsa_ros.runtime.model_file import SalsaModel
    if isinstance(policy, SalsaNet):
        policy = _frozen_model(policy)
    if isinstance(policy, SalsaModel):
        return policy.act, np.asarray(policy.reset_action, dtype=np.float64)
    if hasattr(policy, "predict") and hasattr(policy, "policy") and not callable(policy):
        return sb3_policy(policy), None
    if not callable(policy):
        raise TypeError(f"policy must be a SalsaModel, an SB3 model or a callable, got {type(policy).__name__}")
    reset = getattr(policy, "reset_action", None)
    if reset is None:
        reset = getattr(getattr(policy, "__self__", None), "reset_action", None)
    return policy, None if reset is None else np.asarray(reset, dtype=np.float64)


def _frozen_model(net, env_id: str = ""):
    """Return a SalsaModel of ``net``'s current weights (copied: the net stays trainable)."""
    from salsa_ros.runtime.model_file import SalsaModel
    return SalsaModel.from_net(net, {"env_id": env_id, "model_id": "in-memory"})


def sb3_policy(model) -> Policy:
    """Return a policy(obs, prev_action) that calls ``model.predict(obs, deterministic=True)``."""
    def policy(obs, prev_action):
        action, _ = model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return action
    return policy


def load_sb3(path, algo: str):
    """Load a Stable-Baselines3 model file with the named algorithm class."""
    import stable_baselines3 as sb3
    algo = algo.lower()
    if algo not in SB3_ALGOS:
        raise ValueError(f"algo must be one of {SB3_ALGOS}, got {algo!r}")
    if not Path(path).is_file():
        raise FileNotFoundError(f"SB3 model file not found: {path}")
    return getattr(sb3, algo.upper()).load(str(path), device="cpu")


# --- the loop ----------------------------------------------------------------------
def run_episode(policy, env, seed: int | None, max_steps: int | None = None,
                reset_action=None) -> dict:
    """Run one episode; ``policy(obs, prev_action) -> action`` in env units.

    Parameters
    ----------
    policy : SalsaModel, SB3 model or callable
        See ``as_policy``.
    env : gymnasium.Env
        With a Box action space. Reset with ``seed``; its action space is
        seeded with it too.
    seed : int or None
        Reset seed.
    max_steps : int, optional
        Stop (truncated) after this many steps even without the env's limit.
    reset_action : array_like, optional
        a_{-1}; default the SalsaModel's reset action, else zeros.

    Returns
    -------
    dict
        ``return`` (float), ``length`` (T), ``observations`` (T+1, n),
        ``actions`` (T, m: the executed, clipped actions), ``prev_actions`` (T, m: the a_{t-1} the
        policy saw at each step, the reset action first), ``rewards`` (T,),
        ``terminated``, ``truncated``, ``seed``.

    """
    fn, default_reset = as_policy(policy)
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    m = low.shape[0]
    if reset_action is None:
        reset_action = default_reset if default_reset is not None else np.zeros(m)
    prev = np.asarray(reset_action, dtype=np.float64).reshape(m)
    first_prev = prev
    obs, _ = env.reset(seed=None if seed is None else int(seed))
    if seed is not None:
        env.action_space.seed(int(seed))
    observations = [np.asarray(obs, dtype=np.float64)]
    actions, rewards = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        a = np.asarray(fn(observations[-1], prev), dtype=np.float64).reshape(-1)
        if a.shape != (m,) or not np.all(np.isfinite(a)):
            raise ValueError(f"policy returned action {a!r}; expected {m} finite numbers")
        a = np.clip(a, low, high)
        obs, r, terminated, truncated, _ = env.step(a.astype(env.action_space.dtype))
        observations.append(np.asarray(obs, dtype=np.float64))
        actions.append(a)
        rewards.append(float(r))
        prev = a
        if max_steps is not None and len(actions) >= max_steps:
            truncated = True
    acts = np.asarray(actions).reshape(-1, m)
    return {"return": float(np.sum(rewards)), "length": len(actions),
            "observations": np.stack(observations), "actions": acts,
            "prev_actions": np.vstack([first_prev[None], acts[:-1]]),
            "rewards": np.asarray(rewards), "terminated": bool(terminated), "truncated": bool(truncated),
            "seed": seed}


def evaluate_policy(policy, env_id: str, seeds: Sequence[int], env_kwargs: dict | None = None,
                    progress: bool = False, keep_episodes: bool = False) -> dict:
    """Evaluate any policy accepted by ``run_episode`` over ``seeds``.

    Returns dict(mean, std, returns, lengths, seeds, env_id, env_kwargs);
    ``std`` is the population standard deviation (ddof=0, as SB3's
    evaluate_policy). With ``keep_episodes`` the per-episode dicts are
    included under ``episodes``.
    """
    from salsa_ros.tools.envs import make_env
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must name at least one seed")
    env_kwargs = dict(env_kwargs or {})
    env = make_env(env_id, **env_kwargs)
    returns, lengths, episodes = [], [], []
    it = seeds
    if progress:
        from tqdm import tqdm
        it = tqdm(seeds, desc=f"eval {env_id}", unit="ep", file=sys.stderr)
    try:
        for s in it:
            ep = run_episode(policy, env, s)
            returns.append(ep["return"])
            lengths.append(ep["length"])
            if keep_episodes:
                episodes.append(ep)
    finally:
        env.close()
    out = {"mean": float(np.mean(returns)), "std": float(np.std(returns)), "returns": returns,
           "lengths": lengths, "seeds": seeds, "env_id": env_id, "env_kwargs": env_kwargs}
    if keep_episodes:
        out["episodes"] = episodes
    return out


def evaluate_model(model_or_path, env_id: str | None, seeds: Sequence[int], env_kwargs: dict | None = None,
                   progress: bool = False) -> dict:
    """Evaluate a SALSA model (a SalsaModel, a SalsaNet or a model-file path) over ``seeds``.

    ``env_id`` None uses the model's own ``env_id`` metadata (required for a SalsaNet).
    """
    from salsa_ros.tools.model import SalsaNet
    from salsa_ros.runtime.model_file import SalsaModel, load_model
    if isinstance(model_or_path, SalsaNet):
        if env_id is None:
            raise ValueError("evaluate_model: env_id is required for a SalsaNet")
        model = _frozen_model(model_or_path, env_id)
    elif isinstance(model_or_path, SalsaModel):
        model = model_or_path
    else:
        model = load_model(model_or_path)
    if env_id is None:
        env_id = model.metadata["env_id"]
    out = evaluate_policy(model, env_id, seeds, env_kwargs, progress=progress)
    out["model_id"] = model.model_id
    return out


def save_episodes(path, episodes: Sequence[dict], result: dict) -> None:
    """Write ``run_episode`` results as logged arrays, one row per step (never pickled).

    ``obs`` (N, n) is s_t, ``action`` (N, m) the executed a_t, ``prev_action`` (N, m) the a_{t-1} the
    policy saw, ``episode`` (N,) the episode's index and ``seed`` (N,) its reset seed; ``dt`` the
    environment's seconds per step (NaN when it does not say), plus ``env_id`` and ``model_id``.
    The final observation of each episode (after its last action) is left out.
    """
    from salsa_ros.tools.envs import env_dt, make_env
    env = make_env(result["env_id"], **result["env_kwargs"])
    dt = env_dt(env)
    env.close()
    obs = np.concatenate([e["observations"][:-1] for e in episodes])
    arrays = dict(obs=obs, action=np.concatenate([e["actions"] for e in episodes]),
                  prev_action=np.concatenate([e["prev_actions"] for e in episodes]),
                  episode=np.concatenate([np.full(e["length"], i) for i, e in enumerate(episodes)]),
                  seed=np.concatenate([np.full(e["length"], int(e["seed"])) for e in episodes]),
                  dt=np.float64(np.nan if dt is None else dt), env_id=np.str_(result["env_id"]),
                  model_id=np.str_(result.get("model_id", "")))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


# --- argument parsing -------------------------------------------------------------
def parse_seeds(text: str) -> list[int]:
    """'0-99' -> 0..99; '1,5,7' and '3' too; ranges and lists mix ('0-4,10')."""
    seeds: list[int] = []
    try:
        for part in str(text).split(","):
            part = part.strip()
            if not part:
                continue
            if "-" in part[1:]:
                i = part.index("-", 1)
                lo, hi = int(part[:i]), int(part[i + 1:])
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"--seeds: cannot parse {text!r} (use e.g. 0-99 or 1,2,3)") from None
    if not seeds:
        raise ValueError(f"--seeds: {text!r} names no seed")
    return seeds


def _scalar(v: str):
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    low = v.lower()
    if low in ("true", "false"):
        return low == "true"
    return v


def parse_env_kwargs(text: str | None) -> dict:
    """'g=15,m=1.1' -> {'g': 15, 'm': 1.1} (numbers and true/false converted)."""
    out: dict = {}
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"--env-kwargs: {part!r} is not key=value")
        k, v = part.split("=", 1)
        out[k.strip()] = _scalar(v.strip())
    return out


def format_table(result: dict, label: str) -> str:
    """Per-episode returns and the mean +- std, as text."""
    lines = [f"{label} on {result['env_id']} {result['env_kwargs'] or ''}".rstrip(),
             f"{'seed':>6} {'return':>12} {'length':>7}"]
    for s, r, n in zip(result["seeds"], result["returns"], result["lengths"]):
        lines.append(f"{s:>6d} {r:>12.2f} {n:>7d}")
    lines.append(f"mean +- std over {len(result['returns'])} episodes: "
                 f"{result['mean']:.2f} +- {result['std']:.2f} (std ddof=0)")
    return "\n".join(lines)


def _write_json(path, obj) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, p)


def _versions() -> dict:
    import gymnasium
    import torch
    out = {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
           "gymnasium": gymnasium.__version__}
    try:
        import stable_baselines3
        out["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        pass
    return out


def _command(argv) -> str:
    return "salsa-eval " + " ".join(shlex.quote(a) for a in argv)


# --- baseline training ------------------------------------------------------------------
class _TqdmCallback:
    """Builds an SB3 callback that advances a tqdm bar (SB3's own bar needs rich)."""

    @staticmethod
    def make(total: int, initial: int = 0):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class Cb(BaseCallback):
            def _on_training_start(self):
                self.bar = tqdm(total=total, initial=initial, desc="train", unit="step", file=sys.stderr,
                                mininterval=5.0)

            def _on_step(self):
                self.bar.update(1)
                return True

            def _on_training_end(self):
                self.bar.close()
        return Cb()


class _LinearSchedule:
    """The zoo's ``lin_<x>``: x times SB3's remaining progress (1 -> 0).

    A class, not a lambda, so that a resumed run rebuilds the same schedule from the hyperparameters.
    """

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining


class _CheckpointCallback:
    """Builds an SB3 callback that saves the model, its replay buffer and the wall time so far every N steps.

    SB3 calls it before storing the step's own transition: the buffer saved at step N holds N - 1.
    """

    @staticmethod
    def make(every: int, ck_dir: Path, wall_before: float):
        from stable_baselines3.common.callbacks import BaseCallback

        class Cb(BaseCallback):
            def _on_training_start(self):
                self.t0 = time.time()
                ck_dir.mkdir(parents=True, exist_ok=True)

            def _on_step(self):
                n = self.model.num_timesteps
                if n % every == 0:
                    # buffer first, each written under a temporary name: a zip present means a whole checkpoint
                    if hasattr(self.model, "save_replay_buffer"):
                        rb = ck_dir / f"sb3_replay_buffer_{n}_steps.pkl"
                        self.model.save_replay_buffer(str(rb) + ".tmp")
                        os.replace(str(rb) + ".tmp", rb)
                    zp = ck_dir / f"sb3_{n}_steps.zip"
                    self.model.save(str(zp) + ".tmp")
                    os.replace(str(zp) + ".tmp", zp)
                    _write_json(ck_dir / "state.json", {"step": n, "wall_s": time.time() - self.t0 + wall_before})
                    for old in ck_dir.glob("sb3_replay_buffer_*_steps.pkl"):  # buffers are large: keep the newest
                        if int(old.stem.split("_")[3]) < n:
                            old.unlink()
                return True
        return Cb()


def baseline_checkpoint_dir(out) -> Path:
    """Where ``train_baseline`` keeps its checkpoints for ``out`` (``runs/x.zip`` -> ``runs/x_checkpoints``)."""
    out = Path(out)
    return out.with_name(out.stem + "_checkpoints")


def train_baseline(env_id: str, algo: str, steps: int, seed: int, out, hyperparams: dict | None = None, env_kwargs=None,
                   progress: bool = True, checkpoint_every: int = 0, resume: bool = False):
    """Train an SB3 baseline with RL Zoo hyperparameters and save it to ``out``.

    ``hyperparams`` None takes the zoo entry of (algo, env_id), or SB3's defaults where the table
    has none (``MlpPolicy``, no action noise).

    The learning curve goes to ``baseline_checkpoint_dir(out)/progress.csv`` (SB3's CSV logger, a row
    per episode). ``checkpoint_every`` N > 0 saves the model and its replay buffer every N steps to
    that folder; ``resume`` continues from the latest one there up to ``steps``
    (a resumed run is not bit-identical to an uninterrupted one: the environments restart).
    Returns (model, hyperparams used, wall seconds summed over the segments).
    """
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.noise import NormalActionNoise
    from salsa_ros.tools.envs import make_env

    algo = algo.lower()
    if algo not in SB3_ALGOS:
        raise ValueError(f"algo must be one of {SB3_ALGOS}, got {algo!r}")
    if hyperparams is None:  # the zoo's entry, else SB3's own defaults of the algorithm
        hyperparams = ZOO_HYPERPARAMS.get((algo, env_id), {})
    hp = {k: v for k, v in hyperparams.items() if k != "n_timesteps"}
    kwargs = copy.deepcopy(hp)  # SB3 adds keys to policy_kwargs in place (SAC: use_sde): not in the record
    lr = kwargs.get("learning_rate")
    if isinstance(lr, str):
        if not lr.startswith("lin_"):
            raise ValueError(f"learning_rate {lr!r}: a number or 'lin_<initial>' (the zoo's linear schedule)")
        lr0 = float(lr[4:])
        kwargs["learning_rate"] = _LinearSchedule(lr0)
    env = make_env(env_id, **dict(env_kwargs or {}))
    noise_type, noise_std = kwargs.pop("noise_type", None), kwargs.pop("noise_std", None)
    if noise_type == "normal":
        m = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(mean=np.zeros(m), sigma=float(noise_std) * np.ones(m))
    elif noise_type is not None:
        raise ValueError(f"noise_type {noise_type!r} not supported")
    torch.manual_seed(seed)
    from salsa_ros.tools.checkpoints import latest_checkpoint, log_progress_to, replay_buffer_of
    cls = getattr(sb3, algo.upper())
    ck_dir = baseline_checkpoint_dir(out)
    ck = latest_checkpoint(ck_dir) if resume else None
    if resume and ck is None:
        raise FileNotFoundError(f"--resume: no checkpoint sb3_<N>_steps.zip in {ck_dir}")
    if not resume and checkpoint_every > 0 and latest_checkpoint(ck_dir) is not None:
        raise FileExistsError(f"{ck_dir} holds another run's checkpoints: pass --resume, or move them away")
    wall_before = 0.0
    if ck is not None:
        from stable_baselines3.common.utils import ConstantSchedule
        lr_now = kwargs.get("learning_rate", 3e-4)
        # the schedule is rebuilt from the hyperparameters rather than unpickled from the checkpoint
        model = cls.load(str(ck), env=env, device="cpu", custom_objects={
            "learning_rate": lr_now, "lr_schedule": lr_now if callable(lr_now) else ConstantSchedule(lr_now)})
        rb = replay_buffer_of(ck)
        if hasattr(model, "load_replay_buffer"):
            if not rb.exists():
                raise FileNotFoundError(f"--resume: {ck.name} has no replay buffer {rb.name} beside it")
            model.load_replay_buffer(str(rb))
        state = ck_dir / "state.json"
        wall_before = float(json.loads(state.read_text()).get("wall_s", 0.0)) if state.exists() else 0.0
        print(f"[salsa-eval baseline] resuming from {ck} at step {model.num_timesteps}", file=sys.stderr)
    else:
        model = cls("MlpPolicy", env, seed=int(seed), device="cpu", verbose=0, **kwargs)
    log_progress_to(model, ck_dir, resumed=ck is not None)  # the learning curve, as salsa-train writes it
    callbacks = []
    if progress:
        callbacks.append(_TqdmCallback.make(int(steps), initial=model.num_timesteps))
    if checkpoint_every > 0:
        callbacks.append(_CheckpointCallback.make(int(checkpoint_every), ck_dir, wall_before))
    t0 = time.time()
    model.learn(total_timesteps=int(steps) - model.num_timesteps, callback=callbacks or None,
                reset_num_timesteps=ck is None, log_interval=1)
    wall = time.time() - t0 + wall_before
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(out))
    env.close()
    return model, hp, wall


def _yaml_kwargs(text: str) -> dict:
    import yaml
    v = yaml.safe_load(text)
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a YAML mapping, got {text!r}")
    return v


def _baseline_main(argv) -> int:
    p = argparse.ArgumentParser(prog="salsa-eval baseline",
                                description="Train an SB3 baseline with RL Zoo hyperparameters (SB3's defaults where "
                                            "the zoo table has no entry) and evaluate it.")
    p.add_argument("--env", required=True, help="environment id, e.g. Pendulum-v1, or module:Id for your own")
    p.add_argument("--algo", default="td3", choices=SB3_ALGOS)
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the zoo's n_timesteps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="SB3 .zip to write; results go to <out without .zip>.json")
    p.add_argument("--eval-seeds", default="0-99", help="evaluation seeds (default 0-99)")
    p.add_argument("--eval-env", default=None, help="evaluate on this id instead of --env")
    p.add_argument("--env-kwargs", default=None, type=_yaml_kwargs,
                   help="training env keyword arguments as YAML, e.g. '{randomize: {g: [9, 13]}}' "
                        "(evaluation: nominal)")
    p.add_argument("--net-arch", default=None, type=lambda t: [int(x) for x in t.split(",")],
                   help="hidden layers instead of the zoo's, e.g. 40,40,40 (recorded as a deviation)")
    p.add_argument("--hyperparams", default=None, type=_yaml_kwargs, metavar="YAML",
                   help="SB3 constructor arguments over the zoo entry or, without one, over SB3's defaults, "
                        "e.g. '{learning_starts: 1000, noise_type: normal, noise_std: 0.1}' (recorded)")
    p.add_argument("--checkpoint-every", type=int, default=50_000, metavar="N",
                   help="save the model and its replay buffer every N steps to <out>_checkpoints/ (0: never; "
                        "default 50000)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the newest checkpoint in <out>_checkpoints/ up to --steps")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.checkpoint_every < 0:
        p.error("--checkpoint-every must be >= 0")
    checked_env_id("salsa-eval baseline", a.env)
    if a.eval_env:
        checked_env_id("salsa-eval baseline", a.eval_env)
    hp_all = ZOO_HYPERPARAMS.get((a.algo, a.env))
    steps = a.steps if a.steps is not None else int((hp_all or {}).get("n_timesteps", 0))
    if steps <= 0:
        fail("salsa-eval baseline", f"--steps is required: the zoo table has no {a.algo} entry for {a.env} "
                                    f"(then SB3's {a.algo} defaults are used, overridable with --hyperparams)")
    try:
        seeds = parse_seeds(a.eval_seeds)
    except ValueError as e:
        fail("salsa-eval baseline", str(e))
    out = Path(a.out)
    print(f"[salsa-eval baseline] training {a.algo} on {a.env} for {steps} steps, seed {a.seed} -> {out}",
          file=sys.stderr)
    hyper = dict(hp_all) if hp_all is not None else {}  # no entry: SB3's own defaults of the algorithm
    if a.net_arch is not None:
        hyper["policy_kwargs"] = dict(hyper.get("policy_kwargs", {}), net_arch=a.net_arch)
    if a.hyperparams:
        hyper.update(a.hyperparams)
    ck_dir = baseline_checkpoint_dir(out)
    commands_file = ck_dir / "commands.txt"
    if a.resume and commands_file.exists():
        commands = commands_file.read_text().splitlines()
    else:
        commands = []
    commands.append("python -m salsa_ros.tools.evaluate baseline " + " ".join(shlex.quote(x) for x in argv))
    try:
        model, hp, wall = train_baseline(a.env, a.algo, steps, a.seed, out, hyperparams=hyper,
                                         progress=not a.no_progress, env_kwargs=a.env_kwargs,
                                         checkpoint_every=a.checkpoint_every, resume=a.resume)
    except (TypeError, ValueError, FileNotFoundError, FileExistsError) as e:  # a bad --hyperparams key included
        fail("salsa-eval baseline", f"{type(e).__name__}: {e}")
    if a.checkpoint_every > 0 or a.resume:
        ck_dir.mkdir(parents=True, exist_ok=True)
        commands_file.write_text("\n".join(commands) + "\n")
    print(f"[salsa-eval baseline] trained in {wall:.0f} s; evaluating on {len(seeds)} seeds", file=sys.stderr)
    eval_env = a.eval_env or a.env
    res = evaluate_policy(model, eval_env, seeds, progress=not a.no_progress)
    source = [_HP_SOURCE.get((a.algo, a.env), f"Stable-Baselines3 {a.algo.upper()} defaults (no zoo entry)")]
    if a.hyperparams:  # and every deviation from it
        source.append(f"--hyperparams {sorted(a.hyperparams)} given on the command line")
    if a.net_arch is not None:
        source.append(f"net_arch {a.net_arch} instead of the zoo's")
    if hp_all and steps != hp_all.get("n_timesteps"):
        source.append(f"{steps} steps instead of the zoo's {hp_all['n_timesteps']}")
    print(format_table(res, f"{a.algo} baseline"))
    record = {"kind": "sb3_baseline", "command": commands[0], "resumed_with": commands[1:], "algo": a.algo,
              "train_env_id": a.env,
              "train_seed": a.seed, "train_steps": steps, "hyperparams": hp, "train_env_kwargs": a.env_kwargs or {},
              "hyperparams_source": "; ".join(source), "train_wall_s": round(wall, 1),
              "model_file": str(out.with_suffix(".zip") if out.suffix != ".zip" else out),
              "evaluation": res, "versions": _versions(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    jpath = out.with_suffix(".json")
    _write_json(jpath, record)
    print(f"[salsa-eval baseline] wrote {jpath}", file=sys.stderr)
    return 0


# --- main -----------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """``salsa-eval``; ``salsa-eval baseline ...`` trains a baseline."""
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    torch.set_num_threads(1)
    if argv and argv[0] == "baseline":
        return _baseline_main(argv[1:])
    p = argparse.ArgumentParser(prog="salsa-eval", description="Evaluate a SALSA or SB3 policy over seeds.",
                                epilog="Also: salsa-eval baseline --help")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", help="SALSA model file (.npz)")
    src.add_argument("--sb3", help="Stable-Baselines3 model file (.zip)")
    p.add_argument("--algo", default="td3", choices=SB3_ALGOS, help="SB3 algorithm of --sb3")
    p.add_argument("--env", default=None, help="environment id (default: the model's env_id)")
    p.add_argument("--seeds", default="0-99", help="e.g. 0-99 or 1,2,3")
    p.add_argument("--env-kwargs", default=None, help="e.g. g=15,m=1.1")
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--save-episodes", default=None, metavar="NPZ",
                   help="write every step as logged arrays (obs, action, prev_action, episode, seed, dt): "
                        "nominal operation for salsa-calibrate or salsa-distill")
    p.add_argument("--quiet", action="store_true", help="print only the summary line")
    a = p.parse_args(argv)
    try:
        seeds = parse_seeds(a.seeds)
        env_kwargs = parse_env_kwargs(a.env_kwargs)
    except ValueError as e:
        p.error(str(e))
    if a.env is not None:
        checked_env_id("salsa-eval", a.env)
    keep = a.save_episodes is not None
    if a.model:
        from salsa_ros.runtime.model_file import ModelFileError, load_model
        from salsa_ros.tools.envs import EnvIdError
        try:
            model = load_model(a.model)
            env_id = a.env or model.metadata["env_id"]
            if not env_id:
                fail("salsa-eval", f"{a.model} names no environment (distilled from logs?): give --env ID")
            checked_env_id("salsa-eval", env_id)
            res = evaluate_policy(model, env_id, seeds, env_kwargs, progress=not a.quiet, keep_episodes=keep)
            res["model_id"] = model.model_id
        except (ModelFileError, EnvIdError) as e:  # e.g. a model file naming a module:Id not importable here
            fail("salsa-eval", str(e))
        label, res["model_file"] = f"SALSA model {a.model}", a.model
    else:
        if a.env is None:
            p.error("--env is required with --sb3")
        try:
            sb3_model = load_sb3(a.sb3, a.algo)
        except (FileNotFoundError, ValueError) as e:
            fail("salsa-eval", str(e))
        res = evaluate_policy(sb3_model, a.env, seeds, env_kwargs, progress=not a.quiet, keep_episodes=keep)
        label, res["model_file"], res["algo"] = f"SB3 {a.algo} {a.sb3}", a.sb3, a.algo
    if keep:
        save_episodes(a.save_episodes, res.pop("episodes"), res)
        print(f"[salsa-eval] wrote {a.save_episodes}", file=sys.stderr)
    table = format_table(res, label)
    print(table.splitlines()[-1] if a.quiet else table)
    if a.json:
        res.update(command=_command(argv), versions=_versions())
        _write_json(a.json, res)
        print(f"[salsa-eval] wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
