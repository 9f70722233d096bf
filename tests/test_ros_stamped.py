# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The shipped nodes with stamped messages (salsa_msgs/Observation and Action, ``message_type: stamped``):
every observation is evaluated with the action executed at the step before, by episode and step."""
import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")


def test_stamped_loop_pairs_every_observation_with_its_previous_action(ros_domain, procs, harness_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import Action, Observation, StabilityReport

    from salsa_ros import load_model
    h = harness_factory(ros_domain)
    obs, acts = h.collect(Observation, "/salsa/observation"), h.collect(Action, "/salsa/action")
    reps, diag = h.collect(StabilityReport, "/salsa/report"), h.collect(DiagnosticArray, "/diagnostics")
    mon = procs(node_cmd("monitor_node", "--params-file", PARAMS, "-p", "observation_type:=salsa_msgs/msg/Observation",
                         "-p", "action_type:=salsa_msgs/msg/Action", "-p", "diagnostics_rate:=5.0"), ros_domain, "mon")
    ctl = procs(node_cmd("controller_node", "--params-file", PARAMS, "-p", "message_type:=stamped"), ros_domain, "ctl")
    assert mon.wait_for_output("monitoring model", 60) and ctl.wait_for_output("controlling", 60)
    node = h.node
    # and this test's readers know the writers whose every message it counts: reports are volatile, and under
    # load discovery takes seconds (bench/late_join.py), so a sim started before that loses the first ones to us
    assert h.spin_until(lambda: node.count_subscribers("/salsa/observation") >= 3
                        and node.count_subscribers("/salsa/executed_action") >= 1
                        and node.count_publishers("/salsa/report") >= 1
                        and node.count_publishers("/salsa/action") >= 1, 60), mon.output() + ctl.output()
    h.spin_for(1.0)
    sim = procs(node_cmd("sim_node", "--params-file", PARAMS, "-p", "message_type:=stamped", "-p", "max_episodes:=1",
                         "-p", "seed:=5", "-p", "wait_for_subscribers:=3"), ros_domain, "sim")
    assert h.spin_until(lambda: not sim.alive(), 120), sim.output()
    assert sim.wait(5) == 0, sim.output()
    # every observation evaluated, by the monitor's own count (this test's subscriber may miss a few
    # reports: a slow reliable reader loses samples the writer's KEEP_LAST history has overwritten)

    def vals():
        return {kv.key: kv.value for kv in diag[-1].status[0].values} if diag else {}
    assert h.spin_until(lambda: vals().get("observations_accepted") == "200", 10), vals()
    h.spin_for(0.6)
    from salsa_ros.ros.nodes import node_params
    model = load_model(REPO / node_params(PARAMS, "monitor")["model_file"])  # what the nodes run
    o = {(m.episode, m.step): np.array(m.data) for m in obs}
    a = {(m.episode, m.step): np.array(m.data) for m in acts}
    stamps = {(m.episode, m.step): (m.header.stamp.sec, m.header.stamp.nanosec) for m in obs}
    assert all(stamps[k] == (m.header.stamp.sec, m.header.stamp.nanosec) for m in acts for k in [(m.episode, m.step)]
               if k in stamps)  # an action carries its observation's stamp
    # every s_t was evaluated with the a_{t-1} of its own step, by the monitor's count ...
    assert vals()["prev_action_mismatch"] == "0" and vals()["observations_missed"] == "0", vals()
    steps = [(r.episode, r.step) for r in reps]
    assert len(set(steps)) == len(steps) >= 150 and set(steps) <= {(0, t) for t in range(200)}
    checked = 0
    for r in reps:
        k = (r.episode, r.step)
        if k not in o or (r.step > 0 and (0, r.step - 1) not in a):
            continue  # this test's subscriber missed the message (see above); the monitor did not
        prev = model.reset_action if r.step == 0 else a[(0, r.step - 1)]
        A = model.dynamics(o[k], prev)  # the shipped model's N sees a_{t-1}: the pairing shows in rho too
        want = model.decode((np.eye(3) + A) @ model.encode(prev))
        np.testing.assert_allclose(r.predicted_action, np.clip(want, model.action_low, model.action_high), atol=1e-9)
        assert r.spectral_radius == pytest.approx(float(np.abs(np.linalg.eigvals(np.eye(3) + A)).max()), abs=1e-9)
        checked += 1
    assert checked >= 150  # ... and by the predicted actions, recomputed here from the recorded actions
    assert mon.sigint(20) == 0 and ctl.sigint(20) == 0
