# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One monitor process for many robots of one model: salsa_ros.runtime.fleet.Fleet on topics.

``robots`` lists the robots' namespaces; for each robot ``/<ns>/<observation_topic>``,
``/<ns>/<action_topic>`` and ``/<ns>/<episode_topic>`` are subscribed (Float64MultiArray with step tags,
as the sim and controller publish; salsa_msgs/EpisodeEvent) and ``/<ns>/<output_prefix>/spectral_radius``,
``.../report`` and ``.../at_risk`` (on change, transient-local) are published, as a monitor started
with ``-r __ns:=/<ns>`` would. Each robot has its own pairing, detector state and counters; the kernel
pass is shared: the observations that arrive within ``batch_delay`` of the first are evaluated in one
batched call (``Fleet.run`` from a one-shot timer; a robot's next message runs it at once), from
``min_batch`` of them on (fewer take the compiled one-row step each: cheaper there). The executor
(``executor``): the SingleThreadedExecutor by default, which rebuilds its wait set of 3N subscriptions at every
round (its cost per message grows with N); the EventsExecutor's does not, but at 100 robots it stopped
taking messages after 10 per subscription (BENCHMARKS.md, "Many robots in one process").
``/diagnostics``: one status per robot (``<node>/<ns>: SALSA stability``, the single monitor's values
plus ``observations_taken``) and one for the fleet (batches, rows per batch).

Settings are read at start (no runtime changes here: the single monitor has those).

Run: ``ros2 run salsa_ros multi_monitor --ros-args -p model_file:=model.npz -p "robots:=[r0, r1, r2]"``
(or ``--params-file config/pendulum.yaml`` with ``-p robots:=...``: the file's monitor section applies).
"""
from __future__ import annotations

import math
import struct
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Float64MultiArray

from salsa_ros.runtime.fleet import MIN_BATCH, Fleet
from salsa_ros.runtime.monitor_core import (DEFAULT_RISK, KREISS_EXECUTORS, STALE, WARN, Rejection,
                                            available_detectors)
from salsa_ros.runtime.report_cdr import ENCAPSULATION, ReportPacker, same_message
from salsa_ros.ros.nodes import (StartupError, declare_model_parameters, describe, inherit_params_of,
                                 load_model_from_parameters, main_exit, msg_tag, qos, spin_main, steady_clock)
from salsa_ros.ros.nodes.monitor_node import MonitorBase

_FLOAT64_CDR = struct.Struct("<4sd")


class MultiMonitorNode(Node):
    """The monitors of the robots in ``robots`` in one node (see the module docstring)."""

    # the single monitor's core factory: the same parameters build each robot's StabilityMonitor
    _make_core = MonitorBase._make_core
    _risk_config = MonitorBase._risk_config
    _report_msg = MonitorBase._report_msg  # the typed report, where the packed bytes do not read back as it

    def __init__(self, node_name: str = "multi_monitor"):
        super().__init__(node_name)
        inherit_params_of(self, "monitor")  # a params file's /**/monitor section applies here too
        self._declare()
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        robots = [str(r).strip("/") for r in g("robots")]
        if not robots or any(not r for r in robots) or len(set(robots)) != len(robots):
            raise StartupError(f"robots must list distinct robot namespaces, e.g. -p \"robots:=[r0, r1]\"; "
                               f"got {g('robots')!r}")
        for t in ("observation_topic", "action_topic", "episode_topic", "output_prefix"):
            if g(t).startswith("/") or not g(t):
                raise StartupError(f"{t} must be a relative name (each robot's is under its namespace), "
                                   f"got {g(t)!r}")
        if g("kreiss_executor") not in KREISS_EXECUTORS:
            raise StartupError(f"kreiss_executor must be one of {' | '.join(KREISS_EXECUTORS)}, "
                               f"got {g('kreiss_executor')!r}")
        self.executor_kind = g("executor")  # spin_main builds the executor this names
        if self.executor_kind not in ("single", "events"):
            raise StartupError(f"executor must be 'single' or 'events', got {self.executor_kind!r}")
        model = load_model_from_parameters(self)
        self._obs_range = None  # (the single monitor's observation_low/high are not offered here)
        cores = {r: self._make_core(model, {}) for r in robots}
        self.robots = robots
        self.fleet = Fleet(cores, on_fast=self._publish_fast, on_report=self._publish_report,
                           pair_timeout=g("pair_timeout"), kreiss_executor=g("kreiss_executor"),
                           min_batch=g("min_batch"))
        from salsa_msgs.msg import EpisodeEvent, StabilityReport
        self._Report = StabilityReport
        self._report_msg_obj = StabilityReport()
        in_q, out_q = (lambda: qos(g("qos_reliability"), g("qos_depth"))), (lambda: qos("reliable", g("qos_depth")))
        pre = g("output_prefix").rstrip("/")
        self._pub = {r: (self.create_publisher(Float64, f"/{r}/{pre}/spectral_radius", out_q()),
                         self.create_publisher(StabilityReport, f"/{r}/{pre}/report", out_q()),
                         self.create_publisher(Bool, f"/{r}/{pre}/at_risk", qos("reliable", 1, "transient_local")))
                     for r in robots}
        self._risk_sent = {r: False for r in robots}
        self.taken = {r: 0 for r in robots}
        # every robot's action subscription before any observation subscription: the executor serves the ready
        # subscriptions of a round in creation order, so a_t (which s_{t+1} pairs with) is in before s_{t+1} is
        # begun, and no robot's action comes between the round's observations and the batch (it would run the
        # batch early: a robot's next message settles its observation first)
        for r in robots:
            self.create_subscription(Float64MultiArray, f"/{r}/{g('action_topic')}",
                                     lambda m, r=r: self._on_action(r, m), in_q())
        for r in robots:
            self.create_subscription(Float64MultiArray, f"/{r}/{g('observation_topic')}",
                                     lambda m, r=r: self._on_observation(r, m), in_q())
        for r in robots:
            self.create_subscription(EpisodeEvent, f"/{r}/{g('episode_topic')}",
                                     lambda m, r=r: self.fleet.episode_event(r, m.event, m.episode, m.step),
                                     qos("reliable", g("qos_depth")))
        self._steady = steady_clock()
        # the batch runs from a one-shot timer armed by its first observation: what arrives within batch_delay
        # joins it (a guard condition would be served right after the round, but the EventsExecutor has none)
        self._run_timer = self.create_timer(g("batch_delay"), self._run_batch, clock=self._steady)
        self._run_timer.cancel()
        self.create_timer(1.0 / g("diagnostics_rate"), self._publish_diagnostics, clock=self._steady)
        self._flush_timer = self.create_timer(0.002, self._on_flush_timer, clock=self._steady)
        self._flush_timer.cancel()
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos("reliable", 10))
        self._packer = None
        self.get_logger().info(f"monitoring {len(robots)} robots ({', '.join(robots[:5])}"
                               f"{', ...' if len(robots) > 5 else ''}) with model {model.model_id}, detector "
                               f"{g('detector')}, kernel {model.fast.backend}")

    def _declare(self) -> None:
        P = self.declare_parameter
        ro = dict(read_only=True)
        same = " (as the monitor's parameter of that name)."
        declare_model_parameters(self, "Path of the salsa_ros model file (.npz) every robot runs.")
        P("robots", [""], describe("Namespaces of the robots, e.g. [r0, r1]: /<ns>/<observation_topic> etc.", **ro))
        P("observation_topic", "salsa/observation", describe("Observations of each robot, relative name" + same, **ro))
        P("action_topic", "salsa/action", describe("Executed actions of each robot, relative name" + same, **ro))
        P("episode_topic", "salsa/episode", describe("Episode events of each robot, relative name" + same, **ro))
        P("output_prefix", "salsa", describe("Each robot's output namespace, relative" + same, **ro))
        P("qos_reliability", "best_effort", describe("Input subscriptions: best_effort or reliable" + same, **ro))
        P("qos_depth", 100, describe("KEEP_LAST depth of every subscription and publisher" + same, imin=1,
                                     imax=10000, **ro))
        for n, v, kw in (("raise_threshold", DEFAULT_RISK.raise_threshold, dict(fmin=-100.0, fmax=100.0)),
                         ("clear_threshold", DEFAULT_RISK.clear_threshold, dict(fmin=-100.0, fmax=100.0)),
                         ("raise_steps", DEFAULT_RISK.raise_steps, dict(imin=1, imax=100000)),
                         ("clear_steps", DEFAULT_RISK.clear_steps, dict(imin=1, imax=100000)),
                         ("kreiss_every", 50, dict(imin=0, imax=1000000)),
                         ("action_diagnostics", True, {}), ("calibration_file", "", {}),
                         ("chatter_window", 40, dict(imin=1, imax=100000)),
                         ("chatter_deadband", 0.1, dict(fmin=0.0, fmax=10.0)), ("chatter_warn", math.nan, {}),
                         ("max_message_size", 4096, dict(imin=1, imax=10000000)),
                         ("forecast_plant", "", {}), ("forecast_safe_set", "", {}),
                         ("forecast_horizon", 25, dict(imin=1, imax=1000)),
                         ("forecast_members", 8, dict(imin=1, imax=4096)),
                         ("forecast_greybox_window", 0, dict(imin=0, imax=100000)),
                         ("forecast_hold_window", 0, dict(imin=0, imax=10000)),
                         ("forecast_every", 1, dict(imin=1, imax=100000)),
                         ("pair_timeout", 0.5, dict(fmin=0.0, fmax=60.0)),
                         ("stale_timeout", 2.0, dict(fmin=0.01, fmax=3600.0)),
                         ("diagnostics_rate", 1.0, dict(fmin=0.01, fmax=100.0))):
            P(n, v, describe(f"Per robot{same}", **kw, **ro))
        P("detector", "rho_persistence", describe("Risk detector of every robot" + same, **ro,
                                                  additional_constraints=" | ".join(available_detectors())))
        P("min_batch", MIN_BATCH, describe("Observations taken together share one batched kernel pass from this many "
                                           "on (fewer: the compiled one-row step each, cheaper there; "
                                           "salsa_ros.runtime.fleet). 1: always shared.", imin=1, imax=1000000,
                                           **ro))
        P("batch_delay", 0.001, describe("Seconds a new batch waits for more robots' observations before its kernel "
                                         "pass (each robot's next message runs it at once).", fmin=0.0, fmax=1.0,
                                         **ro))
        P("executor", "single", describe("Executor: single (SingleThreadedExecutor: rebuilds its wait set of 3 "
                                         "subscriptions per robot at every round, so its cost per message grows with "
                                         "the robots) or events (rclpy.experimental.EventsExecutor: a flat cost per "
                                         "message, but at 100 robots it took 10 messages per subscription and then "
                                         "none; BENCHMARKS.md, Many robots).",
                                         additional_constraints="single | events", **ro))
        P("kreiss_executor", "auto", describe("One Kreiss executor for all robots: auto | process | thread" + same,
                                              **ro))

    # --- inputs: each robot's messages go to its own pipeline; new observations wait for the batch ---------------
    def _on_observation(self, robot: str, msg) -> None:
        self.taken[robot] += 1
        tag = msg_tag(msg)
        r = self.fleet.observation(robot, msg.data, time.monotonic(), tag, self.get_clock().now())
        if isinstance(r, Rejection):
            return self._rejected(robot, r)
        if len(self.fleet.batch) and self._run_timer.is_canceled():
            self._run_timer.reset()
        self._arm_flush()

    def _on_action(self, robot: str, msg) -> None:
        r = self.fleet.action(robot, msg.data, time.monotonic(), msg_tag(msg))
        if isinstance(r, Rejection):
            self._rejected(robot, r)
        self._arm_flush()

    def _run_batch(self) -> None:
        self._run_timer.cancel()
        self.fleet.run()
        self._arm_flush()

    def _arm_flush(self) -> None:
        if (self.fleet.held or self.fleet.waiting) and self._flush_timer.is_canceled():
            self._flush_timer.reset()

    def _on_flush_timer(self) -> None:
        if not self.fleet.flush() and not self.fleet.waiting:
            self._flush_timer.cancel()

    def _rejected(self, robot: str, r: Rejection) -> None:
        if r.is_bad:
            self.get_logger().warning(f"{robot}: rejected {r.source} ({r.kind}): {r.detail}",
                                      throttle_duration_sec=5.0)

    # --- outputs -------------------------------------------------------------------------------------------------
    def _publish_fast(self, robot: str, r) -> None:
        rho, _, risk = self._pub[robot]
        rho.publish(_FLOAT64_CDR.pack(ENCAPSULATION, r.spectral_radius))
        if r.risk_changed or not self._risk_sent[robot]:
            risk.publish(Bool(data=bool(r.at_risk)))
            self._risk_sent[robot] = True
        if r.risk_changed and r.at_risk:
            self.get_logger().warning(f"{robot}: at_risk RAISED: {r.detector} score {r.risk_score:.4g} at "
                                      f"evaluation {r.seq}")

    def _publish_report(self, robot: str, r, stamp) -> None:
        if self._packer is None:  # the bytes must read back as the typed message with this middleware
            from rclpy.serialization import deserialize_message
            packer = ReportPacker()
            back = deserialize_message(packer.pack(r, stamp.nanoseconds), self._Report)
            self._packer = packer if same_message(back, self._report_msg(r, stamp.to_msg())) else False
        self._pub[robot][1].publish(self._packer.pack(r, stamp.nanoseconds) if self._packer
                                    else self._report_msg(r, stamp.to_msg()))

    def _publish_diagnostics(self) -> None:
        self.fleet.run()  # nothing begun stays uncounted in what is shown
        now = time.monotonic()
        stamp = self.get_clock().now().to_msg()
        fq = self.get_fully_qualified_name().lstrip("/")
        statuses = []
        for robot in self.robots:
            mon = self.fleet.monitor(robot)
            h = mon.status(now)
            level, message = (WARN, f"inputs stale: {h.message}") if h.level == STALE else (h.level, h.message)
            values = list(h.values) + [("robot", robot), ("observations_taken", str(self.taken[robot])),
                                       ("observations_waiting",
                                        str(sum(1 for k, *_ in self.fleet.pipelines[robot]._waiting if k == "obs")))]
            statuses.append(DiagnosticStatus(level=bytes([level]), name=f"{fq}/{robot}: SALSA stability",
                                             message=message, hardware_id=robot,
                                             values=[KeyValue(key=k, value=v) for k, v in values]))
        b = self.fleet.batch
        kind = self.fleet.kreiss.executor.kind if self.fleet.kreiss is not None else "none"
        fleet_values = [("robots", str(len(self.robots))), ("batches", str(b.passes)), ("rows", str(b.rows)),
                        ("rows_one_by_one", str(b.single_rows)), ("min_batch", str(b.min_batch)),
                        ("rows_per_batch_mean", f"{b.rows / b.passes:.2f}" if b.passes else "nan"),
                        ("rows_per_batch_max", str(b.largest)), ("kreiss_executor", kind or "none started")]
        statuses.append(DiagnosticStatus(level=bytes([0]), name=f"{fq}: SALSA fleet", message=f"{len(self.robots)} "
                                         f"robots, {b.rows} evaluations in {b.passes} kernel passes",
                                         values=[KeyValue(key=k, value=v) for k, v in fleet_values]))
        arr = DiagnosticArray(status=statuses)
        arr.header.stamp = stamp
        self.pub_diag.publish(arr)

    def destroy_node(self):
        try:
            self.fleet.close()
        except Exception:  # noqa: BLE001 - publishing after the context shut down
            pass
        super().destroy_node()


def main(args=None) -> int:
    return spin_main(MultiMonitorNode, args, name="multi_monitor")


if __name__ == "__main__":
    main_exit(main)
