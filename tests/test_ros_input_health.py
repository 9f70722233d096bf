# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""What the monitor says about its inputs beyond the values it evaluates (issue 25): overload and the
counters that reconcile it, extra publishers on its topics, publishers it cannot hear, time going back,
replayed steps and the latched at_risk after ~/reset. Real monitor processes, real rclpy publishers."""
import time

import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros


def _values(msg) -> dict:
    st = msg.status[0]
    return {"level": st.level[0], "message": st.message, **{kv.key: kv.value for kv in st.values}}


def _start(procs, ros_domain, harness_factory, model, *params):
    from diagnostic_msgs.msg import DiagnosticArray
    args = ["-p", f"model_file:={model}", "-p", "kreiss_every:=0", "-p", "diagnostics_rate:=4.0",
            "-p", "marker_rate:=0.0"]
    for p in params:
        args += ["-p", p]
    mon = procs(node_cmd("monitor_node", *args), ros_domain, "monitor")
    h = harness_factory(ros_domain)
    diag = h.collect(DiagnosticArray, "/diagnostics")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    assert h.spin_until(lambda: len(diag) > 0, 20), mon.output()
    return mon, h, diag


def _until(h, diag, pred, timeout=15.0):
    """The first diagnostics published from now on whose values satisfy pred (None if none in time)."""
    start, hit = len(diag), []

    def check():
        hit.extend(v for v in map(_values, diag[start:]) if pred(v))
        return bool(hit)
    h.spin_until(check, timeout)
    return hit[0] if hit else None


def _obs(values, tag=None):
    from salsa_ros.ros.nodes import fill_array
    from salsa_ros.runtime.monitor_core import make_tag
    from std_msgs.msg import Float64MultiArray
    return fill_array(Float64MultiArray(), values, make_tag(*tag) if tag else "")


def test_overload_warns_with_figures_and_every_observation_is_accounted_for(
        ros_domain, procs, harness_factory, ros_model_path):
    """Observations and actions at 8 kHz, far above what the monitor evaluates (since the compiled step it keeps
    up with the issue's 2 kHz on an idle machine, so 2 kHz passed or failed by timing): WARN naming the evaluated
    share, and
    offered = taken + dropped, taken = accepted + rejected + duplicates + waiting, to the message."""
    mon, h, diag = _start(procs, ros_domain, harness_factory, ros_model_path, "throughput_window:=2.0")
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Float64MultiArray
    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", qos_profile_sensor_data)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    act = h.node.create_publisher(Float64MultiArray, "/salsa/action", qos_profile_sensor_data)
    assert h.wait_for_subscribers(act, 1, 30)
    burst, tail, rate = 40000, 20, 8000.0
    o, a = _obs([0.3, -0.2, 0.5]), _obs([0.1])
    t0 = time.perf_counter()
    for k in range(burst):  # observations and actions at 8 kHz each: four times the overload
        while time.perf_counter() < t0 + k / rate:
            pass
        pub.publish(o)
        act.publish(a)
    warn = _until(h, diag, lambda v: "observations offered" in v["message"], 20)
    assert warn is not None, [(_values(d)["message"], _values(d)["observations_taken"]) for d in diag]
    assert "% < 99%" in warn["message"] and "dropped before the callback" in warn["message"]
    assert float(warn["evaluated_share"]) < 0.99
    for _ in range(tail):  # slowly: the last one arrives, so every gap before it is known
        pub.publish(_obs([0.3, -0.2, 0.5]))
        h.spin_for(0.05)
    end = _until(h, diag, lambda v: int(v["observations_offered"]) == burst + tail and v["observations_waiting"] == "0",
                 15)
    assert end is not None, str({k: v for k, v in _values(diag[-1]).items() if k.startswith(("obs", "input", "dup"))})
    taken, dropped = int(end["observations_taken"]), int(end["observations_dropped"])
    assert taken + dropped == burst + tail and dropped > 0
    assert int(end["observations_accepted"]) + int(end["observations_rejected"]) + int(end["duplicates"]) == taken
    assert end["observations_unaccounted"] == "0"
    assert 0 <= int(end["input_messages_lost"]) <= burst + tail  # sane, whatever the rmw event said
    # the slow tail alone is all evaluated: after the window has passed over the burst the WARN clears
    ok = _until(h, diag, lambda v: "observations offered" not in v["message"], 10)
    assert ok is not None
    assert mon.sigint(20) == 0, mon.output()


def test_a_second_publisher_on_the_action_topic_warns_until_it_goes(
        ros_domain, procs, harness_factory, ros_model_path):
    from std_msgs.msg import Float64MultiArray
    mon, h, diag = _start(procs, ros_domain, harness_factory, ros_model_path)
    first = h.publisher(Float64MultiArray, "/salsa/action")
    assert _until(h, diag, lambda v: v["action_publishers"] == "1") is not None
    assert _until(h, diag, lambda v: "publishers write" in v["message"], 2.0) is None  # one is expected
    other = harness_factory(ros_domain, "second_controller")
    second = other.publisher(Float64MultiArray, "/salsa/action")
    d = _until(h, diag, lambda v: "publishers write /salsa/action" in v["message"]  # names: discovery takes a while
               and "second_controller" in v["message"])
    assert d is not None and d["level"] >= 1 and d["action_publishers"] == "2"
    assert "second_controller" in d["message"] and "test_harness" in d["message"]
    other.node.destroy_publisher(second)
    assert _until(h, diag, lambda v: "publishers write" not in v["message"] and v["action_publishers"] == "1")
    assert first is not None and mon.sigint(20) == 0, mon.output()


def test_a_publisher_with_incompatible_qos_is_shown_in_diagnostics(ros_domain, procs, harness_factory,
                                                                   ros_model_path):
    """Subscribed reliable (as the shipped files do), a best-effort sensor stack is never heard: say so."""
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Float64MultiArray
    mon, h, diag = _start(procs, ros_domain, harness_factory, ros_model_path, "qos_reliability:=reliable")
    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", qos_profile_sensor_data)
    d = _until(h, diag, lambda v: v["observation_incompatible_qos"] == "1")
    assert d is not None and d["level"] >= 1, _values(diag[-1])
    assert "incompatible" in d["message"] and "RELIABILITY" in d["message"] and "/salsa/observation" in d["message"]
    h.node.destroy_publisher(pub)
    assert _until(h, diag, lambda v: v["observation_incompatible_qos"] == "0" and "incompatible" not in v["message"])
    assert mon.sigint(20) == 0, mon.output()


def test_time_stamps_replays_clock_jumps_and_the_latched_flag_after_reset(
        ros_domain, procs, harness_factory, ros_model_path):
    from builtin_interfaces.msg import Time
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from salsa_msgs.msg import Observation, StabilityReport
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger
    mon, h, diag = _start(procs, ros_domain, harness_factory, ros_model_path, "use_sim_time:=true",
                          "observation_type:=salsa_msgs/msg/Observation", "raise_threshold:=0.0",
                          "clear_threshold:=0.0", "raise_steps:=1")
    reps = h.collect(StabilityReport, "/salsa/report")
    pub = h.publisher(Observation, "/salsa/observation", depth=100)
    clock = h.publisher(Clock, "/clock")
    assert h.wait_for_subscribers(pub, 1, 30) and h.wait_for_subscribers(clock, 1, 30)
    h.spin_for(0.5)

    def obs(step, sec):
        m = Observation(episode=1, step=step, data=[0.3, -0.2, 0.5])
        m.header.stamp = Time(sec=sec, nanosec=250)
        return m
    for step in range(6):  # steps 0..5 stamped 100..105 s
        pub.publish(obs(step, 100 + step))
    assert h.spin_until(lambda: len(reps) == 6, 15), len(reps)
    # each report carries its observation's header stamp, not the time it was received
    assert [(r.header.stamp.sec, r.header.stamp.nanosec) for r in reps] == [(100 + k, 250) for k in range(6)]
    for step in (2, 3, 4):  # a replayed range (old stamps): duplicates, not evaluated again
        pub.publish(obs(step, 102 + step - 2))
    d = _until(h, diag, lambda v: v["duplicates"] == "3")
    assert d is not None and len(reps) == 6 and d["observations_accepted"] == "6"
    assert d["observation_stamps_backwards"] == "1"  # 104 -> 102 went back once; 102..104 then forward
    clock.publish(Clock(clock=Time(sec=500)))
    h.spin_for(0.3)
    clock.publish(Clock(clock=Time(sec=200)))  # /clock jumps back (a looped bag, a restarted sim)
    d = _until(h, diag, lambda v: v["clock_jumps_back"] == "1")
    assert d is not None and "jumped back" in mon.output()
    pub.publish(obs(7, 200))  # after the jump: evaluated (pairing reset), not refused
    assert h.spin_until(lambda: len(reps) == 7, 10)
    # at_risk was raised (threshold 0); ~/reset clears it for a late (transient-local) subscriber too
    assert reps[-1].at_risk
    cli = h.node.create_client(Trigger, "/monitor/reset")
    assert h.spin_until(cli.service_is_ready, 20)
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done, 10) and fut.result().success
    late = []
    h.node.create_subscription(Bool, "/salsa/at_risk", late.append,
                               QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                          durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert h.spin_until(lambda: len(late) > 0, 10)
    h.spin_for(0.3)
    assert [m.data for m in late] == [False]
    assert mon.sigint(20) == 0, mon.output()
