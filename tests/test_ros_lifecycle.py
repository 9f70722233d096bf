# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The managed monitor (``managed_monitor``) driven through lifecycle_msgs ``change_state`` as a process."""
import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros


def _call(h, srv_type, name, req, timeout=20.0):
    cli = h.node.create_client(srv_type, name)
    try:
        assert h.spin_until(cli.service_is_ready, timeout), f"{name} not available"
        fut = cli.call_async(req)
        assert h.spin_until(fut.done, timeout), f"{name} timed out"
        return fut.result()
    finally:
        h.node.destroy_client(cli)


def _state(h) -> str:
    from lifecycle_msgs.srv import GetState
    return _call(h, GetState, "/monitor/get_state", GetState.Request()).current_state.label


def _change(h, transition_id: int) -> bool:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    return _call(h, ChangeState, "/monitor/change_state",
                 ChangeState.Request(transition=Transition(id=transition_id))).success


def test_managed_monitor_lifecycle(ros_domain, procs, harness_factory, ros_model_path, tmp_path):
    from lifecycle_msgs.msg import Transition as T
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    mon = procs([*node_cmd("managed_monitor_node", "-p", f"model_file:={tmp_path / 'missing.npz'}",
                           "-p", "kreiss_every:=0", "-p", "diagnostics_rate:=5.0")], ros_domain, "managed")
    assert mon.wait_for_output("unconfigured", 60), mon.output()
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    assert _state(h) == "unconfigured"
    assert h.node.count_subscribers("/salsa/observation") == 0  # nothing subscribed before configure

    assert not _change(h, T.TRANSITION_CONFIGURE)  # the file does not exist: configure fails, one line
    assert _state(h) == "unconfigured" and "configure failed" in mon.output() and "missing.npz" in mon.output()
    assert h.set_parameters("monitor", {"model_file": str(ros_model_path)})[0].successful
    assert _change(h, T.TRANSITION_CONFIGURE) and _state(h) == "inactive"

    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", 10)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    obs = Float64MultiArray(data=[0.3, -0.2, 0.5])

    def publish_and_count(n_before, expect_new: bool):
        pub.publish(obs)
        if expect_new:
            assert h.spin_until(lambda: len(reps) == n_before + 1, 10), len(reps)
        else:
            h.spin_for(0.7)  # time for a report that must not come
            assert len(reps) == n_before

    publish_and_count(0, False)  # inactive: ignored
    assert _change(h, T.TRANSITION_ACTIVATE) and _state(h) == "active"
    publish_and_count(0, True)
    assert reps[-1].seq == 1
    assert _change(h, T.TRANSITION_DEACTIVATE) and _state(h) == "inactive"
    publish_and_count(1, False)
    assert _change(h, T.TRANSITION_ACTIVATE)
    publish_and_count(1, True)
    assert reps[-1].seq == 2  # counters kept across deactivate / activate
    assert _change(h, T.TRANSITION_DEACTIVATE) and _change(h, T.TRANSITION_CLEANUP)
    assert _state(h) == "unconfigured"
    assert h.spin_until(lambda: h.node.count_subscribers("/salsa/observation") == 0, 10)  # endpoints released
    assert _change(h, T.TRANSITION_CONFIGURE) and _change(h, T.TRANSITION_ACTIVATE)
    publish_and_count(2, True)
    assert reps[-1].seq == 1  # a new configuration starts afresh
    assert mon.sigint(20) == 0, mon.output()


def test_invalid_transition_by_id_is_refused_and_the_node_lives(ros_domain, procs, harness_factory, ros_model_path):
    """rclpy's change_state raises RCLError for a transition not registered in the current state (exit 1 on the
    Jazzy wheel); every such request must be answered success=false and leave the node in its state."""
    from lifecycle_msgs.msg import Transition as T
    mon = procs([*node_cmd("managed_monitor_node", "-p", f"model_file:={ros_model_path}",
                           "-p", "kreiss_every:=0")], ros_domain, "managed")
    assert mon.wait_for_output("unconfigured", 60), mon.output()
    h = harness_factory(ros_domain)
    # from unconfigured: activate, deactivate, cleanup are not transitions of this state; 99 is no transition
    for bad in (T.TRANSITION_ACTIVATE, T.TRANSITION_DEACTIVATE, T.TRANSITION_CLEANUP, 99):
        assert not _change(h, bad), bad
        assert mon.alive() and _state(h) == "unconfigured", mon.output()
    assert _change(h, T.TRANSITION_CONFIGURE) and _state(h) == "inactive"
    assert not _change(h, T.TRANSITION_CONFIGURE) and not _change(h, T.TRANSITION_DEACTIVATE)
    assert mon.alive() and _state(h) == "inactive", mon.output()
    assert _change(h, T.TRANSITION_ACTIVATE) and _state(h) == "active"
    assert not _change(h, T.TRANSITION_ACTIVATE) and not _change(h, T.TRANSITION_CLEANUP)
    assert _change(h, T.TRANSITION_DEACTIVATE)
    assert not _change(h, T.TRANSITION_DEACTIVATE)  # deactivate twice
    assert mon.alive() and _state(h) == "inactive", mon.output()
    assert "not a transition" in mon.output()  # each refusal is one line naming the state
    assert "Traceback" not in mon.output()
    assert mon.sigint(20) == 0, mon.output()
