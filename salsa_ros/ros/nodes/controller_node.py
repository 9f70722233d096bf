# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Controller node: a SALSA model (salsa_ros.load_model), or a foreign policy, acting on observations.

With ``policy_file`` set it runs a Stable-Baselines3, TorchScript or ONNX policy instead
(salsa_ros.tools.policies) with the same topics, step tags and episode handling.

Subscribes observations (Float64MultiArray, or salsa_msgs/Observation with ``message_type:
stamped``), publishes actions (Float64MultiArray, or salsa_msgs/Action) with the observation's
step tag (and stamp) copied onto them, and
keeps the previous executed action a_{t-1} (clipped to the action box) that
the next step encodes. a_{t-1} goes back to the model's reset action at an
episode reset: when the step tag names a new episode, or on a RESET event
(salsa_msgs/EpisodeEvent) for an episode it has not seen yet. A re-published
observation (same tag) gets the same action again, without stepping the
latent state twice.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from salsa_ros.ros.nodes import (declare_model_parameters, describe, load_model_from_parameters, loop_message,
                                 loop_types, main_exit, msg_tag, qos, qos_overrides, spin_main)


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        P = self.declare_parameter
        declare_model_parameters(self, "Path of the salsa_ros model file (.npz).")
        P("observation_topic", "salsa/observation", describe("Subscribed observations.", read_only=True))
        P("action_topic", "salsa/action", describe("Published actions.", read_only=True))
        P("episode_topic", "salsa/episode", describe("Episode events; RESET resets a_{t-1}.", read_only=True))
        P("message_type", "multiarray", describe("Observation/action messages: multiarray or stamped (see the sim).",
                                                 read_only=True, additional_constraints="multiarray | stamped"))
        P("qos_reliability", "best_effort", describe("Observation subscription: best_effort (default: accepts "
                                                     "best-effort and reliable publishers) or reliable.",
                                                     additional_constraints="reliable | best_effort", read_only=True))
        P("qos_depth", 10, describe("KEEP_LAST depth.", imin=1, imax=10000, read_only=True))
        P("policy_file", "", describe("Run this policy instead of a SALSA model: a Stable-Baselines3 .zip, a "
                                      "TorchScript .pt or an ONNX .onnx (salsa_ros.tools.policies; an SB3 zip "
                                      "unpickles code, TorchScript and ONNX do not); model_file is then optional "
                                      "and bounds its action. '' = run model_file.", read_only=True))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.executor_kind = "single"
        if g("policy_file"):  # a foreign policy with the same step tags, so the monitor can watch it
            from salsa_ros.tools.policies import policy_controller
            self.model = policy_controller(g("policy_file"), g("model_file"), g("expected_obs_dim"))
        else:
            self.model = load_model_from_parameters(self)
        self.fast = self.model.fast
        self.prev = self.model.reset_action.copy()
        self._episode = None          # last episode seen in a step tag or event
        self._last_tag = None
        self._last_action = None
        self.rejected = 0
        from salsa_msgs.msg import EpisodeEvent
        q = lambda: qos("reliable", g("qos_depth"))  # noqa: E731 - fresh per endpoint: overrides apply in place
        ov = qos_overrides()
        obs_cls, self._Act = loop_types(g("message_type"))
        self.pub = self.create_publisher(self._Act, g("action_topic"), q(), qos_overriding_options=ov)
        self.create_subscription(obs_cls, g("observation_topic"), self._on_observation,
                                 qos(g("qos_reliability"), g("qos_depth")), qos_overriding_options=ov)
        self.create_subscription(EpisodeEvent, g("episode_topic"), self._on_episode, q(), qos_overriding_options=ov)
        self.get_logger().info(f"controlling with model {self.model.model_id} ({self.model.metadata.get('env_id')})")

    def _reset(self, episode) -> None:
        self.prev = self.model.reset_action.copy()
        self._episode = episode

    def _on_episode(self, msg) -> None:
        if msg.event == msg.RESET and (self._episode is None or int(msg.episode) > self._episode):
            self._reset(int(msg.episode))

    def _on_observation(self, msg) -> None:
        obs = np.asarray(msg.data, dtype=np.float64)
        if obs.size != self.model.obs_dim or not np.all(np.isfinite(obs)):
            self.rejected += 1
            self.get_logger().warning(f"rejected observation of {obs.size} values (expected {self.model.obs_dim} "
                                      f"finite); {self.rejected} so far", throttle_duration_sec=5.0)
            return
        tag = msg_tag(msg)
        stamp = msg.header.stamp if hasattr(msg, "header") else None
        if tag is not None:
            if tag == self._last_tag:  # re-published: same answer, no second latent step
                self.pub.publish(loop_message(self._Act, self._last_action, tag, stamp))
                return
            if tag[0] != self._episode:  # a new episode (or a restarted sim)
                self._reset(tag[0])
            self._last_tag = tag
        action = self.model.act(obs, self.prev)   # clipped, environment units; the compiled step where built
        self.prev = action
        self._last_action = action
        self.pub.publish(loop_message(self._Act, action, tag, stamp))


def main(args=None) -> int:
    return spin_main(ControllerNode, args, name="controller")


if __name__ == "__main__":
    main_exit(main)
