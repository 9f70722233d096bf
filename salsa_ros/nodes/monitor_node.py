"""The stability monitor node: salsa_ros.monitor_core.StabilityMonitor on topics.

Subscribes (std_msgs/Float64MultiArray) ``observation_topic`` and
``action_topic``, and (salsa_msgs/EpisodeEvent) ``episode_topic``. For each
observation it publishes, in this order:

* ``<output_prefix>/spectral_radius`` (Float64): rho(I + A_t), A_t from s_t and the latest a_{t-1};
* ``<output_prefix>/eig_imag`` (Float64MultiArray): Im of the eigenvalues of I + A_t;
* ``<output_prefix>/at_risk`` (Bool): the risk detector's flag;
* ``<output_prefix>/report`` (salsa_msgs/StabilityReport): everything, incl. the predicted action;

and ``/diagnostics`` (DiagnosticArray) at ``diagnostics_rate`` Hz: OK / WARN /
ERROR (at risk) / STALE (no input for ``stale_timeout`` s), with figures and counters.

Run: ``ros2 run salsa_ros monitor --ros-args -p model_file:=model.npz`` (or
``--params-file config/pendulum.yaml``).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Float64MultiArray

from ..monitor_core import LEVEL_NAMES, MonitorPipeline, Rejection, StabilityMonitor, available_detectors
from ..risk import RiskConfig
from . import (StartupError, as_array, declare_model_parameters, describe, fill_array, load_model_from_parameters,
               main_exit, msg_tag, qos, spin_main)

#: poll period for Kreiss results while a report is held
_FLUSH_PERIOD_S = 0.002

#: parameters that change the risk detector / core at runtime
_RUNTIME = ("raise_threshold", "clear_threshold", "raise_steps", "clear_steps", "kreiss_every",
            "detector", "stale_timeout", "action_diagnostics", "diagnostics_rate")


class MonitorNode(Node):
    def __init__(self):
        super().__init__("monitor")
        P = self.declare_parameter
        declare_model_parameters(self, "Path of the salsa_ros model file (.npz) to monitor.")
        P("observation_topic", "salsa/observation", describe("Observations s_t (Float64MultiArray).", read_only=True))
        P("action_topic", "salsa/action", describe("Executed actions a_t (Float64MultiArray).", read_only=True))
        P("episode_topic", "salsa/episode", describe("Episode events (salsa_msgs/EpisodeEvent); a reset "
                                                      "sets a_{t-1} to the model's reset action.", read_only=True))
        P("output_prefix", "salsa", describe("Namespace of spectral_radius, eig_imag, at_risk and report.",
                                              read_only=True))
        P("qos_reliability", "reliable", describe("Input subscriptions: reliable or best_effort.",
                                                  additional_constraints="reliable | best_effort", read_only=True))
        P("qos_depth", 100, describe("KEEP_LAST depth of subscriptions and publishers. Deep by default: when "
                                     "the loop outpaces the monitor for a moment, queued observations are "
                                     "evaluated late rather than dropped.", imin=1, imax=10000,
                                    read_only=True))
        P("raise_threshold", 1.0, describe("Risk score (rho(I+A_t) for rho_persistence) above which a step "
                                           "counts towards raising the flag (logistic detectors: log-odds, may be "
                                           "negative).", fmin=-100.0, fmax=100.0))
        P("clear_threshold", 1.0, describe("Score below which a step counts towards clearing (<= raise_threshold).",
                                           fmin=-100.0, fmax=100.0))
        P("calibration_file", "", describe("Detector calibration YAML for detectors other than rho_persistence "
                                           "('' = config/early_warning.yaml of this package). It must have been "
                                           "made for the loaded model.", read_only=True))
        P("raise_steps", 3, describe("Consecutive steps above raise_threshold to raise the flag.", imin=1, imax=100000))
        P("clear_steps", 5, describe("Consecutive steps below clear_threshold to clear it.", imin=1, imax=100000))
        P("detector", "rho_persistence", describe("Risk detector driving at_risk.",
                                                  additional_constraints=" | ".join(available_detectors())))
        P("kreiss_every", 50, describe("Compute the Kreiss constant of I + A_t every N evaluations (0: never).",
                                       imin=0, imax=1000000))
        P("action_diagnostics", True, describe("Compute the action-Jacobian radius and manifold gap per step."))
        P("max_message_size", 4096, describe("Input vectors with more elements are rejected (too_large) before "
                                             "they are copied.", imin=1, imax=10000000, read_only=True))
        P("diagnostics_rate", 1.0, describe("/diagnostics publication rate, Hz.", fmin=0.01, fmax=100.0))
        P("stale_timeout", 2.0, describe("Seconds without an observation before diagnostics turn STALE.",
                                         fmin=0.01, fmax=3600.0))
        P("executor", "single", describe("Executor: single (SingleThreadedExecutor) or events "
                                         "(rclpy.experimental.EventsExecutor).", read_only=True,
                                         additional_constraints="single | events"))
        P("record_path", "", describe("Record s_t, a_t, reports and episode events to this MCAP file (*.mcap) "
                                      "or rosbag2 bag directory (other names); '' = off.", read_only=True))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.executor_kind = g("executor")
        if self.executor_kind not in ("single", "events"):
            raise StartupError(f"executor must be 'single' or 'events', got {self.executor_kind!r}")
        model = load_model_from_parameters(self)
        self.core = StabilityMonitor(model, self._risk_config({}), kreiss_every=g("kreiss_every"),
                                     detector=g("detector"), stale_timeout=g("stale_timeout"),
                                     action_diagnostics=g("action_diagnostics"),
                                     calibration_file=g("calibration_file") or None,
                                     max_message_size=g("max_message_size"))
        in_qos = qos(g("qos_reliability"), g("qos_depth"))
        out_qos = qos("reliable", g("qos_depth"))
        pre = g("output_prefix").rstrip("/")
        self.pub_rho = self.create_publisher(Float64, f"{pre}/spectral_radius", out_qos)
        self.pub_imag = self.create_publisher(Float64MultiArray, f"{pre}/eig_imag", out_qos)
        self.pub_risk = self.create_publisher(Bool, f"{pre}/at_risk", out_qos)
        from salsa_msgs.msg import EpisodeEvent, StabilityReport
        self._Report = StabilityReport
        self.pub_report = self.create_publisher(StabilityReport, f"{pre}/report", out_qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos("reliable", 10))
        self.create_subscription(Float64MultiArray, g("observation_topic"), self._on_observation, in_qos)
        self.create_subscription(Float64MultiArray, g("action_topic"), self._on_action, in_qos)
        self.create_subscription(EpisodeEvent, g("episode_topic"), self._on_episode, qos("reliable", 10))
        self._diag_timer = self.create_timer(1.0 / g("diagnostics_rate"), self._publish_diagnostics)
        self.recorder = None
        self.recording_error = ""
        if g("record_path"):
            from ..recording import RecordingError, RunRecorder, free_path
            path = free_path(g("record_path"))  # an existing bag is never overwritten: a new name instead
            try:
                self.recorder = RunRecorder(
                    path, topics={k: self.resolve_topic_name(v) for k, v in (
                        ("observation", g("observation_topic")), ("action", g("action_topic")),
                        ("spectral_radius", f"{pre}/spectral_radius"), ("report", f"{pre}/report"),
                        ("episode", g("episode_topic")))},
                    metadata={"model_id": model.model_id, "env_id": str(model.metadata.get("env_id")),
                              "model_file": g("model_file")})
            except (RecordingError, OSError) as e:
                raise StartupError(f"cannot record to {path}: {getattr(e, 'strerror', None) or e}") from None
            if str(path) != g("record_path"):
                self.get_logger().warning(f"record_path {g('record_path')} exists; recording to {path}")
        self._rho_msg, self._risk_msg = Float64(), Bool()
        self._imag_msg = Float64MultiArray()
        self._imag_len = -1
        self._report_msg_obj = StabilityReport()
        # One pass per observation (monitor_core.MonitorPipeline): the fast topics go out at once, the
        # report when its Kreiss constant is back from the worker process (in order); held reports are
        # flushed by the next observation or by this timer, which runs only while something is held.
        self.pipeline = MonitorPipeline(self.core, on_fast=self._publish_fast, on_report=self._emit,
                                        on_action=self._record_action)
        self._flush_timer = self.create_timer(_FLUSH_PERIOD_S, self._on_flush_timer)
        self._flush_timer.cancel()
        self._last_level = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"monitoring model {model.model_id} ({model.metadata.get('env_id')}, "
                               f"obs_dim={model.obs_dim}, action_dim={model.action_dim}, h={model.latent_dim}) "
                               f"on {g('observation_topic')} / {g('action_topic')}, detector {g('detector')}")

    # --- parameters -----------------------------------------------------------------------------------------
    def _risk_config(self, new: dict) -> RiskConfig:
        v = lambda n: new[n] if n in new else self.get_parameter(n).value  # noqa: E731
        return RiskConfig(float(v("raise_threshold")), float(v("clear_threshold")),
                          int(v("raise_steps")), int(v("clear_steps")))

    def _on_set_parameters(self, params) -> SetParametersResult:
        new = {p.name: p.value for p in params if p.name in _RUNTIME}
        if not new:
            return SetParametersResult(successful=True)
        try:
            cfg = self._risk_config(new)
            self.core.reconfigure(risk_config=cfg, kreiss_every=new.get("kreiss_every"),
                                  detector=new.get("detector"), stale_timeout=new.get("stale_timeout"),
                                  action_diagnostics=new.get("action_diagnostics"))
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        if "diagnostics_rate" in new:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(1.0 / float(new["diagnostics_rate"]), self._publish_diagnostics)
        self.get_logger().info("reconfigured: " + ", ".join(f"{k}={v}" for k, v in sorted(new.items())))
        return SetParametersResult(successful=True)

    # --- callbacks ---------------------------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_observation(self, msg: Float64MultiArray) -> None:
        stamp = self.get_clock().now()
        r = self.pipeline.observation(msg.data, stamp.nanoseconds * 1e-9, msg_tag(msg), (stamp, msg))
        if isinstance(r, Rejection):
            return self._rejected(r)
        if (self.pipeline.held or self.pipeline.waiting) and self._flush_timer.is_canceled():
            self._flush_timer.reset()

    def _publish_fast(self, r) -> None:
        if r.risk_changed:
            text = (f"{r.detector} score {r.risk_score:.4g} (rho(I+A) {r.spectral_radius:.4f}, {r.regime}) "
                    f"at evaluation {r.seq}")
            if r.at_risk:  # rclpy: one severity per call site
                self.get_logger().warning("at_risk RAISED: " + text)
            else:
                self.get_logger().info("at_risk cleared: " + text)
        self._rho_msg.data = r.spectral_radius
        self.pub_rho.publish(self._rho_msg)
        imag = r.eigenvalues.imag
        if imag.size != self._imag_len:
            fill_array(self._imag_msg, imag, "eig_imag")
            self._imag_len = imag.size
        else:
            self._imag_msg.data = as_array(imag)
        self.pub_imag.publish(self._imag_msg)
        self._risk_msg.data = r.at_risk
        self.pub_risk.publish(self._risk_msg)

    def _on_flush_timer(self) -> None:
        if not self.pipeline.flush() and not self.pipeline.waiting:
            self._flush_timer.cancel()

    def _emit(self, r, context) -> None:
        """Publish the report of one evaluation (and record the step)."""
        stamp, msg = context
        if self.recorder is not None:  # first: at shutdown publishing may fail, the recording must not
            label = msg.layout.dim[0].label if msg.layout.dim else ""
            self._record(lambda rec: (rec.observation(stamp.nanoseconds, msg.data, label=label),
                                      rec.report(stamp.nanoseconds, r)))  # report also writes spectral_radius
        self.pub_report.publish(self._report_msg(r, stamp.to_msg()))

    def _record(self, write) -> None:
        """Run one recorder write; an I/O error (full disk, file removed, ...) stops recording, never monitoring."""
        try:
            write(self.recorder)
        except Exception as e:  # noqa: BLE001 - RecordingError, OSError (ENOSPC), mcap/zstd errors
            self.recording_error = f"{type(e).__name__}: {getattr(e, 'strerror', None) or e}"
            self.get_logger().error(f"recording stopped: {self.recording_error}; monitoring goes on")
            rec, self.recorder = self.recorder, None
            try:
                rec.close()
            except Exception:  # noqa: BLE001 - the file may be unusable; what was flushed stays readable
                pass

    def _report_msg(self, r, stamp):
        m = self._report_msg_obj  # reused: publish() serialises it at once
        m.header.stamp = stamp
        m.seq = r.seq
        m.episode, m.step = r.episode, r.step
        m.spectral_radius = r.spectral_radius
        m.spectral_radius_a = r.spectral_radius_a
        m.eig_real = as_array(r.eigenvalues.real)
        m.eig_imag = as_array(r.eigenvalues.imag)
        m.max_imag = r.max_imag
        m.regime = r.regime
        m.kreiss = r.kreiss
        m.risk_level = r.risk_level
        m.at_risk = r.at_risk
        m.detector = r.detector
        m.risk_score = r.risk_score
        m.action_spectral_radius = r.action_spectral_radius
        m.manifold_gap = r.manifold_gap
        m.predicted_action = as_array(r.predicted_action)
        m.action_residual = as_array(r.action_residual)
        m.action_residual_norm = r.action_residual_norm
        m.compute_time_us = r.compute_time_us
        m.model_id = r.model_id
        m.bad_input_count = r.bad_input_count
        return m

    def _on_action(self, msg: Float64MultiArray) -> None:
        r = self.pipeline.action(msg.data, self._now(), msg_tag(msg), msg)
        if isinstance(r, Rejection):
            self._rejected(r)

    def _record_action(self, result, msg) -> None:
        """An accepted action, recorded before the observation that waited for it is evaluated."""
        if self.recorder is not None:
            label = msg.layout.dim[0].label if msg.layout.dim else ""
            now = self.get_clock().now().nanoseconds
            self._record(lambda rec: rec.action(now, msg.data, label=label))

    def _on_episode(self, msg) -> None:
        r = self.core.on_episode_event(msg.event, msg.episode, msg.step)
        if isinstance(r, Rejection):
            return self._rejected(r)  # counted and shown in diagnostics; never reaches the recorder
        if self.recorder is not None:
            now = self.get_clock().now().nanoseconds
            self._record(lambda rec: rec.episode_event(now, int(msg.event), int(msg.episode), int(msg.step),
                                                       float(msg.episode_return), int(msg.seed)))

    def destroy_node(self):
        if getattr(self, "pipeline", None) is not None:
            try:  # held reports: wait briefly for their Kreiss constants, then publish / record them
                self.pipeline.close()
            except Exception:  # noqa: BLE001 - e.g. publishing after the context shut down
                pass
            self.pipeline = None
        if getattr(self, "recorder", None) is not None:
            try:
                self.recorder.close()  # finish the MCAP file (and metadata.yaml) before exit
            except Exception as e:  # noqa: BLE001 - e.g. the disk filled up: report, exit cleanly
                self.get_logger().error(f"closing the recording failed: {e}")
        super().destroy_node()

    def _rejected(self, r: Rejection) -> None:
        if r.is_bad:
            self.get_logger().warning(f"rejected {r.source} ({r.kind}): {r.detail}; "
                                   f"{self.core.bad_input_count} rejected so far", throttle_duration_sec=5.0)

    # --- diagnostics -------------------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        h = self.core.status(now.nanoseconds * 1e-9)
        level, message, values = h.level, h.message, list(h.values)
        if getattr(self, "recording_error", ""):
            level = max(level, 1)
            message += f"; recording stopped ({self.recording_error})"
            values.append(("recording_error", self.recording_error))
        st = DiagnosticStatus(level=bytes([level]), name=f"{self.get_fully_qualified_name()}: SALSA stability",
                              message=message, hardware_id=self.core.model_id,
                              values=[KeyValue(key=k, value=v) for k, v in values])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = now.to_msg()
        self.pub_diag.publish(arr)
        if h.level != self._last_level:
            text = f"diagnostics {LEVEL_NAMES.get(self._last_level, 'none')} -> {LEVEL_NAMES[h.level]}: {h.message}"
            if h.level == 0:  # rclpy: one severity per call site
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
            self._last_level = h.level


def main(args=None) -> int:
    return spin_main(MonitorNode, args, name="monitor")


if __name__ == "__main__":
    main_exit(main)
