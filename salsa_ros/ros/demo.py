# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""`make demo`: sim + controller + monitor on the shipped Pendulum model, live in the terminal.

Starts the three nodes as processes (DDS on loopback, own ROS_DOMAIN_ID),
shows rho(I + A_t), max |Im lambda| and the risk flag while a few episodes run
with a control-loss fault (zero action for some steps after the swing-up) in one
of them, then writes

* ``<out>/run.npz``: the recorded time series (observations, actions, reports,
  episode events, with receive times and step tags) for later analysis;
* ``<out>/demo_timeseries.png``: action, state, rho(I + A_t) with the rho = 1 line,
  and max |Im lambda| against time, the fault interval shaded;

and exits by itself (``--timeout`` bounds the whole run).

    .venv/bin/python -m salsa_ros.ros.demo [--mode realtime|lockstep] [--episodes 3] [--model PATH]
"""
from __future__ import annotations

import argparse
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
SHIPPED = Path(__file__).resolve().parents[1] / "models" / "pendulum_h3.npz"
PARAMS = REPO / "config" / "pendulum.yaml"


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


def status_line(rec: Recorder, fault_ep: int, fault: tuple[int, int]) -> str:
    if not rec.rep:
        return "waiting for the first report ..."
    last = dict(zip(REP, rec.rep[-1]))
    t, rho, im, level = last["t"], last["spectral_radius"], last["max_imag"], last["risk_level"]
    ep, step = (int(rec.obs[-1][1]), int(rec.obs[-1][2])) if rec.obs else (-1, -1)
    f = " FAULT: zero action" if ep == fault_ep and fault[0] <= step < fault[1] else ""
    flag = {0: "ok   ", 1: "warn ", 2: "ALARM"}.get(int(level), "?")
    return (f"t {t:6.1f}s  episode {ep} step {step:3d}  rho(I+A) {rho:.4f}  max|Im lam| {im:.4f}  "
            f"risk {flag}{f}")


def alarm_summary(data: dict, fault_ep: int, fault: tuple[int, int], far: float | None = None) -> list[str]:
    """Lines naming every alarm: in the fault episode with its lead over the fall, elsewhere as false alarms.

    Reports carry the (episode, step) of the observation they evaluated; the state at that step
    comes from the observations this process received (steps it missed are skipped). The
    benchmark's rules (salsa_ros.tools.ew_scenarios) say what a fall and upright operation are: the fall
    is the first step at or after the fault with |theta| > FAIL_ANGLE, and an episode counts as
    upright from its first ARM_STEPS consecutive steps with |theta| < ARM_ANGLE (the shipped
    threshold is calibrated on upright operation).
    """
    from salsa_ros.tools.ew_scenarios import ARM_ANGLE, ARM_STEPS, DT, FAIL_ANGLE
    obs, rep = data["obs"], data["report"]
    seen, rows = set(), []
    for r in obs:
        key = (int(r[1]), int(r[2]))
        if key not in seen:  # the sim re-publishes a step in realtime mode; the monitor skips the repeats
            seen.add(key)
            rows.append(r)
    if not rows or not len(rep):
        return ["demo: no reports to summarise"]
    rows = np.array(rows)
    where = {(int(r[1]), int(r[2])): i for i, r in enumerate(rows)}
    idx = np.array([where.get((int(r[C["episode"]]), int(r[C["step"]])), -1) for r in rep])
    ok = idx >= 0
    rep, idx = rep[ok], idx[ok]
    if not len(rep):
        return ["demo: no reports to summarise"]
    ep, step = rows[idx, 1].astype(int), rows[idx, 2].astype(int)
    theta_all = np.arctan2(rows[:, 4], rows[:, 3])
    theta = theta_all[idx]
    t_arm = {}
    for e in np.unique(rows[:, 1].astype(int)):
        th = np.abs(theta_all[rows[:, 1].astype(int) == e]) < ARM_ANGLE
        run = 0
        for t, up in enumerate(th):
            run = run + 1 if up else 0
            if run >= ARM_STEPS:
                t_arm[e] = t
                break
    risk = rep[:, C["at_risk"]] > 0.5
    new_ep = np.concatenate([[True], ep[1:] != ep[:-1]])
    onset = risk & (~np.concatenate([[False], risk[:-1]]) | new_ep)
    lines = []
    fell = np.flatnonzero((ep == fault_ep) & (step >= fault[0]) & (np.abs(theta) > FAIL_ANGLE))
    t_fall = int(step[fell[0]]) if fell.size else None
    upright_false = 0
    for i in np.flatnonzero(onset):
        e, t = int(ep[i]), int(step[i])
        if e == fault_ep and t >= fault[0] and (t_fall is None or t <= t_fall):
            lead = "" if t_fall is None else (f", {t_fall - t} steps ({(t_fall - t) * DT:.2f} s) before the "
                                              f"pendulum fell (|theta| > {FAIL_ANGLE:g} at step {t_fall})")
            lines.append(f"demo: ALARM in episode {e} at step {t}, {t - fault[0]} steps after the fault began{lead}")
        elif e not in t_arm or t < t_arm[e]:
            lines.append(f"demo: alarm in episode {e} at step {t} during the swing-up (|theta| {abs(theta[i]):.2f} rad;"
                         f" outside the calibrated upright operation)")
        elif e == fault_ep and t_fall is not None and t > t_fall:
            lines.append(f"demo: alarm in episode {e} at step {t} after the fall (the new swing-up)")
        else:
            upright_false += 1
            lines.append(f"demo: FALSE ALARM in episode {e} at step {t} while upright "
                         f"(|theta| {abs(theta[i]):.2f} rad)")
    if not any("ALARM in" in x and "FALSE" not in x for x in lines):
        lines.append(f"demo: no alarm during the fault in episode {fault_ep}" +
                     (f" (the pendulum fell at step {t_fall})" if t_fall is not None else " (it did not fall)"))
    if far is not None:
        lines.append(f"demo: {upright_false} false alarm(s) in upright operation; the shipped threshold is "
                     f"calibrated to alarm in about {far:.0%} of nominal upright episodes")
    return lines


def plot(data: dict, path: Path, fault_ep: int, fault: tuple[int, int]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    obs, act, rep = data["obs"], data["act"], data["report"]
    fig, ax = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    if len(act):
        ax[0].plot(act[:, 0], act[:, 3], lw=0.8, label="controller action a_t")
    ax[0].set_ylabel("action (torque)")
    if len(obs):
        ax[1].plot(obs[:, 0], np.arctan2(obs[:, 4], obs[:, 3]), lw=0.8, label="theta (0 = upright)")
        ax[1].plot(obs[:, 0], obs[:, 5], lw=0.8, alpha=0.7, label="theta dot")
    ax[1].set_ylabel("state")
    if len(rep):
        ax[2].plot(rep[:, 0], rep[:, C["spectral_radius"]], lw=0.8, label="rho(I + A_t)")
        risk = rep[:, C["at_risk"]] > 0.5
        if risk.any():
            ax[2].fill_between(rep[:, 0], 0, 1, where=risk, transform=ax[2].get_xaxis_transform(),
                               color="red", alpha=0.15, label="at_risk")
        ax[3].plot(rep[:, 0], rep[:, C["max_imag"]], lw=0.8, color="tab:purple", label="max |Im lambda|")
    ax[2].axhline(1.0, color="k", ls="--", lw=0.8, label="rho = 1")
    ax[2].set_ylabel("spectral radius")
    ax[3].set_ylabel("max |Im lambda|")
    ax[3].set_xlabel("time since start of recording, s")
    # shade the fault interval, found from the step tags of the observations
    if len(obs):
        sel = (obs[:, 1] == fault_ep) & (obs[:, 2] >= fault[0]) & (obs[:, 2] < fault[1])
        if sel.any():
            for a in ax:
                a.axvspan(obs[sel, 0].min(), obs[sel, 0].max(), color="orange", alpha=0.2,
                          label="fault: zero action" if a is ax[0] else None)
    for ev in data["events"]:
        if int(ev[1]) == 0:
            for a in ax:
                a.axvline(ev[0], color="grey", lw=0.5)
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle("salsa_ros demo: Pendulum, SALSA controller, online stability monitor")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=SHIPPED)
    ap.add_argument("--mode", choices=["realtime", "lockstep"], default="realtime")
    ap.add_argument("--rate", type=float, default=20.0, help="realtime step rate, Hz (Pendulum dt = 0.05 s)")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--fault-episode", type=int, default=1)
    ap.add_argument("--fault-steps", default="120:150", help="zero-action steps START:END in that episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("SALSA_DEMO_DOMAIN_ID", 42)))
    ap.add_argument("--out", type=Path, default=REPO / "out" / "demo")
    ap.add_argument("--timeout", type=float, default=110.0, help="give up after this many seconds")
    ap.add_argument("--no-figures", action="store_true", help="skip the salsa-analyze figures at the end")
    a = ap.parse_args(argv)
    if not a.model.exists():
        print(f"demo: model file {a.model} not found. The shipped Pendulum model is trained by "
              f"another step of the project; until it lands, pass --model PATH to a salsa_ros model "
              f"file for Pendulum.", file=sys.stderr)
        return 2
    from salsa_ros.tools.faults import parse_intervals
    fault = parse_intervals(a.fault_steps)[0]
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
    from rclpy.executors import SingleThreadedExecutor
    deadline = time.monotonic() + a.timeout
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=a.domain)
    node = rclpy.create_node("salsa_demo", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rec = Recorder(node)
    procs = {}
    tty = sys.stdout.isatty()
    code = 0
    try:
        model = ["-p", f"model_file:={a.model.resolve()}"]
        bag = a.out / "monitor_bag"  # the monitor's own MCAP recording, analysed at the end
        stamped = ["-p", "observation_type:=salsa_msgs/msg/Observation", "-p", "action_type:=salsa_msgs/msg/Action"]
        procs["monitor"] = start("monitor_node", *model, *stamped, "-p", f"record_path:={bag.resolve()}")
        procs["controller"] = start("controller_node", *model, "-p", "message_type:=stamped")
        print(f"demo: starting monitor and controller on {a.model.name} (ROS_DOMAIN_ID {a.domain}, loopback) ...")
        # the sim starts once controller and monitor listen, so no step goes unanswered
        while node.count_subscribers("/salsa/observation") < 3 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
            for n, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{n} exited with {p.returncode}; see {a.out / (n + '.log')}")
        procs["sim"] = start("sim_node", "-p", "message_type:=stamped", "-p", f"mode:={a.mode}",
                             "-p", f"rate_hz:={a.rate}",
                             "-p", "wait_for_subscribers:=3",
                             "-p", f"max_episodes:={a.episodes}", "-p", f"seed:={a.seed}",
                             "-p", f"fault_zero_action:={fault[0]}:{fault[1]}",
                             "-p", f"fault_episodes:={a.fault_episode}")
        print(f"demo: {a.episodes} episodes in {a.mode} mode; control loss (zero action) in episode "
              f"{a.fault_episode}, steps [{fault[0]}, {fault[1]})")
        last = 0.0
        n_events = 0
        while procs["sim"].poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if now - last > (0.2 if tty else 2.0):
                last = now
                line = status_line(rec, a.fault_episode, fault)
                print(("\r" + line.ljust(110)) if tty else line, end="" if tty else "\n", flush=True)
            while n_events < len(rec.events):
                t, kind, ep, step, ret, _ = rec.events[n_events]
                n_events += 1
                if kind != 0:
                    print(("\n" if tty else "") + f"demo: episode {ep} ended after {step} steps, return {ret:.1f}")
        if procs["sim"].poll() is None:
            print("\ndemo: timeout; stopping", file=sys.stderr)
            code = 1
        elif procs["sim"].returncode != 0:
            print(f"\ndemo: sim exited with {procs['sim'].returncode}; see {a.out / 'sim.log'}", file=sys.stderr)
            code = 1
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        # the lockstep sim waits for the controller, not for the monitor, whose danger forecast costs a few ms
        # per step: let it report the backlog (up to 60 s, while reports still come) before stopping it
        want = len({(o[1], o[2]) for o in rec.obs})
        stop, seen, quiet = time.monotonic() + 60.0, len(rec.rep), time.monotonic()
        while len(rec.rep) < want and time.monotonic() < stop and time.monotonic() - quiet < 3.0:
            ex.spin_once(timeout_sec=0.05)
            if len(rec.rep) != seen:
                seen, quiet = len(rec.rep), time.monotonic()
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
    meta = dict(model=str(a.model), mode=a.mode, rate_hz=a.rate, episodes=a.episodes, seed=a.seed,
                fault_episode=a.fault_episode, fault_zero_action=f"{fault[0]}:{fault[1]}")
    np.savez(a.out / "run.npz", **data, meta=np.array(repr(meta)))
    plot(data, a.out / "demo_timeseries.png", a.fault_episode, fault)
    rep = data["report"]
    if len(rep):
        rho = rep[:, C["spectral_radius"]]
        print(f"demo: {len(rep)} reports; rho(I+A) median {np.median(rho):.4f}, max {rho.max():.4f}; "
              f"at_risk in {100 * rep[:, C['at_risk']].mean():.1f}% of steps; "
              f"mean compute {np.mean(rep[:, C['compute_time_us']]):.0f} us")
    try:
        import yaml
        far = yaml.safe_load((REPO / "config" / "early_warning.yaml").read_text()).get("far")
    except (OSError, ValueError):
        far = None
    for line in alarm_summary(data, a.fault_episode, fault, far):
        print(line)
    print(f"demo: wrote {a.out / 'run.npz'} and {a.out / 'demo_timeseries.png'}")
    if code == 0 and not a.no_figures:
        code = write_figures(a)
    return code


def write_figures(a) -> int:
    """salsa-analyze on the monitor's MCAP recording of the fault episode."""
    from salsa_ros.tools.analyze import AnalyzeError, analyze_run
    t0 = time.monotonic()
    print(f"demo: salsa-analyze on {a.out / 'monitor_bag'} (episode {a.fault_episode}) ...", flush=True)
    try:
        files = analyze_run(a.model, a.out / "monitor_bag", a.out / "figures", episode=a.fault_episode,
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
