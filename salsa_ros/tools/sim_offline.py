# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""The lockstep sim and controller as one offline loop: recordings of nominal operation without ROS.

    python -m salsa_ros.tools.sim_offline MODEL --env-id salsa/Pendulum-v0 --episodes 1100 --seed 50000 \\
        --obs-noise 0.01 --out runs/pendulum_sim_nominal.npz

Episode e (0-based) is what ``ros2 run salsa_ros sim`` with ``seed:=SEED`` and the controller produce in
lockstep for that episode: the environment reset with seed SEED + e, the sim's fault injector (observation
noise drawn from its generator seeded [SEED, e]) and the controller's a_t = model.act(s_t, a_{t-1}) from the
model's reset action (tests/test_ros_sim_controller.py holds the nodes to this loop). The file is what
salsa-fit-plant and salsa-calibrate read: obs (what the controller and the monitor saw), action (the
executed action, after faults and clipping: what the sim publishes on salsa/executed_action), episode, dt.
It takes seconds where the nodes take minutes, for the same trajectories. (``salsa-eval --save-episodes``
logs a model's own evaluation episodes; this is the sim node's loop: its seeding and its faults, sensor
noise included, as the monitor beside it sees them.)
"""
from __future__ import annotations

import argparse
import sys
from typing import NamedTuple, Optional, Sequence

import numpy as np


class OfflineRun(NamedTuple):
    obs: np.ndarray
    """s_t as published (faults applied), (steps, n)."""
    action: np.ndarray
    """The executed a_t, (steps, m)."""
    command: np.ndarray
    """The controller's a_t (before faults), (steps, m)."""
    episode: np.ndarray
    """Episode index per step, (steps,)."""
    returns: np.ndarray
    """Return of each episode, (episodes,)."""
    dt: Optional[float]


def run_offline(model, env_id: str, seed: int, n_episodes: int, schedule=None, env_kwargs: dict | None = None,
                progress: bool = False) -> OfflineRun:
    """Run ``n_episodes`` of the lockstep sim + controller loop (see the module docstring)."""
    from salsa_ros.tools.envs import make_env, set_env_params
    from salsa_ros.tools.faults import FaultInjector
    env = make_env(env_id, **(env_kwargs or {}))
    inj = FaultInjector(schedule, seed)
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    obs_rows, act_rows, cmd_rows, eps, rets = [], [], [], [], []
    it = range(n_episodes)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="episodes", unit="ep", file=sys.stderr, mininterval=2.0, disable=None)
    for ep in it:
        nominal = {}
        obs, _ = env.reset(seed=seed + ep)
        inj.start_episode(ep)
        prev, step, ret = model.reset_action.copy(), 0, 0.0
        while True:
            o = inj.observation(np.asarray(obs, dtype=np.float64), step)
            a = model.act(o, prev)
            prev = a
            ch = inj.changes(step)
            for k in ch:
                nominal.setdefault(k, getattr(env.unwrapped, k))
            if ch:
                set_env_params(env, **ch)
            ex = np.clip(inj.action(a, step), low, high)
            obs_rows.append(o)
            act_rows.append(ex)
            cmd_rows.append(a)
            eps.append(ep)
            obs, r, term, trunc, _ = env.step(ex.reshape(env.action_space.shape).astype(env.action_space.dtype))
            step += 1
            ret += float(r)
            if term or trunc:
                break
        if nominal:
            set_env_params(env, **nominal)
        rets.append(ret)
    dt = getattr(env.unwrapped, "dt", None)
    env.close()
    m = int(np.prod(env.action_space.shape))
    return OfflineRun(np.asarray(obs_rows), np.asarray(act_rows).reshape(-1, m), np.asarray(cmd_rows).reshape(-1, m),
                      np.asarray(eps, dtype=np.int64), np.asarray(rets), None if dt is None else float(dt))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m salsa_ros.tools.sim_offline", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="the SALSA model file the controller runs")
    p.add_argument("--env-id", required=True, help="the sim's env_id (config/pendulum.yaml: salsa/Pendulum-v0)")
    p.add_argument("--env-kwargs", default="{}", help="the sim's env_kwargs, YAML (default {})")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="the sim's seed parameter")
    p.add_argument("--obs-noise", type=float, default=0.0, help="the sim's fault_obs_noise_std")
    p.add_argument("--obs-hold", default="", metavar="HELD/PERIOD@STEP",
                   help="the sim's fault_obs_hold: held (frozen) readings, e.g. 4/5@100 (default: none)")
    p.add_argument("--out", required=True, help="npz file to write (obs, action, episode, dt)")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    import yaml

    from salsa_ros import ModelFileError, load_model
    from salsa_ros.tools.faults import FaultSchedule
    try:
        model = load_model(args.model)
        try:
            kwargs = yaml.safe_load(args.env_kwargs) or {}
        except yaml.YAMLError as e:
            raise ValueError(f"--env-kwargs is not YAML: {str(e).splitlines()[0]}") from None
        if not isinstance(kwargs, dict):
            raise ValueError(f"--env-kwargs must be a mapping, got {args.env_kwargs!r}")
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        schedule = FaultSchedule.from_strings(obs_noise_std=args.obs_noise, obs_hold=args.obs_hold)
        run = run_offline(model, args.env_id, args.seed, args.episodes, schedule, kwargs, progress=True)
    except (ModelFileError, ValueError, OSError) as e:
        print(f"sim_offline: error: {e}", file=sys.stderr)
        return 2
    np.savez(args.out, obs=run.obs, action=run.action, episode=run.episode,
             dt=np.nan if run.dt is None else run.dt)
    print(f"{args.episodes} episodes, {len(run.obs)} steps ({len(run.obs) * (run.dt or 0) / 3600:.2f} h), "
          f"mean return {run.returns.mean():.1f} -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
