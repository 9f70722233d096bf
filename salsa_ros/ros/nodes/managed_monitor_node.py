# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The stability monitor as a managed (lifecycle) node: ``ros2 run salsa_ros managed_monitor``.

Same parameters, topics, services and diagnostics as ``monitor`` (salsa_ros.ros.nodes.monitor_node),
driven through the standard lifecycle (lifecycle_msgs ``~/change_state``, ``~/get_state``):

* configure: load and validate the model file (and the detector's calibration), create the
  publishers, subscriptions, timers and the reset service; a bad file fails the transition with
  its one-line reason and the node stays unconfigured;
* activate: start evaluating observations;
* deactivate: stop evaluating (incoming messages are ignored and counted as ``inactive_ignored``);
  counters, a_{t-1} and the detector's state are kept for the next activate;
* cleanup: publish what is held, close the recording, release the model and every endpoint;
* shutdown: as cleanup, from any state.

A transition that is not one of the current state's (activate from unconfigured, deactivate twice,
an unknown id) is answered ``success=false`` with a one-line warning naming the state; rclpy's own
handler raises RCLError for it when asked by id, which would end the node.
"""
from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from salsa_ros.ros.nodes import StartupError, main_exit, spin_main
from salsa_ros.ros.nodes.monitor_node import MonitorBase


class ManagedMonitorNode(MonitorBase, LifecycleNode):
    evaluating = False

    def __init__(self, node_name: str = "monitor"):
        LifecycleNode.__init__(self, node_name)
        srv = self._service_change_state
        self._rclpy_change_state, srv.callback = srv.callback, self._on_change_state
        self._declare_parameters()
        self.get_logger().info("unconfigured; configure loads the model (lifecycle ~/change_state)")

    def _on_change_state(self, request, response):
        """Answer a change_state request; one the current state does not offer is refused, never raised."""
        t = request.transition
        state_id, state_label = self._state_machine.current_state
        offered = {tid: label for tid, label, *_ in self._state_machine.available_transitions}
        wanted = t.label if t.label else t.id
        if (t.label not in offered.values()) if t.label else (t.id not in offered):
            self.get_logger().warning(
                f"change_state {wanted!r} refused: not a transition of state {state_label!r} "
                f"(offered: {', '.join(f'{i} {n}' for i, n in sorted(offered.items()))})")
            response.success = False
            return response
        return self._rclpy_change_state(request, response)

    def on_configure(self, state) -> TransitionCallbackReturn:
        from salsa_ros.runtime.model_file import ModelFileError
        try:
            self._setup()
        except (StartupError, ModelFileError, ValueError) as e:
            self._teardown()
            self.get_logger().error(f"configure failed: {e}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.evaluating = True
        self.get_logger().info("active: evaluating")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.evaluating = False
        self.pipeline.flush(wait=0.5)  # what was evaluated goes out; nothing new is evaluated
        self.get_logger().info("inactive: not evaluating (counters kept)")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.get_logger().info("cleaned up: model released")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.evaluating = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self):
        self.evaluating = False
        self._teardown()
        super().destroy_node()


def main(args=None) -> int:
    return spin_main(ManagedMonitorNode, args, name="managed_monitor")


if __name__ == "__main__":
    main_exit(main)
