# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""`make demo`: the shipped alarm on a harmful and a harmless disturbance side by side, through the three nodes.

Starts the sim, the SALSA controller and the monitor as processes (DDS on loopback, own ROS_DOMAIN_ID) with
config/pendulum.yaml as shipped (its detector, the danger forecast or the command/execution mismatch), sensor
noise 0.01 on every observation component, and runs three episodes:

* episode 0, nominal: swing-up and balancing, every alarm a false alarm;
* episode 1, harmful: the pendulum's mass 1 -> 3.0 at step 100 (5 s), more than the torque limit holds up;
* episode 2, harmless: the mass 1 -> 1.6 at step 100, which the controller absorbs.

The changes are set on the running sim through its parameter service (``fault_param_changes``, as
``ros2 param set /sim fault_param_changes "m=3.0@100"`` would) while the episode before runs. In lockstep
(the default) the sim waits for the monitor's report on every step as well as the action
(``pace_on_report``), so every observation is evaluated however slow the machine; the monitor's own
diagnostics say so at the end. Then it writes

* ``<out>/demo_side_by_side.png``: per episode the pole angle against the safe set |theta| < 1 rad, the
  forecast's exit probability against its alarm level, the alarm shaded, the change and the fall marked;
* ``<out>/run.npz``: the recorded time series (observations, actions, reports, episode events);
* with figures on, salsa-analyze's figures of the harmful episode from the monitor's own MCAP recording;

and prints, per episode, the alarms and what they were (false alarm, warning with its lead before the
fall, alarm on a harmless change), beside the shipped alarm's measured rates: false alarms per hour of all
nominal operation, alarms on harmless changes and leads (bench/results/live_harm.json and
harm_benchmark.json; BENCHMARKS.md). ``--timeout`` bounds the whole run.

    .venv/bin/python -m salsa_ros.ros.demo [--mode lockstep|realtime] [--harmful m=3.0@100] [--harmless m=1.6@100]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from salsa_ros.runtime.report_schema import SCALAR_COLUMNS, scalar_row

REPO = Path(__file__).resolve().parents[2]
REP = ("t", *SCALAR_COLUMNS)  # the columns of the recorded report rows
C = {name: i for i, name in enumerate(REP)}
PARAMS = REPO / "config" / "pendulum.yaml"
RESULTS = REPO / "bench" / "results"
DT = 0.05
"""Pendulum's seconds per step."""
SAFE_ANGLE = 1.0
"""The safe set of config/pendulum.yaml (forecast_safe_set: pendulum): |theta| < 1 rad; beyond it is a fall."""


def shipped_model(params: Path = PARAMS) -> Path:
    """Return the model file the parameter file's monitor watches (the demo's default ``--model``)."""
    from salsa_ros.ros.nodes import node_params
    return REPO / node_params(params, "monitor")["model_file"]


def alarm_levels(params: Path = PARAMS) -> tuple[float, float]:
    """Return (p, residual) at which the shipped danger_residual flag rises.

    Its p_threshold and r_threshold (the calibration file's, else 0.5 and 1e-6) times the parameter file's
    raise_threshold.
    """
    import yaml

    from salsa_ros.ros.nodes import node_params
    mon = node_params(params, "monitor")
    t = float(mon.get("raise_threshold", 1.0))
    cal = {}
    if mon.get("calibration_file"):
        doc = yaml.safe_load((REPO / mon["calibration_file"]).read_text()) or {}
        cal = (doc.get("detectors") or {}).get(mon.get("detector", ""), {}) or {}
    return float(cal.get("p_threshold", 0.5)) * t, float(cal.get("r_threshold", 1e-6)) * t


class Recorder:
    """Collects what the nodes publish (in this process's rclpy node)."""

    def __init__(self, node):
        from salsa_msgs.msg import Action, EpisodeEvent, Observation, StabilityReport
        from std_msgs.msg import Float64

        from salsa_ros.runtime.monitor_core import parse_tag
        self.node, self.parse_tag = node, parse_tag
        self.t0 = time.monotonic()
        self.obs, self.act, self.rep, self.events, self.rewards = [], [], [], [], []
        q = 1000
        # the shipped nodes talk stamped messages here (message_type: stamped)
        node.create_subscription(Observation, "/salsa/observation", self._on_obs, q)
        node.create_subscription(Action, "/salsa/action", self._on_act, q)
        node.create_subscription(StabilityReport, "/salsa/report", self._on_rep, q)
        node.create_subscription(EpisodeEvent, "/salsa/episode", self._on_event, q)
        node.create_subscription(Float64, "/salsa/reward", lambda m: self.rewards.append((self._t(), m.data)), q)

    def _t(self) -> float:
        return time.monotonic() - self.t0

    def _tag(self, msg):
        return int(msg.episode), int(msg.step)

    def _on_obs(self, m):
        self.obs.append((self._t(), *self._tag(m), *m.data))

    def _on_act(self, m):
        self.act.append((self._t(), *self._tag(m), *m.data))

    def _on_rep(self, m):
        self.rep.append((self._t(), *scalar_row(m)))  # columns: "t" + the schema's SCALAR_COLUMNS

    def _on_event(self, m):
        self.events.append((self._t(), m.event, m.episode, m.step, m.episode_return, m.seed))

    def arrays(self) -> dict:
        def arr(rows, width):
            return np.array(rows, dtype=np.float64).reshape(-1, width) if rows else np.zeros((0, width))
        n_obs = len(self.obs[0]) if self.obs else 6
        n_act = len(self.act[0]) if self.act else 4
        return {"obs": arr(self.obs, n_obs), "obs_columns": np.array(["t", "episode", "step"] +
                                                                     [f"s{i}" for i in range(n_obs - 3)]),
                "act": arr(self.act, n_act), "act_columns": np.array(["t", "episode", "step"] +
                                                                     [f"a{i}" for i in range(n_act - 3)]),
                "report": arr(self.rep, len(REP)),
                "report_columns": np.array(REP),
                "events": arr(self.events, 6),
                "event_columns": np.array(["t", "event", "episode", "step", "episode_return", "seed"]),
                "reward": arr(self.rewards, 2)}


def parse_change(text: str) -> tuple[float, int]:
    """'m=3.0@100' -> (3.0, 100): the demo's disturbances are mass changes (fault_param_changes syntax)."""
    from salsa_ros.tools.faults import parse_param_changes
    items = parse_param_changes(text)
    if len(items) != 1 or list(items[0][1]) != ["m"]:
        raise ValueError(f"a demo disturbance is one mass change, 'm=VALUE@STEP', got {text!r}")
    return items[0][1]["m"], items[0][0]


def episode_table(data: dict, n_episodes: int, steps: int = 200) -> dict:
    """Per-step arrays (n_episodes, steps) from the recorded rows: theta, at_risk, p, residual (NaN: not seen)."""
    out = {k: np.full((n_episodes, steps), np.nan) for k in ("theta", "at_risk", "p", "residual")}
    for r in data["obs"]:
        e, t = int(r[1]), int(r[2])
        if 0 <= e < n_episodes and 0 <= t < steps:
            out["theta"][e, t] = np.arctan2(r[4], r[3])
    for r in data["report"]:
        e, t = int(r[C["episode"]]), int(r[C["step"]])
        if 0 <= e < n_episodes and 0 <= t < steps:
            out["at_risk"][e, t] = r[C["at_risk"]]
            out["p"][e, t] = r[C["forecast_exit_probability"]]
            out["residual"][e, t] = r[C["action_residual_norm"]]
    return out


def raises(at_risk: np.ndarray) -> np.ndarray:
    """Return the steps where the monitor's flag rose (it carries its own raise/clear hysteresis): (T,) -> indices."""
    f = np.nan_to_num(np.asarray(at_risk, float)) > 0.5
    return np.flatnonzero(f & ~np.concatenate([[False], f[:-1]]))


def summarise(tab: dict, plan: list[tuple[str, float, int]]) -> tuple[list[str], dict]:
    """Say what the demo's episodes showed, one line per alarm and per episode, and the numbers behind them.

    ``plan[k]`` = (kind, mass, change step) of episode k, kind 'nominal' | 'harmful' | 'harmless'. Every step
    before a change is nominal operation (swing-up included): a raise there is a false alarm. A fall is the
    first step at or after the change with |theta| > 1 rad (outside the safe set); a raise in [change, fall)
    is a warning, its lead the fall's step minus its step; a raise after a harmless change that did not
    fall is an alarm on a harmless change. The channel of a raise: the forecast (p above its level,
    ``alarm_levels``) or the mismatch.
    """
    lines, nominal_steps, false_alarms, res = [], 0, 0, {"episodes": []}
    p_level, r_level = alarm_levels()
    for k, (kind, mass, at) in enumerate(plan):
        th, flag = tab["theta"][k], tab["at_risk"][k]
        change = len(th) if kind == "nominal" else at
        up = raises(flag)
        nominal_steps += int(np.isfinite(flag[:change]).sum())
        fa = [int(t) for t in up if t < change]
        false_alarms += len(fa)
        for t in fa:
            lines.append(f"demo: FALSE ALARM in episode {k} ({kind}) at step {t} (t = {t * DT:.2f} s, |theta| "
                         f"{abs(th[t]):.2f} rad), before any change")
        ep = {"episode": k, "kind": kind, "false_alarms": fa, "fell_at": None, "warned_at": None, "lead_s": None,
              "channel": None, "alarmed_after_change": None}
        if kind != "nominal":
            after = np.abs(th[change:]) > SAFE_ANGLE
            fall = change + int(np.argmax(after)) if after.any() else None
            ep["fell_at"] = fall
            warn = [int(t) for t in up if t >= change and (fall is None or t < fall)]
            ep["alarmed_after_change"] = bool(warn)
            what = f"mass 1 -> {mass:g} at step {change} (t = {change * DT:.1f} s)"
            if fall is not None:
                if warn:
                    t = warn[0]
                    ch = "forecast" if tab["p"][k, t] > p_level else (
                        "mismatch" if tab["residual"][k, t] > r_level else "?")
                    ep.update(warned_at=t, lead_s=(fall - t) * DT, channel=ch)
                    lines.append(f"demo: episode {k} ({kind}, {what}): fell at step {fall} (|theta| > "
                                 f"{SAFE_ANGLE:g} rad); ALARM at step {t}, {(fall - t) * DT:.2f} s before the fall "
                                 f"({ch} channel, p = {tab['p'][k, t]:.2f})")
                else:
                    lines.append(f"demo: episode {k} ({kind}, {what}): fell at step {fall}, NO warning before it")
            elif warn:
                lines.append(f"demo: episode {k} ({kind}, {what}): did not fall; ALARM on a harmless change at "
                             f"step {warn[0]}")
            else:
                lines.append(f"demo: episode {k} ({kind}, {what}): did not fall; no alarm after the change")
        else:
            lines.append(f"demo: episode {k} (nominal, swing-up included): {len(fa)} alarm(s) in "
                         f"{np.isfinite(flag).sum() * DT:.1f} s")
        res["episodes"].append(ep)
    res.update(nominal_s=nominal_steps * DT, false_alarms=false_alarms)
    lines.append(f"demo: {false_alarms} false alarm(s) in {nominal_steps * DT:.1f} s of nominal operation "
                 f"(every step before a change, swing-ups included)")
    return lines, res


def monitor_params_digest(params: Path = PARAMS) -> str:
    """Return a digest of the monitor's parameters in a parameter file: which shipped alarm a measured figure is of."""
    from salsa_ros.runtime.params_file import monitor_params_digest as digest
    return digest(params)


def shipped_rates(results: Path = RESULTS, params: Path = PARAMS) -> list[str]:
    """Return the shipped alarm's measured rates, from the committed benchmark results, as lines to print."""
    lines = []
    try:
        live = json.loads((results / "live_harm.json").read_text())
    except (OSError, ValueError):
        live = None
    if live:
        stale = "" if live.get("monitor_params_digest") == monitor_params_digest(params) else (
            " [measured with other monitor parameters than config/pendulum.yaml has now: "
            "rerun bench/bench_live_harm.py]")
        for r in live["runs"]:
            if r["label"] == "nominal":
                lo, hi = r["per_hour_ci"]
                lines.append(f"  live, through the nodes: {r['onsets']} false alarm(s) in {r['hours']:.2f} h of "
                             f"nominal operation, all phases ({r['episodes']} episodes, "
                             f"{100 * (r.get('evaluated_share') or 0):.1f}% of steps evaluated): "
                             f"{r['per_hour']:.2f}/h, 95% interval [{lo:.2f}, {hi:.2f}]{stale}")
            elif r.get("fault", "").startswith("m="):
                what = r["fault"].split("@")[0].replace("m=", "mass 1 -> ")
                if r.get("fell"):
                    lines.append(f"  live, {what}: {r['fell']} of {r['upright_at_change']} fell; recall "
                                 f"{r['recall']:.2f}, median lead {r['lead_median_s']:.2f} s; "
                                 f"{100 * (r['no_fall_alarmed_after_change'] or 0):.0f}% of the "
                                 f"{r.get('no_fall_episodes', '?')} that held alarmed")
                else:
                    lines.append(f"  live, {what}: none of {r['upright_at_change']} fell; "
                                 f"{100 * (r['no_fall_alarmed_after_change'] or 0):.0f}% alarmed after the change")
    try:
        hb = json.loads((results / "harm_benchmark.json").read_text())
        fam = hb["results"]
        # the parameter file's own alarm where the run scored it (--params), else the benchmark's nearest kind
        key = "shipped/fixed" if "shipped/fixed" in fam["nominal"]["detectors"] else "danger@0.5|residual/fixed"
        nm = fam["nominal"]["detectors"][key]
        harm = [f"{f} {fam[f]['detectors'][key]['recall']:.2f}/{fam[f]['detectors'][key]['lead_median_s']:.2f} s"
                for f in fam if f != "nominal" and hb["families"][f]["expected"] == "harmful"]
        harmless = [f"{f} {100 * fam[f]['detectors'][key]['no_fall_alarmed']:.0f}%"
                    for f in fam if f != "nominal" and hb["families"][f]["expected"] == "harmless"]
        other = "" if Path(hb["config"]["model"]).name == shipped_model(params).name else (
            f" [measured on {Path(hb['config']['model']).name}, not config/pendulum.yaml's model: rerun "
            "salsa-benchmark harm]")
        if key == "shipped/fixed" and not other and \
                hb.get("shipped", {}).get("monitor_params_digest") != monitor_params_digest(params):
            other = " [measured with other monitor parameters than config/pendulum.yaml has now: rerun " \
                    "salsa-benchmark harm --params]"
        lines.append(f"  offline harm-aware benchmark ({key}): nominal {nm['onsets']} in {nm['hours']:.2f} h "
                     f"[{nm['per_hour_ci'][0]:.1f}, {nm['per_hour_ci'][1]:.1f}]/h; recall/median lead "
                     + ", ".join(harm) + "; harmless changes alarmed " + ", ".join(harmless) + other)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return (["demo: the shipped alarm as measured (BENCHMARKS.md, 'Harm-aware benchmark'):"] + lines) if lines else []


def plot(tab: dict, plan: list[tuple[str, float, int]], res: dict, path: Path) -> None:
    """Draw one column per episode: theta against the safe set, the exit probability against its level."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(plan)
    p_level = alarm_levels()[0]
    fig, ax = plt.subplots(2, n, figsize=(4.6 * n, 5.6), sharex=True, sharey="row", squeeze=False)
    t = np.arange(tab["theta"].shape[1]) * DT
    for k, (kind, mass, at) in enumerate(plan):
        ep = res["episodes"][k]
        a0, a1 = ax[0, k], ax[1, k]
        a0.plot(t, tab["theta"][k], lw=1.0, color="tab:blue", label="theta (0 = upright)")
        a0.axhspan(-SAFE_ANGLE, SAFE_ANGLE, color="tab:green", alpha=0.08, label="safe set |theta| < 1")
        a1.plot(t, tab["p"][k], lw=1.0, color="tab:purple", label="forecast exit probability")
        a1.axhline(p_level, color="k", ls="--", lw=0.8, label=f"alarm level {p_level:g}")
        flag = np.nan_to_num(tab["at_risk"][k]) > 0.5
        for a in (a0, a1):
            if flag.any():
                a.fill_between(t, 0, 1, where=flag, transform=a.get_xaxis_transform(), color="red", alpha=0.25,
                               step="post", label="alarm (at_risk)")
            if kind != "nominal":
                a.axvline(at * DT, color="orange", lw=1.5, label=f"mass 1 -> {mass:g}")
            if ep["fell_at"] is not None:
                a.axvline(ep["fell_at"] * DT, color="k", lw=1.0, ls=":", label="fall (|theta| > 1)")
        if kind == "nominal":
            title = f"nominal: {len(ep['false_alarms'])} false alarm(s)"
        elif ep["fell_at"] is not None:
            title = (f"harmful, m 1 -> {mass:g}: fell, alarm {ep['lead_s']:.2f} s before" if ep["lead_s"] is not None
                     else f"harmful, m 1 -> {mass:g}: fell, no warning")
        else:
            title = f"{kind}, m 1 -> {mass:g}: held, " + ("ALARM" if ep["alarmed_after_change"] else "no alarm")
        a0.set_title(f"episode {k}, {title}", fontsize=10)
        a1.set_xlabel("time in episode, s")
        a1.set_ylim(-0.05, 1.05)
    ax[0, 0].set_ylabel("theta, rad")
    ax[1, 0].set_ylabel("P(leave the safe set within 1.25 s)")
    for a in ax.ravel():
        a.legend(loc="upper left", fontsize=7)
    fig.suptitle("salsa_ros demo: the shipped alarm (config/pendulum.yaml) live on a harmful and a harmless change")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _set_sim_param(node, ex, client, name: str, value: str, timeout: float = 10.0) -> bool:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    if not client.wait_for_service(timeout_sec=timeout):
        return False
    fut = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    return fut.done() and all(r.successful for r in fut.result().results)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=None,
                    help="model file for the controller and the monitor (default: config/pendulum.yaml's)")
    ap.add_argument("--mode", choices=["realtime", "lockstep"], default="lockstep",
                    help="lockstep: the sim waits for the action and the monitor's report on each step; realtime: "
                         "20 Hz, zero-order hold")
    ap.add_argument("--harmful", default="m=3.0@100", help="episode 1's change (fault_param_changes syntax)")
    ap.add_argument("--harmless", default="m=1.6@100", help="episode 2's change")
    ap.add_argument("--obs-noise", type=float, default=0.01, help="sensor noise on every observation component")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("SALSA_DEMO_DOMAIN_ID", 19)))
    ap.add_argument("--out", type=Path, default=REPO / "out" / "demo")
    ap.add_argument("--timeout", type=float, default=150.0, help="give up after this many seconds")
    ap.add_argument("--no-figures", action="store_true", help="skip the salsa-analyze figures at the end")
    a = ap.parse_args(argv)
    a.model = a.model or shipped_model()
    if not a.model.exists():
        print(f"demo: model file {a.model} not found (pass --model PATH to a salsa_ros model file for Pendulum)",
              file=sys.stderr)
        return 2
    try:
        plan = [("nominal", 1.0, 200), ("harmful", *parse_change(a.harmful)), ("harmless", *parse_change(a.harmless))]
    except ValueError as e:
        print(f"demo: {e}", file=sys.stderr)
        return 2
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(a.domain),
               OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    a.out.mkdir(parents=True, exist_ok=True)
    logs = {n: open(a.out / f"{n}.log", "w") for n in ("monitor", "controller", "sim")}

    def start(module, *ros_args):
        return subprocess.Popen([sys.executable, "-m", f"salsa_ros.ros.nodes.{module}", "--ros-args",
                                 "--params-file", str(PARAMS), *ros_args], env=env, cwd=REPO,
                                stdout=logs[module.split("_")[0]], stderr=subprocess.STDOUT,
                                start_new_session=True)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    deadline = time.monotonic() + a.timeout
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=a.domain)
    node = rclpy.create_node("salsa_demo", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rec = Recorder(node)
    diag = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 10)
    sim_params = node.create_client(SetParameters, "/sim/set_parameters")
    procs = {}
    tty = sys.stdout.isatty()
    code = 0
    try:
        model = ["-p", f"model_file:={a.model.resolve()}"]
        bag = a.out / "monitor_bag"  # the monitor's own MCAP recording, analysed at the end
        stamped = ["-p", "observation_type:=salsa_msgs/msg/Observation", "-p", "action_type:=salsa_msgs/msg/Action"]
        procs["monitor"] = start("monitor_node", *model, *stamped, "-p", f"record_path:={bag.resolve()}")
        procs["controller"] = start("controller_node", *model, "-p", "message_type:=stamped")
        print(f"demo: starting monitor and controller on {a.model.name} (ROS_DOMAIN_ID {a.domain}, loopback) ...",
              flush=True)
        # the sim starts once controller and monitor listen, so no step goes unanswered
        while node.count_subscribers("/salsa/observation") < 3 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
            for n, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{n} exited with {p.returncode}; see {a.out / (n + '.log')}")
        pace = ["-p", "pace_on_report:=salsa/report", "-p", "report_timeout:=10.0"] if a.mode == "lockstep" else []
        procs["sim"] = start("sim_node", "-p", "message_type:=stamped", "-p", f"mode:={a.mode}",
                             "-p", "wait_for_subscribers:=3", *pace,
                             "-p", f"max_episodes:={len(plan)}", "-p", f"seed:={a.seed}",
                             "-p", f"fault_obs_noise_std:={a.obs_noise}")
        print(f"demo: {len(plan)} episodes in {a.mode} mode, sensor noise {a.obs_noise:g}: 0 nominal, "
              f"1 harmful ({a.harmful}), 2 harmless ({a.harmless})", flush=True)
        last, n_events, armed = 0.0, 0, 0
        while procs["sim"].poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            ep, step = (int(rec.obs[-1][1]), int(rec.obs[-1][2])) if rec.obs else (-1, -1)
            # set episode k's change on the running sim while episode k - 1 runs past its own change step
            if armed + 1 < len(plan) and (ep > armed or (ep == armed and step >= 150)):
                kind, mass, at = plan[armed + 1]
                ok = _set_sim_param(node, ex, sim_params, "fault_param_changes", f"m={mass:g}@{at}")
                if not ok:
                    raise RuntimeError(f"could not set the sim's fault_param_changes for episode {armed + 1}")
                armed += 1
            now = time.monotonic()
            if now - last > (0.2 if tty else 2.0):
                last = now
                line = status_line(rec, plan)
                print(("\r" + line.ljust(110)) if tty else line, end="" if tty else "\n", flush=True)
            while n_events < len(rec.events):
                t, kind, e, s, ret, _ = rec.events[n_events]
                n_events += 1
                if kind != 0:
                    print(("\n" if tty else "") + f"demo: episode {e} ended after {s} steps, return {ret:.1f}")
        if procs["sim"].poll() is None:
            print("\ndemo: timeout; stopping", file=sys.stderr)
            code = 1
        elif procs["sim"].returncode != 0:
            print(f"\ndemo: sim exited with {procs['sim'].returncode}; see {a.out / 'sim.log'}", file=sys.stderr)
            code = 1
        want = len({(o[1], o[2]) for o in rec.obs})
        stop = time.monotonic() + 20.0
        while (len(rec.rep) < want or not diag) and time.monotonic() < stop:
            ex.spin_once(timeout_sec=0.05)
        n_diag = len(diag)
        stop = time.monotonic() + 3.0
        while len(diag) == n_diag and time.monotonic() < stop:  # a diagnostics tick after the last report
            ex.spin_once(timeout_sec=0.05)
    except RuntimeError as e:
        print(f"\ndemo: {e}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        code = 130
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for n, p in procs.items():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for f in logs.values():
            f.close()
    data = rec.arrays()
    meta = dict(model=str(a.model), mode=a.mode, seed=a.seed, obs_noise=a.obs_noise, harmful=a.harmful,
                harmless=a.harmless)
    np.savez(a.out / "run.npz", **data, meta=np.array(repr(meta)))
    tab = episode_table(data, len(plan))
    lines, res = summarise(tab, plan)
    if diag:
        vals = {kv.key: kv.value for kv in diag[-1].status[0].values}
        acc, total = int(vals.get("observations_accepted", 0)), len(plan) * 200
        print(f"demo: the monitor evaluated {acc} of the {total} observations ({100 * acc / total:.1f}%; "
              f"observations_missed {vals.get('observations_missed')}, mean compute "
              f"{float(vals.get('compute_time_us_mean', 'nan')) / 1000:.2f} ms per step)")
    for line in lines:
        print(line)
    for line in shipped_rates():
        print(line)
    plot(tab, plan, res, a.out / "demo_side_by_side.png")
    print(f"demo: wrote {a.out / 'demo_side_by_side.png'} and {a.out / 'run.npz'}")
    if code == 0 and not a.no_figures:
        code = write_figures(a)
    return code


def status_line(rec: Recorder, plan) -> str:
    if not rec.rep:
        return "waiting for the first report ..."
    last = dict(zip(REP, rec.rep[-1]))
    ep, step = int(last["episode"]), int(last["step"])
    kind, mass, at = plan[ep] if 0 <= ep < len(plan) else ("?", 1.0, 10**9)
    what = f"  mass {mass:g} ({kind})" if kind != "nominal" and step >= at else ""
    flag = "ALARM" if last["at_risk"] > 0.5 else "ok   "
    return (f"t {last['t']:6.1f}s  episode {ep} step {step:3d}  P(exit) {last['forecast_exit_probability']:.2f}  "
            f"risk {flag}{what}")


def write_figures(a) -> int:
    """salsa-analyze on the monitor's MCAP recording of the harmful episode (1)."""
    from salsa_ros.tools.analyze import AnalyzeError, analyze_run
    t0 = time.monotonic()
    print(f"demo: salsa-analyze on {a.out / 'monitor_bag'} (episode 1) ...", flush=True)
    try:
        files = analyze_run(a.model, a.out / "monitor_bag", a.out / "figures", episode=1,
                            dt=0.05, gif=False, kreiss_every=4)
    except (AnalyzeError, ValueError, OSError) as e:
        print(f"demo: salsa-analyze failed: {e}", file=sys.stderr)
        return 1
    pngs = [f for f in files if f.endswith(".png")]
    print(f"demo: wrote {len(pngs)} figures in {time.monotonic() - t0:.0f} s:")
    for f in pngs:
        print(f"  {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
