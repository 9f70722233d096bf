# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Simulation node: any gymnasium environment on topics, with fault injection.

Publishes observations (``message_type`` multiarray: Float64MultiArray, first dimension labelled
with the step tag ``salsa:<episode>:<step>``; stamped: salsa_msgs/Observation with header, episode
and step), rewards (Float64) and episode events (salsa_msgs/EpisodeEvent: RESET, TERMINATED,
TRUNCATED with the return); subscribes to actions (Float64MultiArray, or salsa_msgs/Action).

Modes:

* ``lockstep``: one env step per action, so a run is deterministic for a
  deterministic controller. An action whose tag names another step is ignored
  (untagged actions are taken as they come). After each reset the first
  observation is re-published every ``republish_period`` s until the first
  action arrives, so late subscribers do not deadlock.
* ``realtime``: steps at ``rate_hz`` with the latest action held (zero-order
  hold; ``default_action`` until the first one of an episode).

Episode k is reset with seed ``seed + k``. Faults (salsa_ros.tools.faults) are set by
the ``fault_*`` parameters, at start or at runtime. With ``max_episodes`` > 0
the node exits 0 after that many episodes.
"""
from __future__ import annotations

import json
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64

from salsa_ros.tools.faults import FaultInjector, FaultSchedule
from salsa_ros.runtime.monitor_core import make_tag
from salsa_ros.ros.nodes import (StartupError, describe, loop_message, loop_types, main_exit, msg_tag, qos,
                                 qos_overrides, spin_main, steady_clock)

_FAULT_PARAMS = ("fault_zero_action", "fault_param_changes", "fault_action_gain", "fault_action_bias",
                 "fault_obs_noise_std", "fault_obs_hold", "fault_episodes")


def make_env(env_id: str, kwargs: dict):
    try:
        from salsa_ros.tools.envs import make_env as _make  # registers the salsa/ ids
    except ImportError:  # pragma: no cover - envs.py is optional for stock ids
        try:
            import gymnasium as gym
        except ImportError as e:  # one line, not a traceback (package.xml: python3-gymnasium-pip)
            raise StartupError(f"the sim needs gymnasium (pip install gymnasium): {e}") from None
        _make = gym.make
    return _make(env_id, **kwargs)


def set_env_params(env, params: dict) -> dict:
    try:
        from salsa_ros.tools.envs import set_env_params as _set
        return _set(env, **params)
    except ImportError:  # pragma: no cover
        for k, v in params.items():
            setattr(env.unwrapped, k, float(v))
        return params


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        P = self.declare_parameter
        P("env_id", "Pendulum-v1", describe("gymnasium environment id (salsa/ ids included).", read_only=True))
        P("env_kwargs", "{}", describe("JSON object of keyword arguments for gymnasium.make.", read_only=True))
        P("mode", "lockstep", describe("lockstep (one step per action) or realtime (fixed rate, zero-order hold).",
                                       additional_constraints="lockstep | realtime", read_only=True))
        P("rate_hz", 20.0, describe("Step rate in realtime mode, Hz.", fmin=0.1, fmax=10000.0, read_only=True))
        P("republish_period", 0.2, describe("Lockstep: re-publish the first observation of an episode this "
                                            "often (s) until the first action arrives.", fmin=0.001, fmax=60.0))
        P("seed", 0, describe("Episode k is reset with seed + k.", imin=0, imax=2**31 - 1, read_only=True))
        P("max_episodes", 0, describe("Exit with code 0 after this many episodes (0: run forever).",
                                      imin=0, imax=10**9, read_only=True))
        P("pace_on_report", "", describe("Lockstep: advance a step only once the monitor's report on it (salsa_msgs/"
                                         "StabilityReport on this topic, e.g. salsa/report) has come as well as the "
                                         "action, so a monitor slower than the controller evaluates and records every "
                                         "step; after report_timeout without it the step goes on and is counted. "
                                         "'' = pace on the controller alone.", read_only=True))
        P("report_timeout", 2.0, describe("pace_on_report: seconds to wait for a step's report.", fmin=0.01,
                                          fmax=3600.0, read_only=True))
        P("wait_for_subscribers", 0, describe("Start the first episode only once this many subscriptions are "
                                              "matched on the observation topic (0: at once). Its RESET event "
                                              "and first observation are not lost to late joiners then.",
                                              imin=0, imax=1000, read_only=True))
        P("default_action", [0.0], describe("Action held in realtime mode before the first action of an "
                                            "episode (one value broadcast, or one per dimension).", read_only=True))
        P("observation_topic", "salsa/observation", describe("Published observations.", read_only=True))
        P("action_topic", "salsa/action", describe("Subscribed actions.", read_only=True))
        P("executed_action_topic", "salsa/executed_action",
          describe("Published executed actions: what the plant applied after faults and clipping, same message "
                   "type and step tag as the action (the monitor's residual reads it; on a robot this is the "
                   "actuator feedback). '' = off.", read_only=True))
        P("true_observation_topic", "", describe(
            "Published ground truth, for benchmarks: the environment's observation before the sensor faults (noise, "
            "holds), same message type and step tag as observation_topic; what a fall is judged on when the "
            "published reading is stale. '' = off.", read_only=True))
        P("reward_topic", "salsa/reward", describe("Published rewards.", read_only=True))
        P("episode_topic", "salsa/episode", describe("Published episode events.", read_only=True))
        P("record_path", "", describe("Record s_t, the executed a_t and episode events to this MCAP file "
                                      "(*.mcap) or rosbag2 bag directory (other names); '' = off.",
                                      read_only=True))
        P("qos_depth", 10, describe("KEEP_LAST depth (reliable) of all topics. Episode events are also "
                                    "transient-local: a late subscriber asking for it gets the last qos_depth.",
                                    imin=1, imax=10000, read_only=True))
        P("message_type", "multiarray",
          describe("Observation/action messages: multiarray (std_msgs/Float64MultiArray, step tag in "
                   "layout.dim[0].label) or stamped (salsa_msgs/Observation and Action: header, episode, step, "
                   "data).", read_only=True, additional_constraints="multiarray | stamped"))
        P("finish_timeout", 10.0, describe("After max_episodes: wait at most this long (s) for every reliable "
                                           "subscriber to acknowledge the last messages before exiting.",
                                           fmin=0.0, fmax=3600.0, read_only=True))
        P("dt", 0.0, describe("Seconds per step, recorded with record_path and used for /clock; 0: the env's own "
                              "(dt, tau or a Box2D env's 1/FPS), else unknown.", fmin=0.0, fmax=3600.0,
                              read_only=True))
        P("publish_clock", False, describe("Publish the environment's time (steps x dt) on /clock "
                                           "(rosgraph_msgs/Clock), for nodes run with use_sim_time:=true.",
                                           read_only=True))
        P("fault_zero_action", "", describe("Zero-action intervals, 'START:END, ...' in steps ([start, end)).",
                                            additional_constraints="e.g. 120:160, 300:310"))
        P("fault_param_changes", "", describe("Physical parameter changes, 'NAME=VALUE@STEP, ...' "
                                              "(e.g. g=15.0@100 for gravity, m=1.5@100 for mass).",
                                              additional_constraints="e.g. g=15.0@100"))
        P("fault_action_gain", [1.0], describe("Executed action = gain * a + bias (1 or action_dim values).",
                                               dynamic_typing=True))
        P("fault_action_bias", [0.0], describe("See fault_action_gain.", dynamic_typing=True))
        P("fault_obs_noise_std", 0.0, describe("Std of Gaussian noise added to published observations.",
                                               fmin=0.0, fmax=1000.0))
        P("fault_obs_hold", "", describe("Held (frozen) sensor readings, 'HELD/PERIOD@STEP': from STEP on, in "
                                         "each PERIOD steps the observation is fresh at the first PERIOD-HELD "
                                         "and the last published one repeated bit for bit (noise included) at "
                                         "the other HELD ('' = none).", additional_constraints="e.g. 4/5@100"))
        P("fault_episodes", "", describe("Episode indices faults apply to: an int, a list of ints or "
                                         "'i, j, ...' ('' for every episode).", dynamic_typing=True))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.executor_kind = "single"
        self.mode = g("mode")
        if self.mode not in ("lockstep", "realtime"):
            raise StartupError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        try:
            kwargs = json.loads(g("env_kwargs") or "{}")
            if not isinstance(kwargs, dict):
                raise ValueError("not a JSON object")
        except ValueError as e:
            raise StartupError(f"env_kwargs must be a JSON object, got {g('env_kwargs')!r} ({e})") from None
        try:
            self.env = make_env(g("env_id"), kwargs)
        except Exception as e:  # gymnasium raises many kinds; one line is what the user needs
            raise StartupError(f"cannot make env {g('env_id')!r} with {kwargs}: {type(e).__name__}: {e}") from None
        space = self.env.action_space
        self.low = np.asarray(space.low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(space.high, dtype=np.float64).reshape(-1)
        self.action_dim = self.low.size
        self.action_shape = space.shape
        d = np.asarray(g("default_action"), dtype=np.float64).reshape(-1)
        if d.size not in (1, self.action_dim):
            raise StartupError(f"default_action needs 1 or {self.action_dim} values, got {d.size}")
        self.default_action = np.clip(np.broadcast_to(d, (self.action_dim,)), self.low, self.high)
        self.injector = FaultInjector(self._schedule({}), seed=g("seed"))
        self.seed, self.max_episodes = g("seed"), g("max_episodes")
        q = qos("reliable", g("qos_depth"))
        from salsa_msgs.msg import EpisodeEvent
        self._Event = EpisodeEvent
        ov = qos_overrides()
        q = lambda: qos("reliable", g("qos_depth"))  # noqa: E731 - fresh per endpoint: overrides apply in place
        self._Obs, act_cls = loop_types(g("message_type"))
        self.pub_obs = self.create_publisher(self._Obs, g("observation_topic"), q(), qos_overriding_options=ov)
        self.pub_reward = self.create_publisher(Float64, g("reward_topic"), q(), qos_overriding_options=ov)
        self.pub_event = self.create_publisher(EpisodeEvent, g("episode_topic"),
                                               qos("reliable", g("qos_depth"), "transient_local"),
                                               qos_overriding_options=ov)
        self.create_subscription(act_cls, g("action_topic"), self._on_action, q(), qos_overriding_options=ov)
        self._Act = act_cls
        self.pub_executed = (self.create_publisher(act_cls, g("executed_action_topic"), q(), qos_overriding_options=ov)
                             if g("executed_action_topic") else None)
        self.pub_true = (self.create_publisher(self._Obs, g("true_observation_topic"), q(), qos_overriding_options=ov)
                         if g("true_observation_topic") else None)
        from salsa_ros.tools.envs import env_dt
        self.known_dt = g("dt") or env_dt(self.env)  # the system's seconds per step; None: it does not say
        self.dt = float(self.known_dt or 1.0 / g("rate_hz"))
        self.total_steps = 0
        self.pub_clock = None
        # the sim is the clock's source: its timers on its own /clock (use_sim_time) would wait for themselves
        self._timer_clock = steady_clock() if g("publish_clock") else None
        if g("publish_clock"):
            from rosgraph_msgs.msg import Clock
            self._Clock = Clock
            self.pub_clock = self.create_publisher(Clock, "/clock", qos("reliable", 10))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.done = False
        self.episode = -1
        self.rejected = 0
        self.ignored = 0
        self._nominal: dict = {}
        self.recorder = None
        if g("record_path"):
            from salsa_ros.ros.recording import RunRecorder, free_path
            path = free_path(g("record_path"))  # never over an existing bag: a new name instead
            if str(path) != g("record_path"):
                self.get_logger().warning(f"record_path {g('record_path')} exists; recording to {path}")
            try:
                import mcap_ros2.writer  # noqa: F401 - the recording extra is optional: one line, not a traceback
            except ImportError as e:
                raise StartupError(f"record_path needs the mcap and mcap-ros2-support packages (pip install "
                                   f"mcap mcap-ros2-support): {e}") from None
            self.recorder = RunRecorder(
                path,
                topics={k: self.resolve_topic_name(g(f"{k}_topic")) for k in ("observation", "action", "episode")},
                metadata={"env_id": g("env_id"), "env_kwargs": g("env_kwargs"), "seed": str(g("seed")),
                          "dt": repr(self.known_dt) if self.known_dt else ""},  # env seconds per step
                qos_depth=g("qos_depth"))
        self._pace = bool(g("pace_on_report")) and self.mode == "lockstep"
        self._reported, self._pending, self.unreported = None, None, 0
        self._report_timeout = float(g("report_timeout"))
        if self._pace:
            from salsa_msgs.msg import StabilityReport
            self.create_subscription(StabilityReport, g("pace_on_report"), self._on_report, q(),
                                     qos_overriding_options=ov)
            self.create_timer(0.05, self._pace_timeout, clock=self._timer_clock)
        self._wait_for = g("wait_for_subscribers")
        self._started = False
        self._waiting_first = False
        if self._wait_for <= 0:
            self._start()
        else:
            self._start_timer = self.create_timer(0.02, self._maybe_start, clock=self._timer_clock)
        if self.mode == "realtime":
            self.create_timer(1.0 / g("rate_hz"), self._tick, clock=self._timer_clock)
        else:
            self.create_timer(g("republish_period"), self._republish, clock=self._timer_clock)
        self.get_logger().info(f"{g('env_id')} in {self.mode} mode, seed {self.seed}, faults: "
                               f"{self.injector.schedule.describe()}")

    # --- faults ---------------------------------------------------------------------------------------------
    def _schedule(self, new: dict) -> FaultSchedule:
        v = lambda n: new[n] if n in new else self.get_parameter(n).value  # noqa: E731
        try:
            eps = v("fault_episodes")
            eps = eps if isinstance(eps, str) else [int(e) for e in np.atleast_1d(eps)]
            return FaultSchedule.from_strings(str(v("fault_zero_action")), str(v("fault_param_changes")),
                                              [float(x) for x in np.atleast_1d(v("fault_action_gain"))],
                                              [float(x) for x in np.atleast_1d(v("fault_action_bias"))],
                                              float(v("fault_obs_noise_std")), eps, str(v("fault_obs_hold")))
        except (ValueError, TypeError) as e:
            raise StartupError(f"fault parameters: {e}") from None

    def _on_set_parameters(self, params) -> SetParametersResult:
        new = {p.name: p.value for p in params if p.name in _FAULT_PARAMS}
        if not new:
            return SetParametersResult(successful=True)
        try:
            sched = self._schedule(new)
        except StartupError as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.injector.schedule = sched
        self.get_logger().info(f"faults now: {sched.describe()}")
        return SetParametersResult(successful=True)

    # --- episodes -----------------------------------------------------------------------------------------------
    def _event(self, kind: int) -> None:
        e = self._Event(event=kind, episode=max(self.episode, 0), step=self.step, episode_return=self.ret,
                        seed=self.seed + max(self.episode, 0))
        now = self.get_clock().now()
        e.header.stamp = now.to_msg()
        self.pub_event.publish(e)
        if self.recorder is not None:
            self.recorder.episode_event(now.nanoseconds, kind, e.episode, e.step, e.episode_return, e.seed)

    def _reset(self) -> None:
        if self._nominal:  # undo the previous episode's parameter faults
            set_env_params(self.env, self._nominal)
            self._nominal = {}
        self.episode += 1
        self.step, self.ret = 0, 0.0
        obs, _ = self.env.reset(seed=self.seed + self.episode)
        self.env.action_space.seed(self.seed + self.episode)
        self.injector.start_episode(self.episode)
        self.held = self.default_action.copy()
        self._event(self._Event.RESET)
        self._publish_clock()
        self._publish_obs(obs)

    def _publish_clock(self) -> None:
        if self.pub_clock is not None:
            ns = int(round(self.total_steps * self.dt * 1e9))
            m = self._Clock()
            m.clock.sec, m.clock.nanosec = divmod(ns, 1_000_000_000)
            self.pub_clock.publish(m)

    def _publish_obs(self, obs) -> None:
        raw = np.asarray(obs, dtype=np.float64).reshape(-1)
        if self.pub_true is not None:
            self.pub_true.publish(loop_message(self._Obs, raw, (self.episode, self.step),
                                               self.get_clock().now().to_msg()))
        o = self.injector.observation(raw, self.step)
        self._obs_msg = loop_message(self._Obs, o, (self.episode, self.step), self.get_clock().now().to_msg())
        self.pub_obs.publish(self._obs_msg)
        self._waiting_first = self.step == 0
        if self.recorder is not None:
            self.recorder.observation(self.get_clock().now().nanoseconds, o, label=make_tag(self.episode, self.step))

    def _advance(self, action: np.ndarray) -> None:
        changes = self.injector.changes(self.step)
        if changes:
            for k in changes:
                self._nominal.setdefault(k, getattr(self.env.unwrapped, k, None))
            self._nominal = {k: v for k, v in self._nominal.items() if v is not None}
            try:
                set_env_params(self.env, changes)
                self.get_logger().info(f"episode {self.episode} step {self.step}: set {changes}")
            except (ValueError, TypeError) as e:
                self.get_logger().warning(f"cannot set {changes}: {e}", throttle_duration_sec=5.0)
        a = np.clip(self.injector.action(action, self.step), self.low, self.high)
        if self.pub_executed is not None:  # before the env steps: a_t reaches the monitor ahead of s_{t+1}
            stamp = getattr(getattr(self._obs_msg, "header", None), "stamp", None)  # as the controller: s_t's stamp
            self.pub_executed.publish(loop_message(self._Act, a, (self.episode, self.step), stamp))
        if self.recorder is not None:  # the executed action, after faults and clipping
            self.recorder.action(self.get_clock().now().nanoseconds, a, label=make_tag(self.episode, self.step))
        obs, reward, terminated, truncated, _ = self.env.step(a.reshape(self.action_shape).astype(
            self.env.action_space.dtype))
        self.step += 1
        self.total_steps += 1
        self._publish_clock()
        self.ret += float(reward)
        self.pub_reward.publish(Float64(data=float(reward)))
        if terminated or truncated:
            self._event(self._Event.TERMINATED if terminated else self._Event.TRUNCATED)
            self.get_logger().info(f"episode {self.episode} {'terminated' if terminated else 'truncated'} "
                                   f"after {self.step} steps, return {self.ret:.2f}")
            if self.max_episodes and self.episode + 1 >= self.max_episodes:
                self.done = True
                return
            self._reset()
        else:
            self._publish_obs(obs)

    # --- callbacks ------------------------------------------------------------------------------------------------
    def _valid_action(self, msg) -> np.ndarray | None:
        a = np.asarray(msg.data, dtype=np.float64)
        if a.size != self.action_dim or not np.all(np.isfinite(a)):
            self.rejected += 1
            self.get_logger().warning(f"rejected action of {a.size} values (expected {self.action_dim} finite); "
                                      f"{self.rejected} so far", throttle_duration_sec=5.0)
            return None
        return a

    def _on_action(self, msg) -> None:
        if self.done or not self._started:
            return
        a = self._valid_action(msg)
        if a is None:
            return
        if self.mode == "realtime":
            self.held = np.clip(a, self.low, self.high)
            return
        tag = msg_tag(msg)
        if tag is not None and tag != (self.episode, self.step):
            self.ignored += 1  # an answer to a re-published or earlier observation
            return
        if self._pace and self._reported != (self.episode, self.step):
            self._pending = (a, time.monotonic())  # the monitor has not reported on this step yet
            return
        self._advance(a)

    def _on_report(self, msg) -> None:
        self._reported = (int(msg.episode), int(msg.step))
        if self._pending is not None and self._reported == (self.episode, self.step) and not self.done:
            a, self._pending = self._pending[0], None
            self._advance(a)

    def _pace_timeout(self) -> None:
        if self._pending is not None and time.monotonic() - self._pending[1] > self._report_timeout:
            a, self._pending = self._pending[0], None
            self.unreported += 1
            self.get_logger().warning(f"no report on episode {self.episode} step {self.step} within "
                                      f"{self._report_timeout:g} s (pace_on_report); stepping on; {self.unreported} "
                                      f"so far", throttle_duration_sec=5.0)
            self._advance(a)

    def _start(self) -> None:
        self._started = True
        self._reset()

    def _maybe_start(self) -> None:
        # get_subscription_count() counts *matched* subscriptions, not just ones in the graph
        if not self._started and self.pub_obs.get_subscription_count() >= self._wait_for:
            self.destroy_timer(self._start_timer)
            self._start()

    def _tick(self) -> None:
        if not self.done and self._started:
            self._advance(self.held)

    def _republish(self) -> None:
        if self._waiting_first and not self.done:
            self.pub_obs.publish(self._obs_msg)

    def destroy_node(self):
        if getattr(self, "recorder", None) is not None:
            self.recorder.close()
        super().destroy_node()

    def finish(self, executor) -> None:
        """After max_episodes: exit once every reliable subscriber has acknowledged what was published.

        A reliable sample still unacknowledged when the writer's process exits is lost to a slow reader
        (measured: a loaded subscriber got 147 of 600 observations), so wait for the acks (at most
        ``finish_timeout`` s), spinning so that late actions are still taken in.
        """
        from rclpy.duration import Duration
        end = time.monotonic() + float(self.get_parameter("finish_timeout").value)
        # the executed actions too: a monitor (or a recorder) pairs s_{t+1} with them, and one lost here is
        # evaluated with the wrong a_{t-1}
        pubs = [p for p in (self.pub_obs, self.pub_reward, self.pub_event, self.pub_executed, self.pub_true)
                if p is not None]
        while rclpy.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
            if all(p.wait_for_all_acked(Duration(seconds=0.0)) for p in pubs):
                break
        else:
            self.get_logger().warning("exiting with messages not acknowledged by every subscriber")
        self.get_logger().info(f"done after {self.episode + 1} episodes")


def main(args=None) -> int:
    return spin_main(SimNode, args, name="sim", until_done=True)


if __name__ == "__main__":
    main_exit(main)
