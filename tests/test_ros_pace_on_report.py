# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The lockstep sim paced on the monitor's reports as well as the controller's actions (pace_on_report)."""
import time

import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros


def test_sim_waits_for_the_report_of_each_step_then_times_out(ros_domain, procs, harness_factory):
    """This harness is controller and monitor: an action alone does not step the sim while the report on that
    step is missing; the report steps it; without any report the step goes on after report_timeout, counted."""
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros.ros.nodes import fill_array, msg_tag
    from salsa_ros.runtime.monitor_core import make_tag
    h = harness_factory(ros_domain)
    obs = h.collect(Float64MultiArray, "/salsa/observation")
    act = h.publisher(Float64MultiArray, "/salsa/action")
    rep = h.publisher(StabilityReport, "/salsa/report")
    sim = procs(node_cmd("sim_node", "-p", "env_id:=Pendulum-v1", "-p", "max_episodes:=1", "-p",
                         "pace_on_report:=salsa/report", "-p", "report_timeout:=1.5", "-p", "wait_for_subscribers:=1"),
                ros_domain, "sim")
    assert h.spin_until(lambda: h.node.count_subscribers("/salsa/report") >= 1, 60), sim.output()
    assert h.wait_for_subscribers(act, 1, 30) and h.wait_for_subscribers(rep, 1, 30)
    h.spin_for(0.5)
    assert h.spin_until(lambda: any(msg_tag(m) == (0, 0) for m in obs), 30), sim.output()

    def send_action(step):
        act.publish(fill_array(Float64MultiArray(), [0.0], make_tag(0, step)))

    def send_report(step):
        r = StabilityReport()
        r.episode, r.step = 0, step
        rep.publish(r)

    send_action(0)
    h.spin_for(0.8)
    assert not any(msg_tag(m) == (0, 1) for m in obs), "stepped on the action alone"
    send_report(0)
    assert h.spin_until(lambda: any(msg_tag(m) == (0, 1) for m in obs), 10), sim.output()
    send_report(1)  # the report first, then the action: steps at once
    h.spin_for(0.3)
    t = time.monotonic()
    send_action(1)
    assert h.spin_until(lambda: any(msg_tag(m) == (0, 2) for m in obs), 10)
    assert time.monotonic() - t < 1.0
    t = time.monotonic()
    send_action(2)  # no report on step 2: the sim goes on after report_timeout (1.5 s) and says so
    assert h.spin_until(lambda: any(msg_tag(m) == (0, 3) for m in obs), 10), sim.output()
    assert 1.4 <= time.monotonic() - t <= 5.0
    assert "no report on episode 0 step 2 within 1.5 s (pace_on_report); stepping on; 1 so far" in sim.output()
