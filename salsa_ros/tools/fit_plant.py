# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-fit-plant``: a plant model for the danger forecast, fitted on recordings of nominal operation.

    salsa-fit-plant MODEL RECORDING... --out plant.npz [--degree 3] [--unit-pair 0,1] [--dt 0.05]

Reads the same recordings as ``salsa-calibrate`` and ``salsa-analyze`` (the monitor's
MCAP recordings, rosbag2 bags, or npz arrays with obs/action/episode), takes every
transition (s_t, a_t) -> s_{t+1} within an episode where the executed a_t is known,
and fits s_{t+1} - s_t on the monomials of the standardised (s_t, a_t) up to ``--degree``
(``salsa_ros.runtime.forecast.PolynomialPlant``): by ridge least squares (``--fit ls``, the default)
or instrumental variables (``--fit iv``: the previous step's features instrument this one's, consistent
when the controller turns sensor noise into action). The
one-step residual, measured on held-out episodes (the last ``--holdout`` share of
them), gives the forecast's member noise: by default the process noise alone, the
sensor noise taken out (``fit_polynomial_plant``'s errors-in-variables estimate). The file is arrays only
(read with allow_pickle=False).

The action must be the executed one (the actuator's feedback): a plant fitted on
commands that were not executed as given learns the wrong actuator.

It prints the monitor parameters that use the file.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from salsa_ros.runtime.forecast import SAFE_SET_PRESETS, fit_polynomial_plant, forecast_episodes


def transitions(runs) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(obs, action, next_obs, group, follows) of every within-episode transition with a known action, over Runs.

    ``group`` numbers the episodes (across runs) so hold-outs are whole episodes; ``follows[i]``: row i + 1 is
    the transition right after row i (for the process-noise estimate).
    """
    S, U, S1, G, NX = [], [], [], [], []
    g0 = 0
    for run in runs:
        ep = run.episode if run.episode is not None else np.zeros(len(run), dtype=np.int64)
        same = ep[1:] == ep[:-1]
        known = np.isfinite(run.action[:-1]).all(axis=1)
        keep = same & known
        S.append(run.obs[:-1][keep])
        U.append(run.action[:-1][keep])
        S1.append(run.obs[1:][keep])
        _, inv = np.unique(ep[:-1][keep], return_inverse=True)
        G.append(inv + g0)
        idx = np.flatnonzero(keep)
        NX.append(np.append(idx[1:] == idx[:-1] + 1, False) & np.append(inv[1:] == inv[:-1], False))
        g0 += int(inv.max()) + 1 if inv.size else 0
    cat = lambda xs, w: np.concatenate(xs) if xs else np.zeros((0, w))  # noqa: E731
    n = runs[0].obs.shape[1] if runs else 0
    m = runs[0].action.shape[1] if runs else 0
    return (cat(S, n), cat(U, m), cat(S1, n), (np.concatenate(G) if G else np.zeros(0, np.int64)),
            (np.concatenate(NX) if NX else np.zeros(0, bool)))


def _episode_starts(run) -> np.ndarray:
    """Whether each step of a Run (any object with obs and episode) is its episode's first, (steps,)."""
    ep = run.episode if run.episode is not None else np.zeros(len(run.obs), dtype=np.int64)
    return np.r_[True, ep[1:] != ep[:-1]]


def _by_episode(values: np.ndarray, first: np.ndarray, fill) -> np.ndarray:
    """(episodes, longest) of per-step ``values``, cut where ``first``, each episode padded with ``fill``."""
    parts = np.split(values, np.flatnonzero(first[1:]) + 1) if len(values) else []
    out = np.full((len(parts), max(len(x) for x in parts)), fill, dtype=values.dtype)
    for i, x in enumerate(parts):
        out[i, :len(x)] = x
    return out


def _episode_inside(safe_set, run) -> np.ndarray:
    """(episodes, longest) inside-the-safe-set mask of a Run, episodes padded with False (outside)."""
    return _by_episode(safe_set.inside(run.obs), _episode_starts(run), False)


def episode_exit_probability(forecaster, model, run, chunk: int = 4096) -> np.ndarray:
    """(episodes, longest) forecast exit probability of a Run as the monitor computes it, NaN outside the set.

    ``run``: anything with obs, action (executed) and episode per step (an analyze Run, a sim_offline
    OfflineRun). a_{t-1} is the executed action of the step before (the model's reset action at an episode's
    first step), as the monitor pairs it; episodes padded with NaN (outside).
    """
    first = _episode_starts(run)
    prev = np.where(first[:, None], np.asarray(model.reset_action, dtype=np.float64), np.roll(run.action, 1, axis=0))
    if hasattr(forecaster, "batch_inputs"):  # a forecast with online state (grey-box, held readings): by episode
        return _stateful_exit_probability(forecaster, run.obs, prev, first, chunk)
    inside = forecaster.safe_set.inside(run.obs) & np.isfinite(prev).all(axis=1)
    p = np.full(len(run.obs), np.nan)
    idx = np.flatnonzero(inside)
    with np.errstate(all="ignore"):
        for i in range(0, idx.size, chunk):
            j = idx[i:i + chunk]
            p[j] = forecaster.forecast(run.obs[j], prev[j]).exit_probability
    return _by_episode(p, first, np.nan)


def _stateful_exit_probability(forecaster, obs, prev, first, chunk: int) -> np.ndarray:
    """Return the exit probability (episodes, longest) of a forecaster with batch_inputs, episode by episode."""
    o = np.stack([_by_episode(obs[:, i], first, np.nan) for i in range(obs.shape[1])], axis=-1)
    pv = np.stack([_by_episode(prev[:, i], first, np.nan) for i in range(prev.shape[1])], axis=-1)
    N, T = o.shape[:2]
    out = np.full((N, T), np.nan)
    per = max(1, chunk // max(T, 1))
    with np.errstate(all="ignore"):
        for i in range(0, N, per):
            out[i:i + per] = forecast_episodes(forecaster, o[i:i + per], pv[i:i + per])
    return out


def _pairs(items: Sequence[str]) -> list[tuple[int, int]]:
    out = []
    for it in items:
        try:
            c, s = (int(x) for x in it.split(","))
        except ValueError:
            raise ValueError(f"--unit-pair takes 'COS_INDEX,SIN_INDEX', got {it!r}") from None
        out.append((c, s))
    return out


def _action_topic(recording, asked: Optional[str]) -> str:
    """Pick the executed action's topic in a recording (see --action-topic)."""
    if asked is not None:
        return asked
    from salsa_ros.runtime.recordings import EXECUTED_ACTION_TOPIC, RecordingError, list_topics
    if str(recording).endswith(".npz"):
        return EXECUTED_ACTION_TOPIC  # arrays: no topics
    try:
        return EXECUTED_ACTION_TOPIC if EXECUTED_ACTION_TOPIC in list_topics(recording) else "/salsa/action"
    except (RecordingError, OSError):
        return EXECUTED_ACTION_TOPIC  # load_run reports what is wrong with the file


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="salsa-fit-plant", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="The forecast and its parameters: docs/danger.md.")
    p.add_argument("model", help="the SALSA model file the plant will be used with (its dimensions and reset action)")
    p.add_argument("recordings", nargs="+", help="nominal recordings: .mcap, rosbag2 directory or .npz")
    p.add_argument("--out", required=True, help="plant model file to write (.npz)")
    p.add_argument("--degree", type=int, default=3, help="monomial degree of the regression (1..4; default 3)")
    p.add_argument("--ridge", type=float, default=None,
                   help="ridge penalty on the standardised features (default 1e-3 for --fit iv, 1e-4 for ls)")
    p.add_argument("--fit", choices=("ls", "iv"), default="ls",
                   help="ls (default): ridge least squares; iv: instrumental variables, the previous step's "
                        "features instrumenting this one's, consistent when the controller turns sensor noise "
                        "into action (models/plants/pendulum_h3_iv.npz; it needs more data: on 10 episodes its "
                        "held-out residual is 1.7x the least-squares one, on 200 the same)")
    p.add_argument("--unit-pair", action="append", default=[], metavar="C,S",
                   help="observation components that are cos/sin of an angle (kept on the unit circle; repeatable)")
    p.add_argument("--holdout", type=float, default=0.2,
                   help="share of episodes held out to measure the residual noise (default 0.2)")
    p.add_argument("--noise", choices=("process", "residual"), default="process",
                   help="member noise: the process noise with the sensor noise taken out (errors in variables; "
                        "default) or the whole one-step residual")
    p.add_argument("--dt", type=float, default=None, help="seconds per step (default: from the recordings)")
    p.add_argument("--obs-topic", default="/salsa/observation")
    p.add_argument("--action-topic", default=None,
                   help="topic of the executed action (on a robot the actuator feedback); default "
                        "/salsa/executed_action where a recording has it (the sim publishes it, the shipped monitor "
                        "records it), else /salsa/action (what the sim's own record_path stores: executed)")
    p.add_argument("--safe-set", default=None,
                   help="safe set (a preset: " + ", ".join(SAFE_SET_PRESETS) + ", or constraints; docs/danger.md): "
                        "printed in the parameter lines, and the danger detector's arm rule is calibrated for it")
    p.add_argument("--arm", choices=("held", "inside"), default="held",
                   help="the danger detector's arm rule calibrated with --safe-set: held (default): armed once the "
                        "forecast (this plant, the model, --horizon, --members) has said p = 0 for one step more "
                        "than any nominal stay inside the set that was left again; inside: after one step more "
                        "inside the set than the longest such stay")
    p.add_argument("--horizon", type=int, default=None,
                   help="forecast horizon for --arm held, steps (default: 1.25 s worth; use the monitor's "
                        "forecast_horizon)")
    p.add_argument("--members", type=int, default=8,
                   help="forecast members for --arm held (the monitor's forecast_members; default 8)")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from salsa_ros import ModelFileError, load_model
    from salsa_ros.tools.analyze import AnalyzeError, load_run
    try:
        model = load_model(args.model)
        runs = [load_run(r, model, obs_topic=args.obs_topic, action_topic=_action_topic(r, args.action_topic),
                         dt=args.dt) for r in args.recordings]
        dts = sorted({round(r.dt, 9) for r in runs if r.dt_known})
        if args.dt is None and not dts:
            raise ValueError("the recordings do not say their step (dt); pass --dt SECONDS")
        if len(dts) > 1:
            raise ValueError(f"the recordings have different steps {dts}; fit one plant per rate")
        dt = float(args.dt) if args.dt is not None else dts[0]
        S, U, S1, G, follows = transitions(runs)
        if not len(S):
            raise ValueError("the recordings hold no transition with a known executed action "
                             f"(is {args.action_topic or 'the executed action'} recorded?)")
        if not 0.0 <= args.holdout < 1.0:
            raise ValueError(f"--holdout must be in [0, 1), got {args.holdout}")
        ridge = args.ridge if args.ridge is not None else (1e-3 if args.fit == "iv" else 1e-4)
        n_groups = int(G.max()) + 1
        n_hold = int(round(args.holdout * n_groups)) if n_groups > 1 else 0
        hold = G >= n_groups - n_hold if n_hold else None
        info = {"model_id": model.model_id, "recordings": [str(r) for r in args.recordings],
                "episodes": n_groups, "holdout_episodes": n_hold, "degree": args.degree, "ridge": ridge,
                "command": "salsa-fit-plant " + " ".join(sys.argv[1:] if argv is None else argv)}
        ss = None
        if args.safe_set:  # the danger detector's arm rule, from the same nominal recordings
            from salsa_ros.runtime.detectors import arm_steps_from_nominal
            from salsa_ros.runtime.forecast import parse_safe_set
            ss = parse_safe_set(args.safe_set).check_dim(model.obs_dim)
            info["safe_set"] = ss.text()
            if args.arm == "inside":
                info["arm_rule"] = "inside"
                info["arm_steps"] = max(arm_steps_from_nominal(_episode_inside(ss, r)) for r in runs)
        plant = fit_polynomial_plant(S, U, S1, dt, args.degree, ridge, _pairs(args.unit_pair), hold, info,
                                     follows=follows, fit=args.fit, process_noise=args.noise == "process")
        if ss is not None and args.arm == "held":  # needs the fitted plant: the forecast it will give
            from salsa_ros.runtime.detectors import held_arm_steps_from_nominal
            from salsa_ros.runtime.forecast import Forecaster
            horizon = args.horizon if args.horizon is not None else max(1, int(round(1.25 / dt)))
            fc = Forecaster(model.fast, plant, ss, horizon, args.members)
            plant.info.update(arm_rule="held", arm_horizon=horizon, arm_members=args.members, arm_steps=max(
                held_arm_steps_from_nominal(episode_exit_probability(fc, model, r)) for r in runs))
        out = plant.save(args.out)
    except (AnalyzeError, ModelFileError, ValueError, OSError) as e:
        print(f"salsa-fit-plant: error: {e}", file=sys.stderr)
        return 2
    rms = ", ".join(f"{v:.3g}" for v in plant.info["residual_rms"])
    where = f"{n_hold} held-out episodes" if n_hold else "the fitted transitions"
    print(f"fitted {len(S)} transitions of {n_groups} episodes, degree {plant.degree}: residual rms per "
          f"component on {where}: {rms}; member noise ({plant.info['noise'].split(' ')[0]}) "
          + ", ".join(f"{v:.3g}" for v in plant.noise_std))
    if plant.info.get("arm_rule") == "held":
        print(f"danger detector: armed once the forecast (H {plant.info['arm_horizon']}, K "
              f"{plant.info['arm_members']}) has said p = 0 for {plant.info['arm_steps']} consecutive steps inside "
              f"the safe set (1 + the longest such run in a nominal stay that was left again)")
    elif "arm_steps" in plant.info:
        print(f"danger detector: armed after {plant.info['arm_steps']} consecutive steps inside the safe set "
              f"(1 + the longest stay inside that nominal operation left again)")
    print(f"wrote {out}; monitor parameters:")
    print(f"    forecast_plant: {Path(out)}")
    print(f"    forecast_safe_set: \"{args.safe_set or '<preset or constraints, docs/danger.md>'}\"")
    print(f"    forecast_horizon: {max(1, int(round(1.25 / dt)))}   # steps ({dt:g} s each)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
