# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-analyze: the paper's interpretability figures from a model file and a recorded run.

A run is an ``.npz`` (arrays ``obs`` (T, n), optional ``action`` (T, m)), an
MCAP file or rosbag2 (mcap) bag directory written by our nodes or by
``ros2 bag record -s mcap`` (Float64MultiArray observation/action topics), or a
fresh rollout of the model in a gymnasium env (``--rollout Pendulum-v1``).

Figures (PNG, matplotlib Agg), each with the numbers behind it in an ``.npz``
of the same name, plus ``summary.json``:

``timeseries``          action, state, rho(I + A_t) and rho(A_t) with the rho = 1 line, max |Im lambda|
``contours``            rho / max |Im lambda| / rho(A) of ``sweep`` over (time, coordinate), trajectory in red,
                        the rho = 1 contour in white (paper Figs. Pendulum / CartPole)
``phase_plane``         2-D rho maps over two coordinates at chosen steps with the trajectory so far
                        (paper Fig. LunarLander); ``phase_plane.gif`` animates them
``kreiss_floquet``      Kreiss constant of I + A_t where rho <= 1; Floquet multipliers and exponents per
                        detected period, the period marked (paper Fig. transient growth / Floquet)
``rho_vs_action_diff``  rho against ||a_t - a_{t-1}|| with their correlation (paper appendix)
``chatter``             the monitor's chatter readout: |a_t - a_{t-1}| and the share of sign reversals of
                        the action change over the window (salsa_ros.runtime.chatter), the WARN level marked

Usage::

    salsa-analyze MODEL RUN [-o OUT_DIR] [options]      # python -m salsa_ros.tools.analyze ...
    salsa-analyze MODEL --rollout Pendulum-v1 --seed 0 -o OUT_DIR
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

__all__ = ["AnalyzeError", "Run", "load_run", "rollout", "compute_timeseries", "compute_contours",
           "compute_phase_plane", "compute_kreiss_floquet", "compute_action_diff", "compute_chatter", "analyze_run",
           "main",
           "FIGURES"]

FIGURES = ("timeseries", "contours", "phase_plane", "kreiss_floquet", "rho_vs_action_diff", "chatter")

# Coordinate names and units per env, for axis labels.
_OBS_NAMES = {
    "Pendulum": ["cos θ", "sin θ", "θ̇ (rad/s)"],
    "CartPole": ["x (m)", "ẋ (m/s)", "θ (rad)", "θ̇ (rad/s)"],
    "LunarLander": ["x (norm.)", "y (norm.)", "vx (norm.)", "vy (norm.)", "angle (rad)",
                    "ang. vel. (norm.)", "leg 1 contact", "leg 2 contact"],
    # gymnasium's BipedalWalker: hull, then per leg hip/knee angle and speed and ground contact, then 10 lidar
    "BipedalWalker": ["hull angle (rad)", "hull ang. vel. (norm.)", "vx (norm.)", "vy (norm.)",
                      "hip 1 angle", "hip 1 speed", "knee 1 angle", "knee 1 speed", "leg 1 contact",
                      "hip 2 angle", "hip 2 speed", "knee 2 angle", "knee 2 speed", "leg 2 contact",
                      *[f"lidar {i}" for i in range(10)]],
}
_ACT_NAMES = {
    "Pendulum": ["torque (N·m)"],
    "CartPole": ["force (× force_mag)"],
    "LunarLander": ["main engine", "lateral engine"],
    "BipedalWalker": ["hip 1 torque", "knee 1 torque", "hip 2 torque", "knee 2 torque"],
}
# The time-series figure draws at most this many state coordinates (BipedalWalker: the body, not the lidar);
# the .npz beside it keeps them all.
MAX_STATE_LINES = 14


class AnalyzeError(ValueError):
    """The model and run cannot be analysed as asked (a clear, user-facing message)."""


def _env_key(env_id: str) -> Optional[str]:
    for k in _OBS_NAMES:
        if k in (env_id or ""):
            return k
    return None


def obs_names(model) -> list[str]:
    k = _env_key(model.metadata.get("env_id", ""))
    names = _OBS_NAMES.get(k, [])
    return [names[i] if i < len(names) else f"s[{i}]" for i in range(model.obs_dim)]


def action_names(model) -> list[str]:
    k = _env_key(model.metadata.get("env_id", ""))
    names = _ACT_NAMES.get(k, [])
    return [names[i] if i < len(names) else f"a[{i}]" for i in range(model.action_dim)]


# --- the run ------------------------------------------------------------------------------------
@dataclass
class Run:
    """A run aligned per step, validated against a model."""

    obs: np.ndarray
    """s_t, (T, n)."""
    action: np.ndarray
    """a_t, the executed action at s_t, (T, m); NaN where unknown."""
    prev_action: np.ndarray
    """a_{t-1} used for A_t and the action difference, (T, m); the model's reset action at episode starts."""
    name: str = "run"
    dt: float = 1.0
    """Seconds per step (1.0 and ``dt_known=False`` when the run does not say)."""
    dt_known: bool = False
    rho_recorded: Optional[np.ndarray] = None
    """rho(I + A_t) as recorded by the monitor, (T,), NaN where absent; None if never."""
    at_risk_recorded: Optional[np.ndarray] = None
    """The monitor's alarm flag (1.0 raised, 0.0 not, NaN: no report for the step), (T,); None if never."""
    episode: Optional[np.ndarray] = None
    stamps_ns: Optional[np.ndarray] = None
    info: dict = field(default_factory=dict)

    def __len__(self):
        return int(self.obs.shape[0])


_NPZ_KEYS = {
    "obs": ("obs", "observations", "observation", "states", "state"),
    "action": ("action", "actions"),
    "prev_action": ("prev_action", "prev_actions"),
    "rho": ("rho", "spectral_radius", "rho_monitor"),
    "stamps": ("stamps_ns", "stamp_ns", "stamps"),
    "episode": ("episode", "episodes"),
    "dt": ("dt",),
    "at_risk": ("at_risk", "alarm"),
}


def _pick(d: Mapping, kind: str):
    for k in _NPZ_KEYS[kind]:
        if k in d:
            return d[k]
    return None


def _as_2d(a, name: str, width: int, what: str, model_id: str) -> np.ndarray:
    x = np.asarray(a, dtype=np.float64)
    if x.ndim == 1 and width == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise AnalyzeError(f"{name} must be a (T, {width}) array, got shape {x.shape}")
    if x.shape[1] != width:
        raise AnalyzeError(f"{name} vectors have size {x.shape[1]}, but model {model_id} expects "
                           f"{what}={width} (expected {width}, got {x.shape[1]}); pick components with "
                           f"--{name.replace('_', '-')}-index")
    return x


def load_run(run, model, obs_topic: str = "/salsa/observation", action_topic: Optional[str] = "/salsa/action",
             obs_field: str = "data", action_field: str = "data", obs_index=None, action_index=None,
             episode: Optional[int] = None, dt: Optional[float] = None, name: Optional[str] = None) -> Run:
    """Load and validate a run for ``model``.

    Parameters
    ----------
    run : path, RunData, mapping of arrays, or Run
        ``.npz`` (keys ``obs`` and optionally ``action``, ``prev_action``,
        ``rho``, ``stamps_ns``, ``episode``, ``dt``; ``observations`` /
        ``actions`` are accepted too), ``.mcap`` file or bag directory.
    model : SalsaModel
        The model the run is validated against (``obs_dim``, ``action_dim``); its reset action is
        a_{t-1} at episode starts.
    obs_topic, action_topic, obs_field, action_field, obs_index, action_index
        Where the vectors are in a bag (see ``salsa_ros.runtime.recordings.read_run``).
        ``obs_index``/``action_index`` also select components of npz arrays.
    episode : int, optional
        Keep only this episode (when the run records episodes).
    dt : float, optional
        Seconds per step; default from the run (``dt`` key of an npz, ``dt`` in a
        recording's ``salsa_run`` metadata: the sim writes its environment's, the
        monitor its ``dt`` parameter), else 1 step with ``dt_known`` False. The
        spacing of the stamps is never taken for it (a lockstep sim's is its
        wall-clock pace, a loaded machine's anything); it goes to ``info['wall_step_s']``.
    name : str, optional
        Name of the run in messages and in the result; default the file's stem, else "run".

    Raises
    ------
    AnalyzeError
        Missing file, missing topic (the message names it and lists the topics
        present), vectors of the wrong size for the model, an empty run, NaN/Inf.

    """
    from salsa_ros.runtime.recordings import RecordingError, RunData, parse_index, read_run

    mid = model.model_id or "?"
    stamps = rho = ep = risk = None
    dt_run = None
    if isinstance(run, Run):
        return run
    if isinstance(run, (str, os.PathLike)):
        p = Path(run)
        if not p.exists():
            raise AnalyzeError(f"run not found: {p}")
        name = name or p.stem
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                run = {k: z[k] for k in z.files}
        else:
            try:
                run = read_run(p, obs_topic=obs_topic, action_topic=action_topic, obs_field=obs_field,
                               action_field=action_field, obs_index=obs_index, action_index=action_index)
            except RecordingError as e:
                raise AnalyzeError(str(e)) from None
            obs_index = action_index = None  # already applied
    if isinstance(run, RunData):
        name = name or Path(run.source).stem or "run"
        obs, act, prev = run.obs, run.action, run.prev_action
        stamps, ep = run.stamps_ns, run.episode
        rho = run.rho if np.any(np.isfinite(run.rho)) else None
        risk = _recorded_flag(run)
        try:  # a recorder that knows the step (the sim's env, the monitor's dt) writes it
            dt_run = float(run.metadata.get("salsa_run", {}).get("dt"))
        except (TypeError, ValueError):
            dt_run = None
        if dt_run is not None and not (np.isfinite(dt_run) and dt_run > 0):
            dt_run = None  # 0 / '' / nan: the recorder did not know
        if act.size == 0:
            act = prev = None
    elif isinstance(run, Mapping):
        obs = _pick(run, "obs")
        if obs is None:
            raise AnalyzeError(f"run has no observations: expected one of the keys {_NPZ_KEYS['obs']}, "
                               f"got {sorted(run)}")
        act, prev = _pick(run, "action"), _pick(run, "prev_action")
        rho, stamps, ep = _pick(run, "rho"), _pick(run, "stamps"), _pick(run, "episode")
        risk = _pick(run, "at_risk")
        d = _pick(run, "dt")
        dt_run = float(np.asarray(d)) if d is not None else None
    else:
        raise AnalyzeError(f"run must be a path, RunData or mapping of arrays, got {type(run).__name__}")
    name = name or "run"
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim == 1 and model.obs_dim > 1 and obs.size == 0:
        obs = obs.reshape(0, model.obs_dim)
    oi, ai = parse_index(obs_index), parse_index(action_index)
    if oi is not None:
        obs = np.asarray(obs)[:, oi]
    if obs.ndim == 2 and obs.shape[0] == 0 or obs.size == 0:
        raise AnalyzeError(f"run {name!r} is empty: no observations")
    obs = _as_2d(obs, "obs", model.obs_dim, "obs_dim", mid)
    T = obs.shape[0]
    bad = ~np.all(np.isfinite(obs), axis=1)
    if bad.any():
        raise AnalyzeError(f"run {name!r}: observation at step {int(np.argmax(bad))} contains NaN or Inf")
    m = model.action_dim

    def fit(a, nm):
        if a is None:
            return None
        a = np.asarray(a, dtype=np.float64)
        if ai is not None and a.ndim == 2:
            a = a[:, ai]
        a = _as_2d(a, nm, m, "action_dim", mid)
        if a.shape[0] == T - 1:  # run_episode style: T+1 observations, T actions
            a = np.vstack([a, np.full((1, m), np.nan)])
        if a.shape[0] != T:
            raise AnalyzeError(f"run {name!r}: {nm} has {a.shape[0]} rows, observations {T}")
        return a

    act, prev = fit(act, "action"), fit(prev, "prev_action")
    if ep is not None:
        ep = np.asarray(ep).reshape(-1)
        if ep.shape[0] != T:
            ep = None
    if stamps is not None:
        stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
        if stamps.shape[0] != T:
            stamps = None
    if rho is not None:
        rho = np.asarray(rho, dtype=np.float64).reshape(-1)
        if rho.shape[0] != T:
            rho = None
    if risk is not None:
        risk = np.asarray(risk, dtype=np.float64).reshape(-1)
        if risk.shape[0] != T:
            risk = None
    # a_{t-1}: recorded, else the previous step's action; the reset action at episode starts.
    reset = np.broadcast_to(model.reset_action, (T, m)).copy()
    if prev is None:
        prev = reset.copy()
        if act is not None:
            prev[1:] = act[:-1]
    starts = np.zeros(T, bool)
    starts[0] = True
    if ep is not None:
        starts[1:] |= ep[1:] != ep[:-1]
    prev = np.where(np.isnan(prev) | starts[:, None], reset, prev)
    if act is None:
        act = np.full((T, m), np.nan)
    if episode is not None:
        if ep is None or not np.any(ep == episode):
            have = sorted(set(ep.tolist())) if ep is not None else []
            raise AnalyzeError(f"run {name!r} has no episode {episode} (episodes: {have or 'not recorded'})")
        keep = ep == episode
        obs, act, prev, ep = obs[keep], act[keep], prev[keep], ep[keep]
        stamps = stamps[keep] if stamps is not None else None
        rho = rho[keep] if rho is not None else None
        risk = risk[keep] if risk is not None else None
    info: dict = {}
    if stamps is not None and len(stamps) > 1 and np.all(np.diff(stamps) > 0):
        info["wall_step_s"] = float(np.median(np.diff(stamps))) * 1e-9  # how fast it ran, not the system's dt
    if dt is not None:
        dt_val, dt_known, info["dt_source"] = float(dt), True, "--dt"
    elif dt_run is not None:
        dt_val, dt_known, info["dt_source"] = dt_run, True, "recorded"
    else:
        dt_val, dt_known, info["dt_source"] = 1.0, False, "unknown (1 step)"
    if not (np.isfinite(dt_val) and dt_val > 0):
        raise AnalyzeError(f"dt must be a positive number of seconds, got {dt_val!r}")
    return Run(obs, act, prev, name, dt_val, dt_known, rho_recorded=rho, at_risk_recorded=risk, episode=ep,
               stamps_ns=stamps, info=info)


def _recorded_flag(run) -> Optional[np.ndarray]:
    """Return the monitor's at_risk per observation of a RunData (NaN where no report belongs), or None."""
    if not run.reports:
        return None
    import bisect
    flag = np.full(len(run.stamps_ns), np.nan)
    stamps = list(run.stamps_ns)
    for d in run.reports:  # a report belongs to the latest observation logged at or before its stamp
        i = bisect.bisect_right(stamps, d["stamp_ns"]) - 1
        if i >= 0:
            flag[i] = 1.0 if d.get("at_risk") else 0.0
    return flag


def rollout(model, env_id: Optional[str] = None, seed: int = 0, max_steps: Optional[int] = None,
            env_kwargs: Optional[dict] = None) -> dict:
    """Roll the model out in a gymnasium env (a_{-1} = reset action; the executed, clipped action is fed back).

    Returns arrays for an ``.npz`` run: obs (T, n) (the T observations the policy acted on), action (T, m),
    reward (T,), dt.
    """
    from salsa_ros.tools.envs import make_env
    from salsa_ros.tools.evaluate import run_episode

    env_id = env_id or model.metadata.get("env_id")
    env = make_env(env_id, **(env_kwargs or {}))
    try:
        ep = run_episode(model, env, seed, max_steps=max_steps, reset_action=model.reset_action)
        base = env.unwrapped
        dt = float(getattr(base, "dt", getattr(base, "tau", 1.0 / env.metadata.get("render_fps", 1) if
                                               env.metadata.get("render_fps") else 1.0)))
    finally:
        env.close()
    T = ep["length"]
    return {"obs": ep["observations"][:T], "action": ep["actions"], "reward": ep["rewards"],
            "dt": np.float64(dt), "seed": np.int64(seed), "env_id": np.str_(env_id),
            "return": np.float64(ep["return"])}


# --- the numbers ------------------------------------------------------------------------------
def _local(model, obs, prev):
    from salsa_ros.runtime.stability import local_stability
    return local_stability(model.dynamics(obs, prev))


def compute_timeseries(model, run: Run) -> dict:
    """Numbers of the time-series figure: rho(I + A_t), rho(A_t), max |Im lambda| per step."""
    ls = _local(model, run.obs, run.prev_action)
    out = {"t": np.arange(len(run)), "time_s": np.arange(len(run)) * run.dt, "obs": run.obs,
           "action": run.action, "prev_action": run.prev_action, "rho": ls.spectral_radius,
           "rho_A": ls.spectral_radius_A, "max_imag": ls.max_imag,
           "eig_real": ls.eigenvalues.real, "eig_imag": ls.eigenvalues.imag,
           "regime": np.asarray(ls.regime, dtype=str)}
    if run.rho_recorded is not None:
        out["rho_recorded"] = run.rho_recorded
    if run.at_risk_recorded is not None:
        out["at_risk_recorded"] = run.at_risk_recorded
    if run.episode is not None:
        out["episode"] = run.episode
    return out


def default_range(values: np.ndarray, pad: float = 0.15) -> tuple[float, float]:
    """Return the data's range widened by ``pad`` of its span (at least ±0.1 around a constant)."""
    lo, hi = float(np.min(values)), float(np.max(values))
    span = hi - lo
    if span < 1e-9:
        w = 0.1 * max(1.0, abs(lo))
        return lo - w, hi + w
    return lo - pad * span, hi + pad * span


def _ranges_for(run: Run, dims: Sequence[int], ranges: Optional[Mapping[int, tuple]]) -> dict[int, tuple]:
    out = {}
    for d in dims:
        if ranges and d in ranges:
            lo, hi = (float(x) for x in ranges[d])
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                raise AnalyzeError(f"range for coordinate {d} must be finite with lo < hi, got {ranges[d]!r}")
            out[d] = (lo, hi)
        else:
            out[d] = default_range(run.obs[:, d])
    return out


def _check_dims(model, dims, what: str) -> list[int]:
    dims = [int(d) for d in dims]
    bad = [d for d in dims if not 0 <= d < model.obs_dim]
    if bad:
        raise AnalyzeError(f"{what}: coordinate(s) {bad} out of range for obs_dim={model.obs_dim}")
    return dims


def compute_contours(model, run: Run, dims: Optional[Sequence[int]] = None,
                     ranges: Optional[Mapping[int, tuple]] = None, n: int = 41, max_columns: int = 400) -> dict:
    """Neighbourhood sweep (paper Algorithm 1) over (time, coordinate) for each of ``dims``.

    For each step t in ``steps`` (every step, or a stride so that at most
    ``max_columns`` remain) and each coordinate d, ``sweep(model, s_t, d, range_d, n,
    prev_action=a_{t-1})``. Keys: ``steps``, ``dims``, and per d ``grid_d{d}`` (n,),
    ``rho_d{d}``, ``rho_A_d{d}``, ``max_imag_d{d}`` (len(steps), n), ``traj_d{d}``.
    """
    from salsa_ros.runtime.stability import sweep

    if dims is None:
        dims = list(range(min(model.obs_dim, 4)))
    dims = _check_dims(model, dims, "contour dims")
    rng = _ranges_for(run, dims, ranges)
    stride = max(1, math.ceil(len(run) / max_columns))
    steps = np.arange(0, len(run), stride)
    out: dict[str, Any] = {"steps": steps, "time_s": steps * run.dt, "dims": np.asarray(dims), "n": n}
    for d in dims:
        rows = [sweep(model, run.obs[t], d, rng[d], n, prev_action=run.prev_action[t]) for t in steps]
        out[f"grid_d{d}"] = rows[0].grid[0]
        out[f"rho_d{d}"] = np.stack([r.spectral_radius for r in rows])
        out[f"rho_A_d{d}"] = np.stack([r.spectral_radius_A for r in rows])
        out[f"max_imag_d{d}"] = np.stack([r.max_imag for r in rows])
        out[f"traj_d{d}"] = run.obs[steps, d]
        out[f"range_d{d}"] = np.asarray(rng[d])
    return out


def compute_phase_plane(model, run: Run, dims: Sequence[int] = (0, 1), frames: Optional[Sequence[int]] = None,
                        ranges: Optional[Mapping[int, tuple]] = None, n: int = 41, n_frames: int = 6) -> dict:
    """Compute 2-D rho(I + A) and max |Im lambda| maps over coordinates ``dims`` = (x, y) at steps ``frames``.

    The other coordinates (and a_{t-1}) are held at their values at that step.
    """
    from salsa_ros.runtime.stability import sweep

    dims = _check_dims(model, dims, "phase-plane dims")
    if len(dims) != 2 or dims[0] == dims[1]:
        raise AnalyzeError(f"phase-plane dims must be two different coordinates, got {dims}")
    T = len(run)
    if frames is None:
        frames = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    frames = np.asarray([int(f) for f in frames])
    if frames.size == 0 or np.any((frames < 0) | (frames >= T)):
        raise AnalyzeError(f"phase-plane frames must be steps in [0, {T}), got {frames.tolist()}")
    rng = _ranges_for(run, dims, ranges)
    res = [sweep(model, run.obs[t], dims, [rng[dims[0]], rng[dims[1]]], n, prev_action=run.prev_action[t])
           for t in frames]
    return {"frames": frames, "dims": np.asarray(dims), "x": res[0].grid[0], "y": res[0].grid[1],
            "rho": np.stack([r.spectral_radius for r in res]),  # (F, nx, ny), indexing ij
            "rho_A": np.stack([r.spectral_radius_A for r in res]),
            "max_imag": np.stack([r.max_imag for r in res]),
            "traj": run.obs[:, dims], "range_x": np.asarray(rng[dims[0]]), "range_y": np.asarray(rng[dims[1]])}


def compute_kreiss_floquet(model, run: Run, rho: Optional[np.ndarray] = None, period_dim: Optional[int] = None,
                           kreiss_every: int = 1, min_distance: int = 2, rel_prominence: float = 0.25) -> dict:
    """Compute Kreiss constants of M_t = I + A_t and Floquet multipliers/exponents per detected period.

    The Kreiss constant of M_t = I + A_t where rho(M_t) <= 1 (NaN elsewhere / skipped steps), and
    Floquet multipliers/exponents of Phi = prod (I + A_t) over each detected period [t_k, t_{k+1})
    of the state coordinate ``period_dim`` (default: the one with the largest standard deviation
    over the second half of the run). Peaks must stand out by ``rel_prominence`` of that
    coordinate's range over the second half (so a swing-up transient does not hide the cycle).
    """
    from salsa_ros.runtime.stability import detect_period, floquet, kreiss_constant

    A = model.dynamics(run.obs, run.prev_action)
    h = A.shape[-1]
    M = np.eye(h) + A
    if rho is None:
        rho = _local(model, run.obs, run.prev_action).spectral_radius
    T = len(run)
    kreiss = np.full(T, np.nan)
    idx = np.arange(0, T, max(1, int(kreiss_every)))
    idx = idx[rho[idx] <= 1.0]
    if idx.size:
        kreiss[idx] = np.asarray(kreiss_constant(M[idx]), dtype=np.float64).reshape(-1)
    late = run.obs[T // 2:]  # the steady part: a swing-up transient would dominate the whole run
    if period_dim is None:
        period_dim = int(np.argmax(late.std(axis=0)))
    period_dim = _check_dims(model, [period_dim], "period dim")[0]
    sig = run.obs[:, period_dim]
    span = float(np.ptp(late[:, period_dim])) if T >= 2 else 0.0
    prom = rel_prominence * span if span > 0 else None
    pr = detect_period(sig, min_distance=min_distance, prominence=prom, dt=run.dt)
    peaks = np.asarray(pr.peaks if pr is not None else [], dtype=int)
    mult, expo, bounds = [], [], []
    for t1, t2 in zip(peaks[:-1], peaks[1:]):
        mu, ex = floquet(A[t1:t2], run.dt)
        mult.append(mu)
        expo.append(ex)
        bounds.append((t1, t2))
    out = {"t": np.arange(T), "rho": rho, "kreiss": kreiss, "kreiss_steps": idx, "period_dim": period_dim,
           "signal": sig, "peaks": peaks, "period_bounds": np.asarray(bounds, dtype=int).reshape(-1, 2),
           "multipliers": np.asarray(mult, dtype=np.complex128).reshape(-1, h),
           "exponents": np.asarray(expo, dtype=np.complex128).reshape(-1, h), "dt": run.dt,
           "last_period": np.asarray([pr.t1, pr.t2] if pr is not None else [], dtype=int),
           "period_s": float(pr.period) if pr is not None else float("nan")}
    return out


def _pearson(x, y) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.std(x[ok]) == 0 or np.std(y[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def _spearman(x, y) -> float:
    from scipy.stats import rankdata
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return float("nan")
    return _pearson(rankdata(x[ok]), rankdata(y[ok]))


def _lag1(x) -> float:
    x = x[np.isfinite(x)]
    return _pearson(x[:-1], x[1:]) if x.size > 3 else float("nan")


def compute_action_diff(model, run: Run, rho: Optional[np.ndarray] = None) -> dict:
    """Compare rho(I + A_t) with ||a_t - a_{t-1}|| (a_{-1} = the reset action).

    Also computes the Pearson and Spearman correlation and each signal's lag-1 autocorrelation (smoothness).
    """
    if rho is None:
        rho = _local(model, run.obs, run.prev_action).spectral_radius
    diff = np.linalg.norm(run.action - run.prev_action, axis=1)  # NaN where a_t unknown
    return {"t": np.arange(len(run)), "rho": rho, "action_diff": diff,
            "pearson": _pearson(rho, diff), "spearman": _spearman(rho, diff),
            "lag1_rho": _lag1(rho), "lag1_action_diff": _lag1(diff)}


def compute_chatter(model, run: Run, window: int = 40, deadband: float = 0.1, warn: float = math.nan) -> dict:
    """Compute the monitor's report.chatter at every step of the run (a_{t-1} pushed at step t, restarted per episode).

    ``deadband`` is a share of the action half-range, as the monitor's ``chatter_deadband``.
    """
    from salsa_ros.runtime.chatter import ChatterWindow
    half = (np.asarray(model.action_high, dtype=np.float64) - np.asarray(model.action_low, dtype=np.float64)) / 2
    try:
        w = ChatterWindow(model.action_dim, window, float(deadband) * half)
    except ValueError as e:
        raise AnalyzeError(str(e)) from None
    share = np.full(len(run), np.nan)
    for t in range(len(run)):
        if t and run.episode is not None and run.episode[t] != run.episode[t - 1]:
            w.reset()
        share[t] = w.push(run.prev_action[t])
    da = np.abs(run.action - run.prev_action)  # NaN where a_t is unknown
    over = share > warn
    return {"t": np.arange(len(run)), "action": run.action, "abs_action_diff": da, "chatter": share,
            "window": np.int64(window), "deadband": np.float64(deadband), "warn": np.float64(warn),
            "fraction_over_warn": float(np.mean(over)), "chatter_max": float(np.nanmax(share))
            if np.isfinite(share).any() else float("nan")}


# --- the figures ------------------------------------------------------------------------------
def _figure(w, h):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _rho_norm(vals):
    from matplotlib.colors import TwoSlopeNorm
    v = np.asarray(vals)[np.isfinite(vals)]
    lo = min(float(v.min()) if v.size else 0.9, 0.99)
    hi = max(float(v.max()) if v.size else 1.1, 1.01)
    return TwoSlopeNorm(vmin=lo, vcenter=1.0, vmax=hi)


def _rho1(ax, X, Y, Z):
    if np.nanmin(Z) < 1.0 < np.nanmax(Z):
        ax.contour(X, Y, Z, levels=[1.0], colors="white", linewidths=1.4)


def _title(model, run: Run, what: str) -> str:
    env = model.metadata.get("env_id", "?")
    return f"{what} — {env}, model {model.model_id or '?'}, run {run.name}"


def _time_label(run: Run) -> str:
    return f"time step t (dt = {run.dt:g} s)" if run.dt_known else "time step t"


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a boolean array."""
    m = np.r_[False, np.asarray(mask, dtype=bool), False]
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def plot_timeseries(model, run: Run, ts: dict, path) -> None:
    many = model.obs_dim > 8  # then the state legend goes beside the axes: a wider figure
    fig = _figure(12 if many else 9, 8.5)
    axs = fig.subplots(4, 1, sharex=True)
    t = ts["t"]
    for i, nm in enumerate(action_names(model)):
        axs[0].plot(t, ts["action"][:, i], label=nm)
    axs[0].set_ylabel("action a_t")
    axs[0].legend(loc="upper right", fontsize=8)
    names = obs_names(model)
    from matplotlib import colormaps
    for i, nm in enumerate(names[:MAX_STATE_LINES]):  # tab20: the default cycle repeats after 10 lines
        axs[1].plot(t, ts["obs"][:, i], label=nm, color=colormaps["tab20"](i) if many else f"C{i}")
    axs[1].set_ylabel("state s_t")
    shown = "" if len(names) <= MAX_STATE_LINES else f"first {MAX_STATE_LINES} of {len(names)} coordinates"
    if many:  # many lines: the legend beside the axes, not over the curves
        axs[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.1), fontsize=7, ncol=2, title=shown or None,
                      title_fontsize=7)
    else:
        axs[1].legend(loc="upper right", fontsize=8, ncol=2)
    axs[2].plot(t, ts["rho"], color="C3", label="ρ(I + A_t) (one-step propagator)")
    axs[2].plot(t, ts["rho_A"], color="C0", ls="--", lw=1, label="ρ(A_t) (paper Alg. 2)")
    if "rho_recorded" in ts:
        axs[2].plot(t, ts["rho_recorded"], ".", color="k", ms=3, label="ρ(I + A_t) recorded by monitor")
    axs[2].axhline(1.0, color="k", lw=0.8, ls=":", label="ρ = 1")
    axs[2].set_ylabel("spectral radius ρ")
    axs[2].legend(loc="upper right", fontsize=8)
    axs[3].plot(t, ts["max_imag"], color="C2")
    axs[3].set_ylabel("max |Im λ(I + A_t)|")
    axs[3].set_xlabel(_time_label(run))
    if "at_risk_recorded" in ts:  # the monitor's alarm flag, as it was raised live, over every panel
        raised = np.nan_to_num(ts["at_risk_recorded"], nan=0.0) > 0.5
        for a, b in _spans(raised):
            for ax in axs:
                ax.axvspan(t[a] - 0.5, t[b - 1] + 0.5, color="red", alpha=0.15, lw=0,
                           label="alarm (monitor's at_risk)" if ax is axs[2] and a == _spans(raised)[0][0] else None)
        axs[2].legend(loc="upper right", fontsize=8)
    if "episode" in ts:
        for b in np.flatnonzero(np.diff(ts["episode"]) != 0) + 0.5:
            for ax in axs:
                ax.axvline(b, color="0.5", lw=0.8, ls="--")
    fig.suptitle(_title(model, run, "Action, state and local stability"), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def plot_contours(model, run: Run, c: dict, path, include_rho_A: bool = True) -> None:
    dims = [int(d) for d in c["dims"]]
    cols = [("rho", "ρ(I + A) over the neighbourhood", "RdBu_r"), ("max_imag", "max |Im λ|", "viridis")]
    if include_rho_A:
        cols.append(("rho_A", "ρ(A) (paper Alg. 2)", "RdBu_r"))
    fig = _figure(4.2 * len(cols), 2.6 * len(dims) + 0.8)
    axs = np.atleast_2d(fig.subplots(len(dims), len(cols), sharex=True, squeeze=False))
    names = obs_names(model)
    x = c["steps"]
    for i, d in enumerate(dims):
        g = c[f"grid_d{d}"]
        X, Y = np.meshgrid(x, g, indexing="ij")
        for j, (key, label, cmap) in enumerate(cols):
            ax = axs[i, j]
            Z = c[f"{key}_d{d}"]
            norm = _rho_norm(Z) if key.startswith("rho") else None
            pc = ax.pcolormesh(X, Y, Z, cmap=cmap, norm=norm, shading="nearest")
            if key.startswith("rho"):
                _rho1(ax, X, Y, Z)
            ax.plot(x, c[f"traj_d{d}"], color="red", lw=1.5, label="trajectory s_t")
            cb = fig.colorbar(pc, ax=ax)
            cb.set_label(label, fontsize=8)
            ax.set_ylabel(names[d])
            if i == 0:
                ax.set_title(label + (" (white: ρ = 1)" if key.startswith("rho") else ""), fontsize=9)
            if i == len(dims) - 1:
                ax.set_xlabel(_time_label(run))
    fig.suptitle(_title(model, run, "Neighbourhood stability contours (Alg. 1)"), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def _phase_panel(fig, ax, pp, k, key, model, cmap):
    dx, dy = (int(d) for d in pp["dims"])
    names = obs_names(model)
    X, Y = np.meshgrid(pp["x"], pp["y"], indexing="ij")
    Z = pp[key][k]
    norm = _rho_norm(pp[key]) if key.startswith("rho") else None
    pc = ax.pcolormesh(X, Y, Z, cmap=cmap, norm=norm, shading="nearest")
    if key.startswith("rho"):
        _rho1(ax, X, Y, Z)
    t = int(pp["frames"][k])
    tr = pp["traj"][: t + 1]
    ax.plot(tr[:, 0], tr[:, 1], color="red", lw=1.3)
    ax.plot(tr[-1, 0], tr[-1, 1], "o", color="red", mec="k", ms=5)
    ax.set_xlabel(names[dx])
    ax.set_ylabel(names[dy])
    return pc


def plot_phase_plane(model, run: Run, pp: dict, path) -> None:
    F = len(pp["frames"])
    ncol = min(F, 3)
    nrow = math.ceil(F / ncol)
    fig = _figure(4.3 * ncol, 3.6 * 2 * nrow + 0.6)
    axs = np.atleast_2d(fig.subplots(2 * nrow, ncol, squeeze=False))
    for k in range(F):
        r, cidx = divmod(k, ncol)
        for row, (key, label, cmap) in enumerate((("rho", "ρ(I + A)", "RdBu_r"),
                                                  ("max_imag", "max |Im λ|", "viridis"))):
            ax = axs[2 * r + row, cidx]
            pc = _phase_panel(fig, ax, pp, k, key, model, cmap)
            fig.colorbar(pc, ax=ax).set_label(label, fontsize=8)
            ax.set_title(f"t = {int(pp['frames'][k])}: {label}", fontsize=9)
    for k in range(F, nrow * ncol):
        r, cidx = divmod(k, ncol)
        axs[2 * r, cidx].set_axis_off()
        axs[2 * r + 1, cidx].set_axis_off()
    fig.suptitle(_title(model, run, "Phase-plane stability maps (white: ρ = 1; red: trajectory so far)"),
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def write_phase_gif(model, run: Run, pp: dict, path, fps: int = 5) -> bool:
    """Animate the rho maps of ``pp`` (PillowWriter); False when pillow is missing."""
    try:
        import PIL  # noqa: F401
        from matplotlib.animation import PillowWriter
    except ImportError:
        return False
    fig = _figure(5.2, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    cax = None
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=80):
        for k in range(len(pp["frames"])):
            ax.clear()
            pc = _phase_panel(fig, ax, pp, k, "rho", model, "RdBu_r")
            if cax is None:
                cb = fig.colorbar(pc, ax=ax)
                cb.set_label("ρ(I + A)")
                cax = cb.ax
            ax.set_title(f"{model.metadata.get('env_id', '?')} {run.name}: t = {int(pp['frames'][k])}",
                         fontsize=9)
            writer.grab_frame()
    return True


def plot_kreiss_floquet(model, run: Run, kf: dict, path) -> None:
    fig = _figure(12, 8)
    gs = fig.add_gridspec(3, 2, width_ratios=[2.2, 1])
    t = kf["t"]
    ax0 = fig.add_subplot(gs[0, 0])
    ax0.plot(t, kf["rho"], color="C3", label="ρ(I + A_t)")
    ax0.axhline(1.0, color="k", ls=":", lw=0.8, label="ρ = 1")
    ax0.set_ylabel("spectral radius ρ")
    ax0.legend(fontsize=8, loc="upper right")
    ax1 = fig.add_subplot(gs[1, 0], sharex=ax0)
    k = kf["kreiss"]
    ok = np.isfinite(k)
    if ok.any():
        ax1.plot(t, k, ".-", color="C4", ms=3)  # NaN (rho > 1 or skipped) breaks the line
        if np.nanmax(k) / max(np.nanmin(k), 1e-300) > 10:
            ax1.set_yscale("log")
    else:
        ax1.text(0.5, 0.5, "ρ > 1 at every evaluated step: no Kreiss constant", transform=ax1.transAxes,
                 ha="center")
    ax1.set_ylabel("Kreiss constant K(I + A_t)\n(where ρ ≤ 1)")
    ax2 = fig.add_subplot(gs[2, 0], sharex=ax0)
    pdim = int(kf["period_dim"])
    ax2.plot(t, kf["signal"], color="C0", label=obs_names(model)[pdim])
    if kf["peaks"].size:
        ax2.plot(kf["peaks"], kf["signal"][kf["peaks"]], "v", color="k", ms=5, label="detected peaks")
    if kf["last_period"].size:
        t1, t2 = (int(x) for x in kf["last_period"])
        for ax in (ax0, ax1, ax2):
            ax.axvspan(t1, t2, color="orange", alpha=0.25)
        ax2.text(0.01, 0.92, f"last period: t = {t1} … {t2} (T = {t2 - t1} steps)", transform=ax2.transAxes,
                 fontsize=8, va="top")
    else:
        ax2.text(0.01, 0.92, "no period detected (fewer than two peaks)", transform=ax2.transAxes, fontsize=8,
                 va="top")
    ax2.set_ylabel(f"period signal\n{obs_names(model)[pdim]}")
    ax2.set_xlabel(_time_label(run))
    ax2.legend(fontsize=8, loc="upper right")
    ax3 = fig.add_subplot(gs[0:2, 1])
    th = np.linspace(0, 2 * np.pi, 200)
    ax3.plot(np.cos(th), np.sin(th), color="k", lw=0.8, label="|λ| = 1")
    # Per-step multipliers e^{mu dt} = lambda^{1/T}: inside the unit circle iff the period contracts,
    # and bounded whatever the period length (lambda itself spans many decades).
    P = kf["multipliers"].shape[0]
    per_step = np.exp(kf["exponents"] * kf["dt"])
    for p in range(P):
        last = p == P - 1
        ax3.plot(per_step[p].real, per_step[p].imag, "o" if last else ".", color="C3" if last else "0.6",
                 ms=6 if last else 4, label="last period" if last else ("earlier periods" if p == 0 else None))
    ax3.set_aspect("equal", adjustable="datalim")
    ax3.set_xlabel("Re λ^(1/T) = Re e^(μ dt)")
    ax3.set_ylabel("Im λ^(1/T)")
    if P:
        lam = kf["multipliers"][-1]
        ax3.set_title(f"Floquet multipliers per step, {P} period(s)\nlast period: |λ|max = {np.abs(lam).max():.3g}",
                      fontsize=9)
    else:
        ax3.set_title("Floquet multipliers: no period detected", fontsize=9)
    ax3.legend(fontsize=8, loc="upper right")
    ax4 = fig.add_subplot(gs[2, 1])
    if P:
        mids = kf["period_bounds"].mean(axis=1)
        for i in range(kf["exponents"].shape[1]):
            ax4.plot(mids, kf["exponents"][:, i].real, "o-", ms=3, label=f"Re μ_{i + 1}")
        ax4.axhline(0, color="k", lw=0.8, ls=":")
        ax4.legend(fontsize=7)
    else:
        ax4.text(0.5, 0.5, "no period", transform=ax4.transAxes, ha="center")
    unit = "1/s" if run.dt_known else "1/step"
    ax4.set_xlabel("period centre (time step)")
    ax4.set_ylabel(f"Floquet exponent Re μ ({unit})")
    fig.suptitle(_title(model, run, "Transient growth (Kreiss) and Floquet analysis"), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def plot_action_diff(model, run: Run, ad: dict, path) -> None:
    fig = _figure(11, 4.2)
    gs = fig.add_gridspec(1, 2, width_ratios=[2.2, 1])
    ax = fig.add_subplot(gs[0, 0])
    t = ad["t"]
    ax.plot(t, ad["rho"], color="red", lw=1.5, label="ρ(I + A_t)")
    ax.axhline(1.0, color="k", ls=":", lw=0.8)
    ax.set_ylabel("spectral radius ρ(I + A_t)", color="red")
    ax.set_xlabel(_time_label(run))
    ax2 = ax.twinx()
    ax2.plot(t, ad["action_diff"], color="blue", ls="--", lw=1, label="‖a_t − a_{t−1}‖")
    ax2.set_ylabel("action difference ‖a_t − a_{t−1}‖ (env. units)", color="blue")
    ax.set_title(f"lag-1 autocorrelation: ρ {ad['lag1_rho']:.2f}, ‖Δa‖ {ad['lag1_action_diff']:.2f}", fontsize=9)
    axs = fig.add_subplot(gs[0, 1])
    sc = axs.scatter(ad["action_diff"], ad["rho"], s=6, c=t, cmap="viridis")
    fig.colorbar(sc, ax=axs).set_label("time step t", fontsize=8)
    axs.axhline(1.0, color="k", ls=":", lw=0.8)
    axs.set_xlabel("‖a_t − a_{t−1}‖ (env. units)")
    axs.set_ylabel("ρ(I + A_t)")
    axs.set_title(f"Pearson r = {ad['pearson']:.3f}, Spearman = {ad['spearman']:.3f}", fontsize=9)
    fig.suptitle(_title(model, run, "Spectral radius vs action-difference norm"), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def plot_chatter(model, run: Run, c: dict, path) -> None:
    fig = _figure(9, 6.5)
    axs = fig.subplots(3, 1, sharex=True)
    t = c["t"]
    for i, nm in enumerate(action_names(model)):
        axs[0].plot(t, c["action"][:, i], lw=1, label=nm)
        axs[1].plot(t, c["abs_action_diff"][:, i], lw=1, label=nm)
    axs[0].set_ylabel("action a_t")
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].set_ylabel("|a_t − a_{t−1}|")
    axs[2].plot(t, c["chatter"], color="C3", label=f"share of sign reversals of Δa (window {int(c['window'])}, "
                                                   f"deadband {float(c['deadband']):g} of half-range)")
    if np.isfinite(c["warn"]):
        axs[2].axhline(float(c["warn"]), color="k", ls=":", lw=0.8, label=f"chatter_warn {float(c['warn']):g}")
    axs[2].set_ylim(-0.05, 1.05)
    axs[2].set_ylabel("chatter")
    axs[2].set_xlabel(_time_label(run))
    axs[2].legend(loc="center right", fontsize=8)
    fig.suptitle(_title(model, run, "Command chatter"), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)


def _save_npz(path, d: dict) -> None:
    arrs = {}
    for k, v in d.items():
        a = np.asarray(v)
        if a.dtype == object:
            continue
        arrs[k] = a
    np.savez(path, **arrs)


def _jsonable(v):
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        if np.iscomplexobj(v):
            return {"real": _jsonable(v.real), "imag": _jsonable(v.imag)}
        return [_jsonable(x) for x in v.tolist()] if v.ndim else _jsonable(v.item())
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    return v


def analyze_run(model_path, run, out_dir, figures: Sequence[str] = FIGURES, *, model=None,
                contour_dims: Optional[Sequence[int]] = None, phase_dims: Sequence[int] = (0, 1),
                frames: Optional[Sequence[int]] = None, ranges: Optional[Mapping[int, tuple]] = None,
                grid: int = 41, gif: bool = True, gif_frames: int = 40, period_dim: Optional[int] = None,
                kreiss_every: int = 1,
                include_rho_A: bool = True, chatter_window: int = 40, chatter_deadband: float = 0.1,
                chatter_warn: float = math.nan, **load_kwargs) -> list[str]:
    """Write the figures (PNG), the numbers behind them (NPZ) and ``summary.json`` for one run.

    Parameters
    ----------
    model_path : path
        SALSA model file (or pass ``model=`` a loaded SalsaModel; then model_path may be None).
    run : path or arrays
        See ``load_run`` (e.g. ``out/demo/run.npz``, a ``.mcap`` file, a bag directory).
    out_dir : path
        Created if needed.
    figures : subset of ``FIGURES``
        The figures to make (default all).
    model : SalsaModel, optional
        A loaded model, used instead of ``model_path``.
    contour_dims : sequence of int, optional
        State coordinates of the contour figure (default the first four at most).
    phase_dims : (int, int)
        The two coordinates (x, y) of the phase-plane maps.
    frames : sequence of int, optional
        Steps of the phase-plane frames (default six evenly spaced).
    ranges : mapping of int to (lo, hi), optional
        Sweep range per coordinate; default the data's range, widened (``default_range``).
    grid : int
        Grid points per swept coordinate (the GIF uses max(21, grid // 2)).
    gif : bool
        Also write the phase-plane GIF (``phase_plane.gif``; skipped without pillow).
    gif_frames : int
        Frames of the phase-plane GIF (at most; evenly spaced steps).
    period_dim : int, optional
        State coordinate for period detection (see ``compute_kreiss_floquet``).
    kreiss_every : int
        Kreiss constant every N steps.
    include_rho_A : bool
        Add the rho(A) column to the contour figure.
    chatter_window, chatter_deadband, chatter_warn
        The chatter figure's settings, as the monitor's parameters of the same names.
    load_kwargs
        Passed to ``load_run`` (``obs_topic``, ``action_topic``, ``obs_index``, ``episode``, ``dt``, ...).

    Returns
    -------
    list of str
        The files written, PNGs first.

    """
    from salsa_ros import load_model

    unknown = [f for f in figures if f not in FIGURES]
    if unknown:
        raise AnalyzeError(f"unknown figure(s) {unknown}; choose from {list(FIGURES)}")
    if model is None:
        model = load_model(model_path)
    r = load_run(run, model, **load_kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pngs, data = [], []
    ts = compute_timeseries(model, r)
    summary: dict[str, Any] = {
        "model_id": model.model_id, "env_id": model.metadata.get("env_id"), "run": r.name, "steps": len(r),
        "dt": r.dt, "dt_known": r.dt_known, "dt_source": r.info.get("dt_source"),
        "wall_step_s": r.info.get("wall_step_s"), "rho_max": float(np.max(ts["rho"])),
        "rho_mean": float(np.mean(ts["rho"])), "fraction_rho_gt_1": float(np.mean(ts["rho"] > 1.0)),
        "rho_median": float(np.median(ts["rho"])), "rho_q95": float(np.quantile(ts["rho"], 0.95)),
        "rho_a_median": float(np.median(ts["rho_A"])),
        "fraction_rho_a_gt_rho": float(np.mean(ts["rho_A"] > ts["rho"])),
        "regime_counts": {k: int(np.sum(ts["regime"] == k)) for k in ("stable", "oscillatory", "unstable")},
    }
    if r.at_risk_recorded is not None:
        seen = np.isfinite(r.at_risk_recorded)
        summary["alarm_steps"] = int(np.sum(r.at_risk_recorded[seen] > 0.5))
        summary["alarm_onsets"] = len(_spans(np.nan_to_num(r.at_risk_recorded, nan=0.0) > 0.5))
        summary["steps_with_report"] = int(seen.sum())
    if r.rho_recorded is not None:
        ok = np.isfinite(r.rho_recorded)
        summary["rho_recorded_max_abs_diff"] = (float(np.max(np.abs(r.rho_recorded[ok] - ts["rho"][ok])))
                                                if ok.any() else None)

    def emit(stem, numbers, plot, *args):
        png, npz = out / f"{stem}.png", out / f"{stem}.npz"
        plot(model, r, numbers, png, *args)
        _save_npz(npz, numbers)
        pngs.append(str(png))
        data.append(str(npz))

    if "timeseries" in figures:
        emit("timeseries", ts, plot_timeseries)
    if "contours" in figures:
        c = compute_contours(model, r, contour_dims, ranges, grid)
        emit("contours", c, plot_contours, include_rho_A)
    if "phase_plane" in figures:
        if model.obs_dim < 2:
            summary["phase_plane"] = "skipped: obs_dim < 2"
        else:
            pp = compute_phase_plane(model, r, phase_dims, frames, ranges, grid)
            emit("phase_plane", pp, plot_phase_plane)
            if gif:
                T = len(r)
                gframes = np.unique(np.linspace(0, T - 1, min(T, gif_frames)).round().astype(int))
                gp = compute_phase_plane(model, r, phase_dims, gframes, ranges, max(21, grid // 2))
                gpath = out / "phase_plane.gif"
                if write_phase_gif(model, r, gp, gpath):
                    pngs.append(str(gpath))
    if "kreiss_floquet" in figures:
        kf = compute_kreiss_floquet(model, r, ts["rho"], period_dim, kreiss_every)
        emit("kreiss_floquet", kf, plot_kreiss_floquet)
        summary["kreiss_max"] = (float(np.nanmax(kf["kreiss"])) if np.isfinite(kf["kreiss"]).any() else None)
        summary["period_dim"] = int(kf["period_dim"])
        summary["last_period"] = _jsonable(kf["last_period"])
        summary["n_periods"] = int(kf["multipliers"].shape[0])
        if kf["multipliers"].shape[0]:
            top = np.nanmax(np.abs(kf["multipliers"]), axis=-1)  # largest |multiplier| of each period
            summary["floquet_max_multiplier_median"] = float(np.median(top))
            summary["n_periods_multiplier_gt_1"] = int(np.sum(top > 1.0))
            summary["period_length_median"] = float(np.median(np.diff(kf["period_bounds"], axis=-1)))
            summary["last_floquet_multipliers"] = _jsonable(kf["multipliers"][-1])
            summary["last_floquet_exponents"] = _jsonable(kf["exponents"][-1])
    if "rho_vs_action_diff" in figures:
        ad = compute_action_diff(model, r, ts["rho"])
        emit("rho_vs_action_diff", ad, plot_action_diff)
        summary.update({k: _jsonable(ad[k]) for k in ("pearson", "spearman", "lag1_rho", "lag1_action_diff")})
    if "chatter" in figures:
        ch = compute_chatter(model, r, chatter_window, chatter_deadband, chatter_warn)
        emit("chatter", ch, plot_chatter)
        summary.update({"chatter_max": _jsonable(ch["chatter_max"]),
                        "chatter_fraction_over_warn": ch["fraction_over_warn"],
                        "mean_abs_action_diff": _jsonable(float(np.nanmean(ch["abs_action_diff"])))})
    summary["files"] = [Path(p).name for p in pngs + data]
    sj = out / "summary.json"
    sj.write_text(json.dumps(_jsonable(summary), indent=2, allow_nan=False))
    return pngs + data + [str(sj)]


# --- CLI ------------------------------------------------------------------------------------------
def _parse_ranges(items: Sequence[str]) -> dict[int, tuple]:
    out = {}
    for it in items or []:
        try:
            d, lo, hi = it.split(":")
            out[int(d)] = (float(lo), float(hi))
        except ValueError:
            raise AnalyzeError(f"--range must look like DIM:LO:HI (e.g. 2:-8:8), got {it!r}") from None
    return out


def _ints(text: Optional[str], what: str) -> Optional[list[int]]:
    if text is None:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise AnalyzeError(f"{what} must be comma-separated integers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="salsa-analyze", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Figures: " + ", ".join(FIGURES) + ". See docs/analyze.md.")
    p.add_argument("model", help="SALSA model file (.npz)")
    p.add_argument("run", nargs="?", help="run: .npz (obs, action), .mcap file or rosbag2 (mcap) bag directory")
    p.add_argument("-o", "--out", default="out/analyze", help="output directory (default out/analyze)")
    g = p.add_argument_group("run input")
    g.add_argument("--obs-topic", default="/salsa/observation")
    g.add_argument("--action-topic", default="/salsa/action", help="'' for none")
    g.add_argument("--obs-field", default="data", help="dotted field path of the vector (default data)")
    g.add_argument("--action-field", default="data")
    g.add_argument("--obs-index", default=None, help="components of the observation to use: '0,1,2' or '0:3'")
    g.add_argument("--action-index", default=None)
    g.add_argument("--episode", type=int, default=None, help="analyse only this episode")
    g.add_argument("--dt", type=float, default=None, help="seconds per step (default: from the run)")
    g.add_argument("--rollout", metavar="ENV_ID", nargs="?", const="", default=None,
                   help="instead of RUN, roll the model out in ENV_ID (default: the model's env); saves run.npz")
    g.add_argument("--seed", type=int, default=0, help="rollout reset seed")
    g.add_argument("--steps", type=int, default=None, help="rollout step limit")
    g.add_argument("--env-kwargs", default=None, metavar="K=V,...",
                   help="rollout env parameters, e.g. g=15,m=1.1 (the paper's Case 2 pendulum)")
    g.add_argument("--name", default=None, help="run name in titles (default: the file name)")
    f = p.add_argument_group("figures")
    f.add_argument("--figures", default=",".join(FIGURES), help="comma-separated subset")
    f.add_argument("--dims", default=None, help="state coordinates for the contour maps (default first ≤4)")
    f.add_argument("--phase-dims", default="0,1", help="two coordinates (x,y) of the phase-plane maps")
    f.add_argument("--frames", default=None, help="steps of the phase-plane frames (default 6 evenly spaced)")
    f.add_argument("--range", action="append", default=[], metavar="DIM:LO:HI",
                   help="sweep range of a coordinate (repeatable; default the data's range + 15%%)")
    f.add_argument("--grid", type=int, default=41, help="grid points per swept coordinate")
    f.add_argument("--no-gif", action="store_true", help="skip the phase-plane GIF")
    f.add_argument("--gif-frames", type=int, default=40, help="frames of the phase-plane GIF")
    f.add_argument("--period-dim", type=int, default=None, help="state coordinate for period detection")
    f.add_argument("--kreiss-every", type=int, default=1, help="Kreiss constant every N steps")
    f.add_argument("--no-rho-a", action="store_true", help="omit the ρ(A) column of the contour figure")
    f.add_argument("--chatter-window", type=int, default=40, help="chatter figure: reversal opportunities per window")
    f.add_argument("--chatter-deadband", type=float, default=0.1,
                   help="chatter figure: |Δa| at or below this share of the half-range is no change")
    f.add_argument("--chatter-warn", type=float, default=math.nan, help="chatter figure: the WARN level to mark")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    from salsa_ros import ModelFileError, load_model

    try:
        model = load_model(args.model)
        run = args.run
        if args.rollout is not None:
            if run is not None:
                raise AnalyzeError("give either RUN or --rollout, not both")
            from salsa_ros.tools.evaluate import parse_env_kwargs
            try:
                kw = parse_env_kwargs(args.env_kwargs)
            except ValueError as e:
                raise AnalyzeError(str(e)) from None
            arrays = rollout(model, args.rollout or None, args.seed, args.steps, kw)
            Path(args.out).mkdir(parents=True, exist_ok=True)
            rp = Path(args.out) / "run.npz"
            np.savez(rp, **arrays)
            run = str(rp)
            print(f"rollout: {arrays['env_id']} seed {args.seed}, {len(arrays['obs'])} steps, "
                  f"return {float(arrays['return']):.1f} -> {rp}")
        if run is None:
            raise AnalyzeError("no run given (pass RUN or --rollout)")
        files = analyze_run(None, run, args.out, [x for x in args.figures.split(",") if x], model=model,
                            contour_dims=_ints(args.dims, "--dims"), phase_dims=_ints(args.phase_dims, "--phase-dims"),
                            frames=_ints(args.frames, "--frames"), ranges=_parse_ranges(args.range), grid=args.grid,
                            gif=not args.no_gif, gif_frames=args.gif_frames, period_dim=args.period_dim,
                            kreiss_every=args.kreiss_every,
                            include_rho_A=not args.no_rho_a, chatter_window=args.chatter_window,
                            chatter_deadband=args.chatter_deadband, chatter_warn=args.chatter_warn,
                            obs_topic=args.obs_topic,
                            action_topic=args.action_topic or None, obs_field=args.obs_field,
                            action_field=args.action_field, obs_index=args.obs_index,
                            action_index=args.action_index, episode=args.episode, dt=args.dt, name=args.name)
    except (AnalyzeError, ModelFileError) as e:
        print(f"salsa-analyze: error: {e}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
