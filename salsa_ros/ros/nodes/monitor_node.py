# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The stability monitor node: salsa_ros.runtime.monitor_core.StabilityMonitor on topics.

Subscribes (std_msgs/Float64MultiArray) ``observation_topic`` and
``action_topic``, and (salsa_msgs/EpisodeEvent) ``episode_topic``. For each
observation it publishes, in this order:

* ``<output_prefix>/spectral_radius`` (Float64): rho(I + A_t), A_t from s_t and the latest a_{t-1};
* ``<output_prefix>/eig_imag`` (Float64MultiArray): Im of the eigenvalues of I + A_t (``publish_set: full``
  only; the report carries them);
* ``<output_prefix>/at_risk`` (Bool): the risk detector's flag (``publish_set: lean``, the default: when it
  changes, transient-local);
* ``<output_prefix>/report`` (salsa_msgs/StabilityReport): everything, incl. the predicted action;

and ``/diagnostics`` (DiagnosticArray) at ``diagnostics_rate`` Hz, status ``<node>: SALSA stability``
(no leading slash): OK / WARN (also: inputs stale, no observation for ``stale_timeout`` s on a steady
clock; overload, extra publishers, incompatible QoS) / ERROR (at risk), with figures and counters (STALE
is left to an aggregator for a monitor that stopped publishing); ``<output_prefix>/eigenvalue_markers``
(visualization_msgs/MarkerArray) at ``marker_rate`` Hz: the eigenvalues of I + A_t against the unit
circle, for RViz and Foxglove.

QoS: the inputs are subscribed best-effort by default (sensor-data style), so best-effort and
reliable publishers both reach the monitor; at_risk is reliable + transient-local depth 1 (a late
subscriber gets the current flag). Every publisher and subscription takes rclpy's standard
``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters.

Services: ``~/reset`` (std_srvs/Trigger) clears a_{t-1}, the detector's state and the
counters. ``model_file`` is writable: setting it loads and checks the new model (dimensions,
calibration) and swaps it in, or refuses with the reason.

Run: ``ros2 run salsa_ros monitor --ros-args -p model_file:=model.npz`` (or
``--params-file config/pendulum.yaml``).
"""
from __future__ import annotations

import math
import struct
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Float64, Float64MultiArray

from salsa_ros.runtime.monitor_core import (DEFAULT_RISK, KREISS_EXECUTORS, LEVEL_NAMES, STALE, WARN, WRONG_LENGTH,
                                            Rejection, StabilityMonitor, available_detectors, make_tag)
from salsa_ros.runtime.pipeline import MonitorPipeline
from salsa_ros.runtime.report_cdr import ENCAPSULATION
from salsa_ros.runtime.report_schema import FIELDS as REPORT_SCHEMA
from salsa_ros.runtime.risk import RiskConfig
from salsa_ros.ros.nodes.input_health import LostEvents, SequenceGaps, ShareWindow, stamp_ns
from salsa_ros.ros.nodes.inputs import InputPathError
from salsa_ros.ros.nodes import (StartupError, as_array, check_topic_names, declare_model_parameters, describe,
                                 fill_array, inherit_params_of, load_model_from_parameters, main_exit, msg_tag, qos,
                                 qos_overrides, spin_main, steady_clock)

#: poll period for Kreiss results while a report is held
_FLUSH_PERIOD_S = 0.002

#: std_msgs/Float64 as CDR bytes (encapsulation header, then the float64)
_FLOAT64_CDR = struct.Struct("<4sd")

#: (field, is an array) of salsa_msgs/StabilityReport, from the one schema table
_REPORT_COPY = tuple((f.name, f.kind == "a") for f in REPORT_SCHEMA)

#: parameters that change the risk detector / core at runtime
_RUNTIME = ("raise_threshold", "clear_threshold", "raise_steps", "clear_steps", "kreiss_every",
            "detector", "stale_timeout", "action_diagnostics", "diagnostics_rate")

#: the input streams whose messages are counted from the callback on (episode events are few and reliable)
_STREAMS = ("observation", "action")


class MonitorBase:
    """What the plain and the managed monitor share; the host class is a Node or a LifecycleNode.

    ``_declare_parameters()`` once; ``_setup()`` loads the model and creates the core, publishers,
    subscriptions, timers and the reset service; ``_teardown()`` closes the pipeline (held reports go
    out) and the recording and destroys what ``_setup`` created. Callbacks evaluate only while
    ``evaluating`` is set (the managed monitor clears it when deactivated; counters are kept).
    """

    core = None
    pipeline = None
    recorder = None
    evaluating = True
    _closing = False  # set by _teardown: publishing may fail from then on, recording must not stop
    reports_emitted = 0  # reports handed out by the pipeline (published and recorded)

    def _declare_parameters(self) -> None:
        inherited = inherit_params_of(self, "monitor")  # -r __node:=NAME keeps the files' /**/monitor settings
        if inherited:
            self.get_logger().info(f"renamed {self.get_name()}: {len(inherited)} parameters taken from the params "
                                   f"file's /**/monitor section (values for {self.get_name()} win)")
        P = self.declare_parameter
        declare_model_parameters(self, "Path of the salsa_ros model file (.npz) to monitor. Writable: a new "
                                       "path is loaded, checked (dimensions, calibration) and swapped in.",
                                 model_read_only=False)
        P("observation_topic", "salsa/observation", describe("Observations s_t (Float64MultiArray).", read_only=True))
        P("action_topic", "salsa/action", describe("Executed actions a_t (Float64MultiArray).", read_only=True))
        P("episode_topic", "salsa/episode", describe("Episode events (salsa_msgs/EpisodeEvent); a reset "
                                                     "sets a_{t-1} to the model's reset action.", read_only=True))
        P("output_prefix", "salsa", describe("Namespace of spectral_radius, eig_imag, at_risk and report.",
                                             read_only=True))
        P("observation_type", "std_msgs/msg/Float64MultiArray",
          describe("Message type of observation_topic: std_msgs/msg/Float64MultiArray, sensor_msgs/msg/JointState, "
                   "nav_msgs/msg/Odometry, geometry_msgs/msg/Twist, ... (salsa_ros.ros.nodes.inputs).", read_only=True))
        P("observation_fields", ["data"],
          describe("Field paths whose numbers, concatenated, are s_t: e.g. [data], [position[0], velocity[0]], "
                   "[position[hip], velocity[hip]] (JointState by joint name), [pose.pose.position.x, "
                   "twist.twist.linear.x]. Checked against the type at start.", read_only=True))
        P("action_type", "std_msgs/msg/Float64MultiArray",
          describe("Message type of action_topic (e.g. sensor_msgs/msg/JointState).", read_only=True))
        P("action_fields", ["data"], describe("Field paths of a_t, e.g. [effort[0]] (see observation_fields).",
                                              read_only=True))
        P("qos_reliability", "best_effort", describe("Input subscriptions: best_effort (default: accepts best-effort "
                                                     "and reliable publishers) or reliable (then only reliable "
                                                     "publishers match). qos_overrides.* parameters win.",
                                                     additional_constraints="reliable | best_effort", read_only=True))
        P("qos_depth", 100, describe("KEEP_LAST depth of subscriptions and publishers. Deep by default: when "
                                     "the loop outpaces the monitor for a moment, queued observations are "
                                     "evaluated late rather than dropped.", imin=1, imax=10000,
                                     read_only=True))
        P("raise_threshold", DEFAULT_RISK.raise_threshold, describe(
            "Risk score (rho(I+A_t) for rho_persistence) above which a step counts towards raising the flag "
            "(logistic detectors: log-odds, may be negative). Set it from your recordings with salsa-calibrate. "
            "The default (1.40 for 3 steps) is not a calibration: the largest threshold salsa-calibrate sets at "
            "5% of nominal episodes for the shipped Pendulum and CartPole models (bench/default_risk_threshold.py); "
            "diagnostics WARN while it is in use.", fmin=-100.0, fmax=100.0))
        P("clear_threshold", DEFAULT_RISK.clear_threshold, describe(
            "Score below which a step counts towards clearing (<= raise_threshold).", fmin=-100.0, fmax=100.0))
        P("calibration_file", "", describe("Detector calibration YAML, written by salsa-calibrate from recordings "
                                           "of nominal operation ('' = config/early_warning.yaml of this package). "
                                           "It must have been made for the loaded model.", read_only=True))
        P("raise_steps", DEFAULT_RISK.raise_steps, describe("Consecutive steps above raise_threshold to raise the "
                                                            "flag.", imin=1, imax=100000))
        P("clear_steps", DEFAULT_RISK.clear_steps, describe("Consecutive steps below clear_threshold to clear it.",
                                                            imin=1, imax=100000))
        P("detector", "rho_persistence", describe("Risk detector driving at_risk.",
                                                  additional_constraints=" | ".join(available_detectors())))
        P("kreiss_every", 50, describe("Compute the Kreiss constant of I + A_t every N evaluations (0: never).",
                                       imin=0, imax=1000000))
        P("kreiss_executor", "auto", describe("Where Kreiss constants are computed, never in the callback: "
                                              "auto (nothing until the first is due; a thread while they take "
                                              "under 2% of the time, then a worker process), process (a worker "
                                              "process from the start: uses a second core, keeps the callback's "
                                              "latency, about 40 MB) or thread (one process; its Python work "
                                              "shares the GIL with the callback).",
                                              additional_constraints=" | ".join(KREISS_EXECUTORS),
                                              read_only=True))
        P("action_diagnostics", True, describe("Compute the action-Jacobian radius and manifold gap per step."))
        P("chatter_window", 40, describe("Reversal opportunities in report.chatter's window (sign reversals of the "
                                         "executed action's change; salsa_ros.runtime.chatter).",
                                         imin=1, imax=100000, read_only=True))
        P("chatter_deadband", 0.1, describe("Action changes at or below this share of the action half-range are no "
                                            "change for report.chatter.", fmin=0.0, fmax=10.0, read_only=True))
        P("chatter_warn", math.nan, describe("Diagnostics WARN while report.chatter exceeds this share (NaN: never; "
                                             "calibrate per model, e.g. 0.75 for pendulum_h3.npz).", read_only=True))
        P("max_message_size", 4096, describe("Input vectors with more elements are rejected (too_large) before "
                                             "they are copied.", imin=1, imax=10000000, read_only=True))
        P("observation_low", Parameter.Type.DOUBLE_ARRAY,
          describe("Plausible range of s_t: lower bound per dimension (.inf / -.inf: none); observations "
                   "outside it are rejected as out_of_range (a sensor fault, not instability). Unset: no check.",
                   read_only=True))
        P("observation_high", Parameter.Type.DOUBLE_ARRAY,
          describe("Plausible range of s_t: upper bound per dimension (see observation_low).", read_only=True))
        P("marker_rate", 5.0, describe("Rate of the eigenvalue MarkerArray (I + A_t against the unit circle), Hz; "
                                       "0: off.", fmin=0.0, fmax=100.0, read_only=True))
        P("publish_set", "lean", describe("Per-observation topics: lean (for 1 kHz loops: spectral_radius and report "
                                          "every evaluation, at_risk when it changes -- transient-local, so a late "
                                          "subscriber still gets the current flag --, no eig_imag: the report "
                                          "carries the eigenvalues) or full (also eig_imag and at_risk every "
                                          "evaluation).", additional_constraints="lean | full", read_only=True))
        P("marker_frame_id", "", describe("frame_id of the eigenvalue markers (x: Re, y: Im). '': the last "
                                          "observation's header.frame_id (types with a header), else 'map' "
                                          "(RViz's default fixed frame: shown with no TF at all). A frame of "
                                          "your TF tree (e.g. base_link) puts the plot on the robot.",
                                          read_only=True))
        P("pair_timeout", 0.5, describe("Tagged inputs: how long an observation that arrived before its previous "
                                        "step's action waits for it (s); later observations wait behind it, in "
                                        "order, and a later action of the controller ends the wait (the awaited "
                                        "one is lost). Then it is evaluated with the latest action and counted "
                                        "as prev_action_mismatch.", fmin=0.0, fmax=60.0, read_only=True))
        P("forecast_plant", "", describe("Danger forecast (issue 27): plant model file from salsa-fit-plant; '' = no "
                                         "forecast (report.forecast_* stay NaN). Detector 'danger' needs it.",
                                         read_only=True))
        P("forecast_safe_set", "", describe("Safe set of the forecast: a preset (pendulum, cartpole) or "
                                            "constraints 'obs[i] in [lo, hi]; angle(c, s) in [lo, hi]; ...' "
                                            "(docs/danger.md).", read_only=True))
        P("forecast_horizon", 25, describe("Forecast horizon, steps.", imin=1, imax=1000, read_only=True))
        P("forecast_members", 8, describe("Forecast members (noise samples; member 0 noise-free).", imin=1,
                                          imax=4096, read_only=True))
        P("forecast_greybox_window", 0, describe("Grey-box correction of the forecast's plant: its torque gain and "
                                                 "offset identified online over this many steps (with their "
                                                 "uncertainty in the members); 0 = the nominal plant alone.",
                                                 imin=0, imax=100000, read_only=True))
        P("forecast_hold_window", 0, describe("Held sensor readings in the forecast: a reading that repeats the "
                                              "last bit for bit is held, so the forecast rolls the plant from "
                                              "the dead-reckoned state and its policy reads held values on this "
                                              "many steps' refresh pattern; 0 = every reading taken as fresh.",
                                              imin=0, imax=10000, read_only=True))
        P("forecast_every", 1, describe("Forecast at every N-th observation of an episode, held in between.",
                                        imin=1, imax=100000, read_only=True))
        P("diagnostics_rate", 1.0, describe("/diagnostics publication rate, Hz.", fmin=0.01, fmax=100.0))
        P("min_evaluated_share", 0.99, describe("WARN when fewer than this share of the observations offered "
                                                "over throughput_window were evaluated (the rest dropped before "
                                                "the callback, rejected or waiting): the monitor is overloaded "
                                                "or the stream is lossy. 0: off.", fmin=0.0, fmax=1.0))
        P("throughput_window", 5.0, describe("Window of min_evaluated_share, s (steady clock).",
                                             fmin=0.1, fmax=3600.0, read_only=True))
        P("expected_publishers", 1, describe("WARN when more publishers than this write observation_topic or "
                                             "action_topic (a second controller on the action topic corrupts "
                                             "a_{t-1}); checked in the graph at each diagnostics tick. 0: off.",
                                             imin=0, imax=1000))
        P("stale_timeout", 2.0, describe("Seconds without an observation before diagnostics turn WARN 'inputs stale'.",
                                         fmin=0.01, fmax=3600.0))
        P("executor", "single", describe("Executor: single (SingleThreadedExecutor) or events "
                                         "(rclpy.experimental.EventsExecutor).", read_only=True,
                                         additional_constraints="single | events"))
        P("record_path", "", describe("Record s_t, a_t, reports and episode events to this MCAP file (*.mcap) "
                                      "or rosbag2 bag directory (other names); '' = off.", read_only=True))
        P("dt", 0.0, describe("Seconds of the system per step (the sim's env dt, your control period), written "
                              "into the recording for salsa-analyze; 0: unknown (it then counts steps, never the "
                              "wall-clock spacing).", fmin=0.0, fmax=3600.0, read_only=True))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.executor_kind = g("executor")
        if self.executor_kind not in ("single", "events"):
            raise StartupError(f"executor must be 'single' or 'events', got {self.executor_kind!r}")
        if g("kreiss_executor") not in KREISS_EXECUTORS:  # here, for a one-line error before anything starts
            raise StartupError(f"kreiss_executor must be one of {' | '.join(KREISS_EXECUTORS)}, "
                               f"got {g('kreiss_executor')!r}")
        self._pending_core = None
        self.inactive_dropped = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

    def _endpoints(self) -> dict:
        return {"publisher": list(self.publishers), "subscription": list(self.subscriptions),
                "timer": list(self.timers), "service": list(self.services)}

    def _setup(self) -> None:
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        before = {k: {id(x) for x in v} for k, v in self._endpoints().items()}
        check_topic_names(self, ("observation_topic", "action_topic", "episode_topic", "output_prefix"))
        model = load_model_from_parameters(self)
        self._obs_range = self._observation_range(model.obs_dim)
        self.core = self._make_core(model, {})
        self._stream_state_reset()
        # a fresh profile per endpoint: rclpy applies qos_overrides to the profile object in place
        in_qos = lambda: qos(g("qos_reliability"), g("qos_depth"))  # noqa: E731
        out_qos = lambda: qos("reliable", g("qos_depth"))  # noqa: E731
        ov = qos_overrides()
        events = lambda src: SubscriptionEventCallbacks(  # noqa: E731
            message_lost=lambda info: self._lost[src].update(info.total_count),
            incompatible_qos=lambda info: self._on_incompatible_qos(src, info))
        pre = g("output_prefix").rstrip("/")
        self.pub_rho = self.create_publisher(Float64, f"{pre}/spectral_radius", out_qos(), qos_overriding_options=ov)
        self.pub_imag = self.create_publisher(Float64MultiArray, f"{pre}/eig_imag", out_qos(),
                                              qos_overriding_options=ov)
        self.pub_risk = self.create_publisher(Bool, f"{pre}/at_risk", qos("reliable", 1, "transient_local"),
                                              qos_overriding_options=ov)
        from salsa_msgs.msg import EpisodeEvent, StabilityReport
        self._Report = StabilityReport
        self.pub_report = self.create_publisher(StabilityReport, f"{pre}/report", out_qos(), qos_overriding_options=ov)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos("reliable", 10))
        from salsa_ros.ros.nodes.inputs import make_extractor
        obs_cls, self._obs_vec = make_extractor(g("observation_type"), g("observation_fields"))
        act_cls, self._act_vec = make_extractor(g("action_type"), g("action_fields"))
        # step tags: in Float64MultiArray layouts, or the episode/step fields of salsa_msgs Observation/Action
        tagged = ("Float64MultiArray", "Observation", "Action")
        self._obs_tagged = obs_cls.__name__ in tagged
        self._act_tagged = act_cls.__name__ in tagged
        self._obs_stamped = "header" in obs_cls.get_fields_and_field_types()
        self._subs = {
            "observation": self.create_subscription(obs_cls, g("observation_topic"), self._on_observation, in_qos(),
                                                    qos_overriding_options=ov, event_callbacks=events("observation")),
            "action": self.create_subscription(act_cls, g("action_topic"), self._on_action, in_qos(),
                                               qos_overriding_options=ov, event_callbacks=events("action")),
            # volatile: matches volatile and transient-local event publishers alike (the sim's is transient-local)
            "episode": self.create_subscription(EpisodeEvent, g("episode_topic"), self._on_episode,
                                                qos("reliable", g("qos_depth")), qos_overriding_options=ov,
                                                event_callbacks=events("episode"))}
        self._share = ShareWindow(g("throughput_window"))
        # /clock going back (use_sim_time: a replayed bag looped, a restarted sim): pairing state is forgotten
        from rclpy.duration import Duration
        from rclpy.clock import JumpThreshold
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=False),
            post_callback=self._on_clock_jump)
        self._steady = steady_clock()  # timers and staleness: a frozen /clock (use_sim_time) must not stop them
        self._diag_timer = self.create_timer(1.0 / g("diagnostics_rate"), self._publish_diagnostics,
                                             clock=self._steady)
        from std_srvs.srv import Trigger
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.pub_markers = None
        self._marker_seq = 0
        if g("marker_rate") > 0:
            from visualization_msgs.msg import MarkerArray
            self.pub_markers = self.create_publisher(MarkerArray, f"{pre}/eigenvalue_markers", qos("reliable", 1),
                                                     qos_overriding_options=ov)
            self.create_timer(1.0 / g("marker_rate"), self._publish_markers, clock=self._steady)
        self._duplicate_name = ""
        self.recorder = None
        self.recording_error = ""
        if g("record_path"):
            from salsa_ros.ros.recording import RecordingError, RunRecorder, free_path
            path = free_path(g("record_path"))  # an existing bag is never overwritten: a new name instead
            try:
                self.recorder = RunRecorder(
                    path, topics={k: self.resolve_topic_name(v) for k, v in (
                        ("observation", g("observation_topic")), ("action", g("action_topic")),
                        ("spectral_radius", f"{pre}/spectral_radius"), ("report", f"{pre}/report"),
                        ("episode", g("episode_topic")))},
                    metadata={"model_id": model.model_id, "env_id": str(model.metadata.get("env_id")),
                              "model_file": g("model_file"), "dt": repr(g("dt")) if g("dt") > 0 else ""},
                    qos_depth=g("qos_depth"))
            except (RecordingError, OSError) as e:
                raise StartupError(f"cannot record to {path}: {getattr(e, 'strerror', None) or e}") from None
            except ImportError as e:  # the recording extra is optional: a one-line error, not a traceback
                raise StartupError(f"record_path needs the mcap and mcap-ros2-support packages (pip install "
                                   f"mcap mcap-ros2-support; rosbags for bag directories): {e}") from None
            if str(path) != g("record_path"):
                self.get_logger().warning(f"record_path {g('record_path')} exists; recording to {path}")
        self._rho_msg, self._risk_msg = Float64(), Bool()
        self._imag_msg = Float64MultiArray()
        self._imag_len = -1
        self._report_msg_obj = StabilityReport()
        if g("publish_set") not in ("lean", "full"):
            raise StartupError(f"publish_set must be 'lean' or 'full', got {g('publish_set')!r}")
        self._full_set = g("publish_set") == "full"
        self._risk_sent = False
        self._packer = None  # ReportPacker once the first report read back right from its bytes; False: typed
        # One pass per observation (runtime/pipeline.py): the fast topics go out at once, the
        # report when its Kreiss constant is back from the Kreiss thread or process (in order); held reports are
        # flushed by the next observation or by this timer, which runs only while something is held.
        self.pipeline = MonitorPipeline(self.core, on_fast=self._publish_fast_guarded, on_report=self._emit,
                                        on_action=self._record_action, pair_timeout=g("pair_timeout"),
                                        kreiss_executor=g("kreiss_executor"), on_episode=self._record_episode)
        self._flush_timer = self.create_timer(_FLUSH_PERIOD_S, self._on_flush_timer, clock=self._steady)
        self._flush_timer.cancel()
        self._last_level = None
        self._owned = {k: [x for x in v if id(x) not in before[k]] for k, v in self._endpoints().items()}
        self.get_logger().info(f"monitoring model {model.model_id} ({model.metadata.get('env_id')}, "
                               f"obs_dim={model.obs_dim}, action_dim={model.action_dim}, h={model.latent_dim}) "
                               f"on {g('observation_topic')} / {g('action_topic')}, detector {g('detector')}")

    # --- parameters -----------------------------------------------------------------------------------------
    def _risk_config(self, new: dict) -> RiskConfig:
        v = lambda n: new[n] if n in new else self.get_parameter(n).value  # noqa: E731
        return RiskConfig(float(v("raise_threshold")), float(v("clear_threshold")),
                          int(v("raise_steps")), int(v("clear_steps")))

    def _observation_range(self, obs_dim: int):
        """(low, high) from observation_low/high, or None when both are unset."""
        names = ("observation_low", "observation_high")
        low, high = (self.get_parameter_or(n, Parameter(n, value=None)).value for n in names)
        if low is None and high is None:
            return None
        low, high = list(low or []), list(high or [])
        if len(low) != obs_dim or len(high) != obs_dim:
            raise StartupError(f"observation_low/high need {obs_dim} values each (the model's obs_dim), "
                               f"got {len(low)} and {len(high)}")
        return low, high

    def _make_core(self, model, new: dict) -> StabilityMonitor:
        """Build a StabilityMonitor of ``model`` with the current parameters updated by ``new``; raise on a bad one."""
        v = lambda n: new[n] if n in new else self.get_parameter(n).value  # noqa: E731
        forecaster = None
        if v("forecast_plant"):
            from salsa_ros.runtime.forecast import load_forecaster
            if not v("forecast_safe_set"):
                raise StartupError("forecast_plant is set but forecast_safe_set is empty (a preset such as "
                                   "pendulum, or constraints; docs/danger.md)")
            forecaster = load_forecaster(model, v("forecast_plant"), v("forecast_safe_set"), v("forecast_horizon"),
                                         v("forecast_members"), greybox_window=v("forecast_greybox_window"),
                                         hold_window=v("forecast_hold_window"))
        return StabilityMonitor(model, self._risk_config(new), kreiss_every=v("kreiss_every"),
                                detector=v("detector"), stale_timeout=v("stale_timeout"),
                                action_diagnostics=v("action_diagnostics"),
                                calibration_file=v("calibration_file") or None,
                                forecaster=forecaster, forecast_every=v("forecast_every"),
                                max_message_size=v("max_message_size"), observation_range=self._obs_range,
                                chatter_window=v("chatter_window"), chatter_warn=v("chatter_warn"),
                                chatter_deadband=v("chatter_deadband"))

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate only (rclpy: no side effects here); _on_parameters_set applies what passed."""
        new = {p.name: p.value for p in params if p.name in _RUNTIME}
        self._pending_core = None
        if self.core is None:  # a managed monitor not configured yet: configure reads and checks them
            return SetParametersResult(successful=True)
        if "model_file" in {p.name for p in params}:
            path = next(p.value for p in params if p.name == "model_file")
            try:
                from salsa_ros.runtime.model_file import load_model
                model = load_model(path, expected_obs_dim=self.core.obs_dim, expected_action_dim=self.core.action_dim)
                self._pending_core = self._make_core(model, new)
            except Exception as e:  # noqa: BLE001 - ModelFileError, a calibration made for another model, ...
                return SetParametersResult(successful=False, reason=f"model_file {path!r} refused: {e}")
            return SetParametersResult(successful=True)
        if not new:
            return SetParametersResult(successful=True)
        try:
            cfg = self._risk_config(new)
            cfg.validate()
            StabilityMonitor._check_kreiss_every(new.get("kreiss_every", 0))
            StabilityMonitor._check_stale_timeout(new.get("stale_timeout", 1.0))
            if new.get("detector", self.core.detector.name) != self.core.detector.name:
                self._make_core(self.core.model, new)  # builds (and so checks) the detector and its calibration
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        if self.core is None:
            return
        names = {p.name for p in params}
        if self._pending_core is not None:
            core, self._pending_core = self._pending_core, None
            self.pipeline.flush(wait=0.5)  # reports of the old model go out first
            old = self.core.model_id
            self.core = self.pipeline.monitor = core
            self._risk_sent = False
            self.get_logger().info(f"model_file {self.get_parameter('model_file').value}: now monitoring model "
                                   f"{core.model_id} (was {old})")
            return
        new = {p.name: p.value for p in params if p.name in _RUNTIME}
        if not new:
            return
        self.core.reconfigure(risk_config=self._risk_config({}), kreiss_every=new.get("kreiss_every"),
                              detector=new.get("detector"), stale_timeout=new.get("stale_timeout"),
                              action_diagnostics=new.get("action_diagnostics"))
        if "diagnostics_rate" in names:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(1.0 / float(new["diagnostics_rate"]), self._publish_diagnostics,
                                                 clock=self._steady)
        self.get_logger().info("reconfigured: " + ", ".join(f"{k}={v}" for k, v in sorted(new.items())))

    def _on_reset(self, request, response):
        self.pipeline.flush(wait=0.5)
        self.core.reset()
        self._stream_state_reset()
        self._risk_msg.data = False  # the latched flag: a late subscriber must not get the old at_risk True
        self.pub_risk.publish(self._risk_msg)
        self._risk_sent = False  # the detector restarted: its flag goes out with the next evaluation
        response.success, response.message = True, "a_{t-1}, detector state and counters reset"
        self.get_logger().info("reset by service call")
        return response

    def _stream_state_reset(self) -> None:
        """Counters of the input streams kept by the node (the core keeps the rest): at setup and ~/reset."""
        self._taken = {k: 0 for k in _STREAMS}  # messages that reached the callbacks
        self._inactive = {k: 0 for k in _STREAMS}
        self._gaps = {k: SequenceGaps() for k in _STREAMS}
        if getattr(self, "_lost", None) is None or self.pipeline is None:  # a fresh subscription: a fresh total
            self._lost = {k: LostEvents() for k in (*_STREAMS, "episode")}
        for lost in self._lost.values():  # ~/reset: the event's running total stays the baseline
            lost.lost = lost.ignored = 0
        if self.core is None or not hasattr(self, "_incompatible"):  # kept by ~/reset: the publisher is still there
            self._incompatible = {}
        self._last_stamp_ns = None
        self._obs_frame = ""
        self.stamps_backwards = 0
        self.clock_jumps_back = 0
        if getattr(self, "_share", None) is not None:
            self._share.clear()

    def _on_incompatible_qos(self, source: str, info) -> None:
        from rclpy.qos import qos_policy_name_from_kind
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        self._incompatible[source] = (int(info.total_count), policy)
        self.get_logger().warning(f"{source} topic: {info.total_count} publisher(s) offer QoS incompatible with "
                                  f"this subscription ({policy}); nothing from them is received")

    def _on_clock_jump(self, jump) -> None:
        if jump.delta.nanoseconds >= 0 or self.core is None:
            return
        self.clock_jumps_back += 1
        self.pipeline.flush(wait=0.0)
        self.core.reset_pairing()
        self._last_stamp_ns = None
        self.get_logger().warning(f"ROS time jumped back by {-jump.delta.nanoseconds / 1e9:.3f} s: pairing state "
                                  f"reset ({self.clock_jumps_back} jump(s) back so far)")

    # --- callbacks ---------------------------------------------------------------------------------------------
    def _on_observation(self, msg: Float64MultiArray, info) -> None:
        self._taken["observation"] += 1
        self._gaps["observation"].update(info.get("publication_sequence_number"))
        if not self.evaluating:
            self.inactive_dropped += 1
            self._inactive["observation"] += 1
            return
        stamp = self._observation_stamp(msg)
        if self._obs_stamped:
            self._obs_frame = msg.header.frame_id  # the markers' default frame
        try:
            vec = self._obs_vec(msg)
        except InputPathError as e:
            return self._rejected(self.core.reject("observation", WRONG_LENGTH, str(e)))
        tag = msg_tag(msg) if self._obs_tagged else None
        r = self.pipeline.observation(vec, time.monotonic(), tag, (stamp, vec, self._label(msg, tag)))
        if isinstance(r, Rejection):
            return self._rejected(r)
        if (self.pipeline.held or self.pipeline.waiting) and self._flush_timer.is_canceled():
            self._flush_timer.reset()

    def _observation_stamp(self, msg):
        """Return the report's header stamp: the observation's own for stamped types, else ROS time on receipt.

        A stamp earlier than the last one (a replay, a restarted driver) is counted and resets the
        pairing state, as tf2 clears its buffer when time goes back.
        """
        from rclpy.time import Time
        ns = stamp_ns(msg) if self._obs_stamped else None
        if ns is None:
            return self.get_clock().now()  # ROS time (sim time with use_sim_time)
        if self._last_stamp_ns is not None and ns < self._last_stamp_ns:
            self.stamps_backwards += 1
            self.pipeline.flush(wait=0.0)
            self.core.reset_pairing()
            self.get_logger().warning(f"observation stamp went back by {(self._last_stamp_ns - ns) / 1e9:.3f} s: "
                                      f"pairing state reset ({self.stamps_backwards} so far)",
                                      throttle_duration_sec=5.0)
        self._last_stamp_ns = ns
        return Time(nanoseconds=ns, clock_type=self.get_clock().clock_type)

    def _publish_fast_guarded(self, r) -> None:
        """Publish the fast topics; after SIGINT shut the context down (inside this very callback) go on.

        Otherwise the exception would leave the pipeline between evaluating s_t and handing out its report:
        evaluated, counted, never recorded (one per shutdown under load).
        """
        try:
            self._publish_fast(r)
        except Exception:  # noqa: BLE001 - RCLError / InvalidHandle after the context shut down
            if self.context.ok() and not self._closing:
                raise

    def _publish_fast(self, r) -> None:
        if r.risk_changed:
            text = (f"{r.detector} score {r.risk_score:.4g} (rho(I+A) {r.spectral_radius:.4f}, {r.regime}) "
                    f"at evaluation {r.seq}")
            if r.at_risk:  # rclpy: one severity per call site
                self.get_logger().warning("at_risk RAISED: " + text)
            else:
                self.get_logger().info("at_risk cleared: " + text)
        if self._packer:  # CDR bytes: rclpy's typed publish converts the message first
            self.pub_rho.publish(_FLOAT64_CDR.pack(ENCAPSULATION, r.spectral_radius))
        else:
            self._rho_msg.data = r.spectral_radius
            self.pub_rho.publish(self._rho_msg)
        if self._full_set:
            imag = r.eigenvalues.imag
            if imag.size != self._imag_len:
                fill_array(self._imag_msg, imag, "eig_imag")
                self._imag_len = imag.size
            else:
                self._imag_msg.data = as_array(imag)
            self.pub_imag.publish(self._imag_msg)
        if self._full_set or r.risk_changed or not self._risk_sent:  # lean: on change (transient-local)
            self._risk_msg.data = r.at_risk
            self.pub_risk.publish(self._risk_msg)
            self._risk_sent = True

    def _on_flush_timer(self) -> None:
        if not self.pipeline.flush() and not self.pipeline.waiting:
            self._flush_timer.cancel()

    @staticmethod
    def _label(msg, tag=None) -> str:
        """Return the step-tag label recorded with a vector: the multiarray's own, or one made from the tag."""
        layout = getattr(msg, "layout", None)
        if layout is not None:
            return layout.dim[0].label if layout.dim else ""
        return make_tag(*tag) if tag is not None else ""

    def _emit(self, r, context) -> None:
        """Publish the report of one evaluation (and record the step)."""
        stamp, vec, label = context
        self.reports_emitted += 1
        if self.recorder is not None:  # first: at shutdown publishing may fail, the recording must not
            self._record(lambda rec: (rec.observation(stamp.nanoseconds, vec, label=label),
                                      rec.report(stamp.nanoseconds, r)))  # report also writes spectral_radius
        try:  # at shutdown the context may be gone: one failed publish must not cost the reports behind it
            self.pub_report.publish(self._report_out(r, stamp))
        except Exception:  # noqa: BLE001 - RCLError / InvalidHandle after the context shut down
            if self.context.ok() and not self._closing:
                raise

    def _report_out(self, r, stamp):
        """Return the report to publish: CDR bytes (one struct.pack) once the first read back as the typed one."""
        if self._packer is None:
            from rclpy.serialization import deserialize_message
            from salsa_ros.runtime.report_cdr import ReportPacker, same_message
            packer = ReportPacker()
            back = deserialize_message(packer.pack(r, stamp.nanoseconds), self._Report)
            self._packer = packer if same_message(back, self._report_msg(r, stamp.to_msg())) else False
            if not self._packer:
                self.get_logger().warning("packed StabilityReport bytes do not read back as the typed message with "
                                          "this middleware: publishing typed messages (slower)")
        if self._packer:
            return self._packer.pack(r, stamp.nanoseconds)
        return self._report_msg(r, stamp.to_msg())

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
        for name, is_array in _REPORT_COPY:  # every field of the schema table, from the Report's attribute
            v = getattr(r, name)
            setattr(m, name, as_array(v) if is_array else v)
        return m

    def _on_action(self, msg: Float64MultiArray, info) -> None:
        self._taken["action"] += 1
        self._gaps["action"].update(info.get("publication_sequence_number"))
        if not self.evaluating:
            self.inactive_dropped += 1
            self._inactive["action"] += 1
            return
        try:
            vec = self._act_vec(msg)
        except InputPathError as e:
            return self._rejected(self.core.reject("action", WRONG_LENGTH, str(e)))
        tag = msg_tag(msg) if self._act_tagged else None
        r = self.pipeline.action(vec, time.monotonic(), tag, (vec, self._label(msg, tag)))
        if isinstance(r, Rejection):
            self._rejected(r)

    def _record_action(self, result, context) -> None:
        """Record an accepted action before the observation that waited for it is evaluated."""
        if self.recorder is not None:
            vec, label = context
            now = self.get_clock().now().nanoseconds
            self._record(lambda rec: rec.action(now, vec, label=label))

    def _on_episode(self, msg) -> None:
        if not self.evaluating:
            self.inactive_dropped += 1
            return
        now = self.get_clock().now().nanoseconds
        r = self.pipeline.episode_event(msg.event, msg.episode, msg.step, (now, msg))
        if isinstance(r, Rejection):
            return self._rejected(r)  # counted and shown in diagnostics; never reaches the recorder

    def _record_episode(self, result, context) -> None:
        """Record an episode event once applied (after the observations that came before it)."""
        if self.recorder is not None:
            now, msg = context
            self._record(lambda rec: rec.episode_event(now, int(msg.event), int(msg.episode), int(msg.step),
                                                       float(msg.episode_return), int(msg.seed)))

    def _teardown(self) -> None:
        if getattr(self, "_jump_handle", None) is not None:
            self._jump_handle.unregister()
            self._jump_handle = None
        if self.pipeline is not None:
            held = self.pipeline.held
            self._closing = True
            fast = self.pipeline.on_fast
            self.pipeline.on_fast = lambda r: self._shutdown_safe(fast, r)
            try:  # held reports: wait briefly for their Kreiss constants, then publish / record them
                self.pipeline.close()  # before the recording closes: what it hands out is recorded too
            except Exception:  # noqa: BLE001 - e.g. publishing after the context shut down
                pass
            self.pipeline = None
            self.get_logger().info(f"stopped: {self.core.counts['observations_accepted']} observations evaluated, "
                                   f"{self.reports_emitted} reports handed out, {held} of them held for a Kreiss "
                                   f"constant at shutdown")
        if self.recorder is not None:
            try:
                self.recorder.close()  # finish the MCAP file (and metadata.yaml) before exit
            except Exception as e:  # noqa: BLE001 - e.g. the disk filled up: report, exit cleanly
                self.get_logger().error(f"closing the recording failed: {e}")
            self.recorder = None
        for kind, items in getattr(self, "_owned", {}).items():
            for x in items:
                getattr(self, f"destroy_{kind}")(x)
        self._owned = {}
        self.core = None

    @staticmethod
    def _shutdown_safe(fn, *args) -> None:
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - publishing after the context shut down; the recording goes on
            pass

    def _rejected(self, r: Rejection) -> None:
        if r.is_bad:
            self.get_logger().warning(f"rejected {r.source} ({r.kind}): {r.detail}; "
                                      f"{self.core.bad_input_count} rejected so far", throttle_duration_sec=5.0)

    # --- diagnostics -------------------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        if self.recorder is not None:  # a quiet spell must not keep the last chunk in memory only
            self._record(lambda rec: rec.flush_if_due())
        now = self.get_clock().now()
        h = self.core.status(time.monotonic())  # staleness on the steady clock the core's stamps use
        level, message, values = h.level, h.message, list(h.values)
        # STALE is the aggregator's word for a status that stopped arriving (this monitor dead); inputs that
        # stopped are a WARN of a monitor that is alive, so the two stay apart (diagnostic_aggregator)
        values.append(("inputs_stale", str(level == STALE)))
        if level == STALE:
            level, message = WARN, f"inputs stale: {message}"
        if not self.evaluating:
            message = f"inactive (lifecycle): not evaluating, {self.inactive_dropped} messages ignored; {message}"
        values.append(("inactive_ignored", str(self.inactive_dropped)))
        level, message = self._stream_health(level, message, values)
        w = self.pipeline.worker if self.pipeline is not None else None
        values.append(("kreiss_executor", (w.kind or "none started") if w is not None else "none"))
        if getattr(self, "recording_error", ""):
            level = max(level, 1)
            message += f"; recording stopped ({self.recording_error})"
            values.append(("recording_error", self.recording_error))
        dup = self._check_duplicate_name()
        if dup:
            level = max(level, 2)
            message = f"{dup}; {message}"
            values.append(("duplicate_node_name", dup))
        name = f"{self.get_fully_qualified_name().lstrip('/')}: SALSA stability"  # aggregators: '/' splits paths
        st = DiagnosticStatus(level=bytes([level]), name=name,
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

    def _stream_health(self, level: int, message: str, values: list):
        """Counters that reconcile, the evaluated share, extra publishers and incompatible QoS: (level, message).

        Per stream: taken (reached the callback) = received by the core + waiting + inactive_ignored;
        offered = taken + dropped (gaps in the publishers' sequence numbers: never reached the callback);
        for observations, received = accepted (evaluated) + rejected + duplicates, so ``unaccounted`` is 0.
        """
        c, rej = self.core.counts, self.core.rejections
        waiting = sum(1 for k, *_ in self.pipeline._waiting if k == "obs")
        warnings = []
        for src in _STREAMS:
            dropped = max(self._gaps[src].dropped, self._lost[src].lost)  # the same loss may show in both
            values += [(f"{src}s_taken", str(self._taken[src])), (f"{src}s_dropped", str(dropped)),
                       (f"{src}s_offered", str(self._taken[src] + dropped))]
        obs_rejected = sum(rej["observation"].values())
        inactive = self._inactive["observation"]
        accounted = c["observations_accepted"] + obs_rejected + c["duplicates"] + waiting + inactive
        unaccounted = self._taken["observation"] - accounted
        values += [("observations_waiting", str(waiting)), ("observations_rejected", str(obs_rejected)),
                   ("observations_unaccounted", str(unaccounted)),
                   ("input_messages_lost", str(sum(x.lost for x in self._lost.values()))),
                   ("input_lost_events_ignored", str(sum(x.ignored for x in self._lost.values()))),
                   ("observation_stamps_backwards", str(self.stamps_backwards)),
                   ("clock_jumps_back", str(self.clock_jumps_back))]
        # evaluated share over the window: duplicates are not offered work (a re-published s_0, a replay)
        offered = (self._taken["observation"] + max(self._gaps["observation"].dropped, self._lost["observation"].lost)
                   - c["duplicates"] - self._inactive["observation"])
        win = self._share.update(time.monotonic(), offered, c["observations_accepted"])
        share = math.nan if win is None else win[0] / win[1]
        values.append(("evaluated_share", f"{share:.4f}"))
        threshold = self.get_parameter("min_evaluated_share").value
        if self.evaluating and win is not None and share < threshold:
            warnings.append(f"evaluated {win[0]} of {win[1]} observations offered in the last "
                            f"{self._share.window:g} s ({100 * share:.1f}% < {100 * threshold:g}%): "
                            f"{self._gaps['observation'].dropped} dropped before the callback so far, "
                            f"{obs_rejected} rejected, {waiting} waiting")
        # steps the step tags show never arrived (lost on the way, an episode whose start never came): never
        # evaluated, so a level and not only the counter, for a throughput window after the count last grew
        missed, now_s = c["observations_missed"], time.monotonic()
        last = getattr(self, "_missed_seen", (0, -math.inf))
        if missed != last[0]:
            self._missed_seen = last = (missed, now_s if missed > last[0] else last[1])
        if self.evaluating and missed > 0 and now_s - last[1] < self._share.window:
            warnings.append(f"{missed} observation step(s) never arrived (gaps in the step tags): not evaluated")
        expected = self.get_parameter("expected_publishers").value
        for src in _STREAMS:
            topic = self._subs[src].topic_name
            infos = self.get_publishers_info_by_topic(topic)
            self._gaps[src].counting = len(infos) <= 1  # interleaved writers' sequence numbers are not gaps
            values.append((f"{src}_publishers", str(len(infos))))
            if expected and len(infos) > expected:
                names = ", ".join(sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}))
                warnings.append(f"{len(infos)} publishers write {topic} (expected_publishers {expected}): {names}")
            bad = self._incompatible_publishers(src, infos)
            values.append((f"{src}_incompatible_qos", str(bad[0]) if bad else "0"))
            if bad:
                warnings.append(f"{bad[0]} publisher(s) on {topic} offer QoS incompatible with the monitor's "
                                f"subscription ({bad[1]}): not received")
        if warnings:
            level = max(level, 1)
            message = "; ".join(warnings) + "; " + message
        return level, message

    def _incompatible_publishers(self, source: str, infos):
        """(how many, policy) of the publishers in ``infos`` the subscription cannot hear, once rmw has said so.

        The incompatible-QoS event says when one appears; the graph says whether it is still there.
        """
        if source not in self._incompatible:
            return None
        from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
        sub = self._subs[source].qos_profile
        n = sum(1 for i in infos
                if (sub.reliability == ReliabilityPolicy.RELIABLE and i.qos_profile.reliability
                    == ReliabilityPolicy.BEST_EFFORT)
                or (sub.durability == DurabilityPolicy.TRANSIENT_LOCAL and i.qos_profile.durability
                    == DurabilityPolicy.VOLATILE))
        return (n, self._incompatible[source][1]) if n else None

    def _check_duplicate_name(self) -> str:
        """Detect another node with this fully qualified name in the graph.

        Its parameters, services and diagnostics would be confused with ours.
        Checked at every diagnostics tick (discovery takes a moment).
        """
        me = (self.get_name(), self.get_namespace())
        n = sum(1 for x in self.get_node_names_and_namespaces() if tuple(x) == me)
        if n <= 1:
            return ""
        text = (f"{n} nodes are named {self.get_fully_qualified_name()}: start each monitor with its own name "
                f"or namespace (-r __node:=NAME or -r __ns:=/ROBOT)")
        if text != self._duplicate_name:
            self.get_logger().error(text)
        self._duplicate_name = text
        return text

    def _publish_markers(self) -> None:
        r = self.core.last_report
        if r is None or r.seq == self._marker_seq:
            return
        self._marker_seq = r.seq
        # an unset frame: the inputs' own, else RViz's default fixed frame (no TF is published for the plane)
        frame = self.get_parameter("marker_frame_id").value or self._obs_frame or "map"
        self.pub_markers.publish(eigenvalue_markers(r.eigenvalues, frame, self.get_clock().now().to_msg(),
                                                    r.spectral_radius))


class MonitorNode(MonitorBase, Node):
    """The plain monitor: configured and evaluating from construction to shutdown."""

    def __init__(self, node_name: str = "monitor"):
        Node.__init__(self, node_name)
        self._declare_parameters()
        self._setup()

    def destroy_node(self):
        self._teardown()
        super().destroy_node()


def eigenvalue_markers(eigenvalues, frame_id: str, stamp, rho: float = math.nan):
    """Build the eigenvalue plot as a visualization_msgs/MarkerArray.

    The unit circle (id 0), the eigenvalues of I + A_t as spheres in the
    complex plane (id 1; x = Re, y = Im; red outside the circle, green inside)
    and a text label (id 2).
    """
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray
    ns = "salsa_eigenvalues"
    circle = Marker(ns=ns, id=0, type=Marker.LINE_STRIP, action=Marker.ADD, frame_locked=False)
    circle.scale.x = 0.01
    circle.color = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)
    circle.points = [Point(x=math.cos(2 * math.pi * k / 64), y=math.sin(2 * math.pi * k / 64)) for k in range(65)]
    circle.pose.orientation.w = 1.0
    eig = Marker(ns=ns, id=1, type=Marker.SPHERE_LIST, action=Marker.ADD)
    eig.scale.x = eig.scale.y = eig.scale.z = 0.06
    eig.pose.orientation.w = 1.0
    for lam in eigenvalues:
        eig.points.append(Point(x=float(lam.real), y=float(lam.imag)))
        outside = abs(lam) > 1.0
        eig.colors.append(ColorRGBA(r=1.0 if outside else 0.1, g=0.2 if outside else 0.8, b=0.1, a=1.0))
    text = Marker(ns=ns, id=2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, text=f"rho(I+A) = {rho:.4f}")
    text.pose.position.x, text.pose.position.y = 0.0, 1.25
    text.pose.orientation.w = 1.0
    text.scale.z = 0.12
    text.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    for m in (circle, eig, text):
        m.header.frame_id, m.header.stamp = frame_id, stamp
    return MarkerArray(markers=[circle, eig, text])


def main(args=None) -> int:
    return spin_main(MonitorNode, args, name="monitor")


if __name__ == "__main__":
    main_exit(main)
