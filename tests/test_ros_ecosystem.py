# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor among other ROS 2 nodes: QoS, the reset service, swapping the model at runtime, eigenvalue
markers, sim time, duplicate names and plausible ranges. Each test starts its own monitor process."""
import numpy as np
import pytest

from ros_utils import make_small_model, harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros


def _start_monitor(procs, domain, model_path, *params, name="monitor"):
    args = [f"model_file:={model_path}", "kreiss_every:=0", "diagnostics_rate:=5.0", *params]
    p = procs(node_cmd("monitor_node", *sum((["-p", a] for a in args), [])), domain, name)
    assert p.wait_for_output(r"monitoring model", 60), p.output()
    return p


def _vec(values, label=""):
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    return fill_array(Float64MultiArray(), values, label)


def _qos(reliability, durability="volatile", depth=100):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=getattr(ReliabilityPolicy, reliability.upper()),
                      durability=getattr(DurabilityPolicy, durability.upper()))


def _diag_values(diag):
    return {kv.key: kv.value for kv in diag[-1].status[0].values}


def _matched_publisher(h, topic):
    """A reliable Float64MultiArray publisher on ``topic``, once the monitor's subscription has matched."""
    pub = h.publisher(type(_vec([0.0])), topic, 100)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    return pub


OBS = [[0.3, -0.2, 0.5], [0.1, 0.9, -1.2], [-0.7, 0.4, 2.0]]


@pytest.mark.parametrize("reliability", ["best_effort", "reliable"])
def test_default_inputs_accept_best_effort_and_reliable_publishers(ros_domain, procs, harness_factory,
                                                                   ros_model_path, reliability):
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    _start_monitor(procs, ros_domain, ros_model_path)
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", _qos(reliability))
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    for o in OBS:
        pub.publish(_vec(o))
        h.spin_for(0.05)
    assert h.spin_until(lambda: len(reps) == len(OBS), 10), len(reps)
    from salsa_ros import load_model
    m = load_model(ros_model_path)
    want = [float(np.abs(np.linalg.eigvals(np.eye(3) + m.dynamics(np.array(o)))).max()) for o in OBS]
    assert [r.spectral_radius for r in reps] == pytest.approx(want, abs=1e-9)


def test_qos_overrides_parameter_sets_the_subscription_policy(ros_domain, procs, harness_factory, ros_model_path):
    from rclpy.qos import ReliabilityPolicy
    _start_monitor(procs, ros_domain, ros_model_path,
                   "qos_overrides./salsa/observation.subscription.reliability:=reliable")
    h = harness_factory(ros_domain)
    info = []
    assert h.spin_until(lambda: bool(info.extend(h.node.get_subscriptions_info_by_topic("/salsa/observation"))
                                     or info), 30)
    assert info[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    act = h.node.get_subscriptions_info_by_topic("/salsa/action")
    assert act and act[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT  # not overridden: the default


def test_late_subscriber_gets_the_current_risk_flag(ros_domain, procs, harness_factory, ros_model_path):
    from std_msgs.msg import Bool, Float64MultiArray
    # raise_threshold -100 (steps 1): any evaluated observation raises the flag
    _start_monitor(procs, ros_domain, ros_model_path, "raise_threshold:=-100.0", "clear_threshold:=-100.0",
                   "raise_steps:=1")
    h = harness_factory(ros_domain)
    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", _qos("reliable"))
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    pub.publish(_vec(OBS[0]))
    h.spin_for(1.0)
    late = h.collect(Bool, "/salsa/at_risk", qos=_qos("reliable", "transient_local", 1))
    assert h.spin_until(lambda: len(late) >= 1, 10), "no transient-local at_risk for a late subscriber"
    assert len(late) == 1 and late[0].data is True


def test_reset_service_clears_counters_and_previous_action(ros_domain, procs, harness_factory, ros_model_path):
    from salsa_msgs.msg import StabilityReport
    from std_srvs.srv import Trigger
    _start_monitor(procs, ros_domain, ros_model_path)
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    obs = h.publisher(type(_vec([0.0])), "/salsa/observation", 100)
    act = h.publisher(type(_vec([0.0])), "/salsa/action", 100)
    assert h.wait_for_subscribers(obs, 1, 30) and h.wait_for_subscribers(act, 1, 30)
    h.spin_for(0.5)
    obs.publish(_vec(OBS[0]))
    h.spin_for(0.2)
    act.publish(_vec([1.5]))
    obs.publish(_vec([np.nan, 0.0, 0.0]))  # bad input: counted
    h.spin_for(0.2)
    obs.publish(_vec(OBS[1]))
    assert h.spin_until(lambda: len(reps) == 2, 10)
    assert reps[1].bad_input_count == 1 and reps[1].seq == 2
    cli = h.node.create_client(Trigger, "/monitor/reset")
    assert h.spin_until(cli.service_is_ready, 20)
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done, 10) and fut.result().success
    obs.publish(_vec(OBS[1]))
    assert h.spin_until(lambda: len(reps) == 3, 10)
    r = reps[2]
    assert r.seq == 1 and r.bad_input_count == 0
    from salsa_ros import load_model
    m = load_model(ros_model_path)
    # a_{t-1} is the reset action again (not 1.5): the predicted action is that of the reset action
    z = m.encode(m.reset_action)
    want = m.decode((np.eye(3) + m.dynamics(np.array(OBS[1]))) @ z)
    assert np.asarray(r.predicted_action) == pytest.approx(np.clip(want, m.action_low, m.action_high), abs=1e-9)


def test_model_file_swapped_at_runtime_or_refused_with_reason(ros_domain, procs, harness_factory, ros_model_path,
                                                              tmp_path):
    from salsa_msgs.msg import StabilityReport

    from salsa_ros import load_model
    other = make_small_model(tmp_path / "other.npz", seed=5)
    wrong = make_small_model(tmp_path / "wrong.npz", obs_dim=4, seed=6)
    _start_monitor(procs, ros_domain, ros_model_path)
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    res = h.set_parameters("monitor", {"model_file": str(wrong)})
    assert not res[0].successful and "obs_dim" in res[0].reason, res[0].reason
    res = h.set_parameters("monitor", {"model_file": str(tmp_path / "missing.npz")})
    assert not res[0].successful and "missing.npz" in res[0].reason
    res = h.set_parameters("monitor", {"model_file": str(other)})
    assert res[0].successful, res[0].reason
    obs = _matched_publisher(h, "/salsa/observation")
    obs.publish(_vec(OBS[2]))
    assert h.spin_until(lambda: len(reps) == 1, 10)
    m = load_model(other)
    assert reps[0].model_id == m.model_id != load_model(ros_model_path).model_id
    want = float(np.abs(np.linalg.eigvals(np.eye(3) + m.dynamics(np.array(OBS[2])))).max())
    assert reps[0].spectral_radius == pytest.approx(want, abs=1e-9)


def test_eigenvalue_markers_match_the_report(ros_domain, procs, harness_factory, ros_model_path):
    from salsa_msgs.msg import StabilityReport
    from visualization_msgs.msg import MarkerArray
    _start_monitor(procs, ros_domain, ros_model_path, "marker_rate:=20.0", "marker_frame_id:=eig")
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    marks = h.collect(MarkerArray, "/salsa/eigenvalue_markers")
    obs = _matched_publisher(h, "/salsa/observation")
    obs.publish(_vec(OBS[1]))
    assert h.spin_until(lambda: len(reps) == 1 and len(marks) >= 1, 10)
    h.spin_for(0.3)
    assert len(marks) == 1  # published when a new evaluation exists, not at every tick
    circle, eig, text = marks[0].markers
    assert circle.header.frame_id == "eig" and len(circle.points) == 65
    assert max(abs(np.hypot(p.x, p.y) - 1.0) for p in circle.points) < 1e-12
    got = sorted((p.x, p.y) for p in eig.points)
    want = sorted(zip(reps[0].eig_real, reps[0].eig_imag))
    assert np.allclose(got, want, atol=1e-12)
    assert f"{reps[0].spectral_radius:.4f}" in text.text


@pytest.mark.parametrize("stamped", [False, True])
def test_eigenvalue_markers_default_to_a_frame_rviz_shows_without_tf(ros_domain, procs, harness_factory,
                                                                     ros_model_path, stamped):
    """No TF is published for the eigenvalue plane: by default the markers use the observation's own frame
    (types with a header), else 'map', RViz's default fixed frame (issue 25: 'salsa_eigenplane' had no TF)."""
    from visualization_msgs.msg import MarkerArray
    extra = ["observation_type:=salsa_msgs/msg/Observation"] if stamped else []
    _start_monitor(procs, ros_domain, ros_model_path, "marker_rate:=20.0", *extra)
    h = harness_factory(ros_domain)
    marks = h.collect(MarkerArray, "/salsa/eigenvalue_markers")
    if stamped:
        from salsa_msgs.msg import Observation
        pub = h.publisher(Observation, "/salsa/observation", 100)
        assert h.wait_for_subscribers(pub, 1, 30)
        h.spin_for(0.5)
        msg = Observation(data=OBS[1])
        msg.header.frame_id = "base_link"
        pub.publish(msg)
    else:
        _matched_publisher(h, "/salsa/observation").publish(_vec(OBS[1]))
    assert h.spin_until(lambda: len(marks) >= 1, 10)
    assert {m.header.frame_id for m in marks[0].markers} == {"base_link" if stamped else "map"}


def test_sim_time_stamps_and_steady_staleness(ros_domain, procs, harness_factory, ros_model_path):
    """With use_sim_time the reports carry the sim's time; when the sim dies (its /clock frozen) the monitor
    still turns STALE, because staleness runs on a steady clock."""
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    from ros_utils import REPO
    params = str(REPO / "config" / "pendulum.yaml")
    mon = procs(node_cmd("monitor_node", "--params-file", params, "-p", "use_sim_time:=true",
                         "-p", "stale_timeout:=1.0", "-p", "diagnostics_rate:=5.0"), ros_domain, "monitor")
    ctl = procs(node_cmd("controller_node", "--params-file", params), ros_domain, "controller")
    assert mon.wait_for_output("monitoring model", 60) and ctl.wait_for_output("controlling", 60)
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    sim = procs(node_cmd("sim_node", "--params-file", params, "-p", "publish_clock:=true", "-p", "max_episodes:=1",
                         "-p", "wait_for_subscribers:=2"), ros_domain, "sim")
    assert h.spin_until(lambda: not sim.alive(), 90), sim.output()
    assert h.spin_until(lambda: len(reps) >= 150, 10), len(reps)
    stamps = np.array([r.header.stamp.sec + 1e-9 * r.header.stamp.nanosec for r in reps])
    steps = np.array([r.step for r in reps])
    # stamps are values of the sim's /clock (multiples of dt = 0.05 s), not wall time (1.7e9 s): never before
    # the step's own time (its /clock goes out before it; later when the observation waited in the queue).
    # Two topics are not ordered with each other: beside a busy loop an observation once came before its
    # step's /clock tick and was stamped with the step before's time. Never earlier than that, and rarely.
    assert np.allclose(stamps / 0.05, np.round(stamps / 0.05), atol=1e-6)
    lag = steps * 0.05 - stamps
    assert np.all(lag < 0.05 + 1e-6) and np.mean(lag > 1e-6) <= 0.05, lag[lag > 1e-6]
    assert np.all(np.diff(stamps) >= -1e-9) and stamps.max() <= 200 * 0.05 + 1e-6
    n = len(diag)
    # inputs stale: WARN from a live monitor (STALE is the aggregator's, for a monitor that stopped publishing);
    # other WARNs of the run (chatter, steps missed under load) may come first and are then joined by it
    assert h.spin_until(lambda: len(diag) > n and "inputs stale: no observation for" in diag[-1].status[0].message,
                        10), [d.status[0].message for d in diag[-3:]]
    st = diag[-1].status[0]
    assert st.level == b"\x01" and {kv.key: kv.value for kv in st.values}["inputs_stale"] == "True"


def test_second_monitor_with_the_same_name_is_flagged(ros_domain, procs, harness_factory, ros_model_path):
    from diagnostic_msgs.msg import DiagnosticArray
    _start_monitor(procs, ros_domain, ros_model_path, name="monitor_a")
    _start_monitor(procs, ros_domain, ros_model_path, name="monitor_b")
    h = harness_factory(ros_domain)
    diag = h.collect(DiagnosticArray, "/diagnostics")
    assert h.spin_until(lambda: any("duplicate_node_name" in {kv.key for kv in d.status[0].values} for d in diag),
                        15), [d.status[0].message for d in diag[-2:]]
    d = next(d for d in diag if "duplicate_node_name" in {kv.key for kv in d.status[0].values})
    # at least ERROR (STALE here, no input yet), the duplicate named first in the message
    assert d.status[0].level[0] >= 2 and d.status[0].message.startswith("2 nodes are named /monitor")


def test_single_monitor_is_not_flagged_as_duplicate(ros_domain, procs, harness_factory, ros_model_path):
    from diagnostic_msgs.msg import DiagnosticArray
    _start_monitor(procs, ros_domain, ros_model_path)
    h = harness_factory(ros_domain)
    diag = h.collect(DiagnosticArray, "/diagnostics")
    assert h.spin_until(lambda: len(diag) >= 10, 15)
    assert not any("duplicate_node_name" in {kv.key for kv in d.status[0].values} for d in diag)


def test_plausible_range_from_parameters(ros_domain, procs, harness_factory, ros_model_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    _start_monitor(procs, ros_domain, ros_model_path, "observation_low:=[-1.0, -1.0, -8.0]",
                   "observation_high:=[1.0, 1.0, 8.0]")
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    obs = _matched_publisher(h, "/salsa/observation")
    obs.publish(_vec([0.2, 0.3, 9.5]))  # |theta_dot| beyond 8: out of range
    assert h.spin_until(lambda: len(diag) and _diag_values(diag).get("rejected_observation_out_of_range") == "1", 10)
    assert not reps  # rejected: no report
    # only after the rejection is seen: two messages to a best-effort subscription are not ordered for sure (a
    # fresh clone once evaluated the good one first, so its report counted 0 rejections)
    obs.publish(_vec(OBS[0]))
    assert h.spin_until(lambda: len(reps) == 1, 10)
    assert reps[0].bad_input_count == 1


def test_bad_plausible_range_fails_at_start_in_one_line(ros_domain, procs, ros_model_path):
    p = procs(node_cmd("monitor_node", "-p", f"model_file:={ros_model_path}", "-p", "observation_low:=[-1.0]",
                       "-p", "observation_high:=[1.0]"), ros_domain, "monitor")
    assert p.wait(60) == 1
    assert "cannot start: observation_low/high need 3 values each" in p.output()
    assert "Traceback" not in p.output()


def test_foreign_model_with_a_calibrated_detector_fails_at_start_in_one_line(ros_domain, procs, ros_model_path):
    """The shipped calibration (config/early_warning.yaml) was made for pendulum_h3.npz: another model with
    detector salsa is refused at start, in one line that names both model ids."""
    from salsa_ros import load_model
    p = procs(node_cmd("monitor_node", "-p", f"model_file:={ros_model_path}", "-p", "detector:=salsa"), ros_domain,
              "foreign")
    assert p.wait(60) == 1
    lines = [x for x in p.output().splitlines() if x.strip()]
    assert len(lines) == 1 and "cannot start" in lines[0] and "Traceback" not in p.output(), p.output()
    assert load_model(ros_model_path).model_id in lines[0] and "ed564bf1119a" in lines[0], lines[0]
