# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor fed sensor_msgs/JointState and nav_msgs/Odometry through configured field paths (real nodes)."""
import numpy as np
import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros


def _monitor(procs, domain, model_path, *params):
    args = [f"model_file:={model_path}", "kreiss_every:=0", "diagnostics_rate:=5.0", *params]
    p = procs(node_cmd("monitor_node", *sum((["-p", a] for a in args), [])), domain, "monitor")
    return p


def _rho(m, obs, prev=None):
    return float(np.abs(np.linalg.eigvals(np.eye(m.latent_dim) + m.dynamics(np.asarray(obs, float), prev))).max())


def test_joint_state_observation_and_effort_action(ros_domain, procs, harness_factory, ros_model_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    from sensor_msgs.msg import JointState

    from salsa_ros import load_model
    mon = _monitor(procs, ros_domain, ros_model_path, "observation_type:=sensor_msgs/msg/JointState",
                   "observation_fields:=['position[hip]', 'velocity[hip]', 'effort[knee]']",
                   "action_type:=sensor_msgs/msg/JointState", "action_fields:=['effort[0]']")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    obs_pub = h.publisher(JointState, "/salsa/observation", 100)
    act_pub = h.publisher(JointState, "/salsa/action", 100)
    assert h.wait_for_subscribers(obs_pub, 1, 30) and h.wait_for_subscribers(act_pub, 1, 30)
    h.spin_for(0.5)
    # joints listed in another order than the paths name them: looked up by name
    s0 = JointState(name=["knee", "hip"], position=[9.0, 0.4], velocity=[8.0, -0.3], effort=[1.2, 7.0])
    obs_pub.publish(s0)
    assert h.spin_until(lambda: len(reps) == 1, 10)
    act_pub.publish(JointState(name=["motor"], effort=[1.5]))
    h.spin_for(0.3)
    s1 = JointState(name=["hip", "knee"], position=[-0.2, 0.0], velocity=[0.6, 0.0], effort=[0.0, -0.8])
    obs_pub.publish(s1)
    obs_pub.publish(JointState(name=["knee"], position=[0.0], velocity=[0.0], effort=[0.0]))  # no hip
    assert h.spin_until(lambda: len(reps) == 2, 10)
    m = load_model(ros_model_path)
    assert reps[0].spectral_radius == pytest.approx(_rho(m, [0.4, -0.3, 1.2]), abs=1e-9)
    v1 = np.array([-0.2, 0.6, -0.8])
    assert reps[1].spectral_radius == pytest.approx(_rho(m, v1), abs=1e-9)
    # s_1 is paired with the executed effort 1.5: the predicted action decodes (I + A) Enc(1.5)
    want = m.decode((np.eye(3) + m.dynamics(v1)) @ m.encode(np.array([1.5])))
    assert np.asarray(reps[1].predicted_action) == pytest.approx(np.clip(want, m.action_low, m.action_high),
                                                                 abs=1e-9)
    assert h.spin_until(lambda: diag and {kv.key: kv.value for kv in diag[-1].status[0].values}
                        .get("rejected_observation_wrong_length") == "1", 5)
    assert "no entry named 'hip'" in {kv.key: kv.value for kv in diag[-1].status[0].values}["last_rejection"]


def test_odometry_observation(ros_domain, procs, harness_factory, ros_model_path):
    from nav_msgs.msg import Odometry
    from salsa_msgs.msg import StabilityReport

    from salsa_ros import load_model
    mon = _monitor(procs, ros_domain, ros_model_path, "observation_type:=nav_msgs/msg/Odometry",
                   "observation_fields:=[pose.pose.position.x, twist.twist.linear.x, twist.twist.angular.z]")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    h = harness_factory(ros_domain)
    reps = h.collect(StabilityReport, "/salsa/report")
    pub = h.publisher(Odometry, "/salsa/observation", 100)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    o = Odometry()
    o.pose.pose.position.x, o.twist.twist.linear.x, o.twist.twist.angular.z = 0.7, -1.1, 0.25
    pub.publish(o)
    assert h.spin_until(lambda: len(reps) == 1, 10)
    assert reps[0].spectral_radius == pytest.approx(_rho(load_model(ros_model_path), [0.7, -1.1, 0.25]), abs=1e-9)


@pytest.mark.parametrize("params, message", [
    (["observation_type:=sensor_msgs/msg/JointState", "observation_fields:=['positon[0]']"],
     "JointState has no field 'positon' (fields: header, name, position, velocity, effort)"),
    (["observation_type:=nav_msgs/msg/Odometry", "observation_fields:=[pose.pose]"],
     "ends at a message (Pose)"),
    (["observation_type:=no_such_msgs/msg/Thing"], "message type no_such_msgs/msg/Thing is not installed"),
])
def test_bad_field_path_fails_at_start_in_one_line(ros_domain, procs, ros_model_path, params, message):
    mon = _monitor(procs, ros_domain, ros_model_path, *params)
    assert mon.wait(60) == 1
    assert message in mon.output(), mon.output()
    assert "Traceback" not in mon.output()
