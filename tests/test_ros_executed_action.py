# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The executed action (issue 27 item 3): the sim publishes what it applied, and the shipped wiring feeds it to the
monitor, so a sim-side actuator fault reaches the residual channel; fed the command, the residual is blind."""
import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401
from salsa_ros.ros.nodes import node_params

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")
GAIN = 0.3


def test_actuator_fault_reaches_the_residual_through_the_executed_action(ros_domain, procs, harness_factory):
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros import load_model
    from salsa_ros.runtime.monitor_core import parse_tag
    assert node_params(PARAMS, "monitor")["action_topic"] == "salsa/executed_action"  # the shipped wiring
    model = load_model(REPO / node_params(PARAMS, "monitor")["model_file"])
    h = harness_factory(ros_domain)
    obs = h.collect(Float64MultiArray, "/salsa/observation", depth=1000)
    cmds = h.collect(Float64MultiArray, "/salsa/action", depth=1000)
    executed = h.collect(Float64MultiArray, "/salsa/executed_action", depth=1000)
    wired = h.collect(StabilityReport, "/salsa/report", depth=1000)
    blind = h.collect(StabilityReport, "/cmd/salsa/report", depth=1000)
    margs = ["--params-file", PARAMS, "-p", "detector:=rho_persistence", "-p", "kreiss_every:=0"]
    mon = procs(node_cmd("monitor_node", *margs), ros_domain, "monitor")
    # the same monitor fed the controller's command (the wiring before issue 27), in its own namespace
    cmd_mon = procs(node_cmd("monitor_node", *margs, "-r", "__ns:=/cmd", "-p", "observation_topic:=/salsa/observation",
                             "-p", "action_topic:=/salsa/action", "-p", "episode_topic:=/salsa/episode"),
                    ros_domain, "monitor_cmd")
    for p in (mon, cmd_mon):
        assert p.wait_for_output("monitoring model", 60), p.output()
    # The lockstep sim waits for the controller only and a 200-step episode takes about a second, so
    # everything else is in the graph first: the controller (whose commands the second monitor reads)
    # before the sim, which starts once its four observation subscribers are matched.
    ctl = procs(node_cmd("controller_node", "--params-file", PARAMS), ros_domain, "controller")
    node = h.node
    assert h.spin_until(lambda: node.count_publishers("/salsa/report") >= 1
                        and node.count_publishers("/cmd/salsa/report") >= 1
                        and node.count_publishers("/salsa/action") >= 1
                        and node.count_subscribers("/salsa/action") >= 2
                        and node.count_subscribers("/salsa/executed_action") >= 2, 60), \
        mon.output() + cmd_mon.output() + ctl.output()
    h.spin_for(2.0)
    sim = procs(node_cmd("sim_node", "--params-file", PARAMS, "-p", "max_episodes:=1", "-p", "seed:=4",
                         "-p", f"fault_action_gain:=[{GAIN}]", "-p", "wait_for_subscribers:=4"), ros_domain, "sim")
    assert sim.wait_for_output("lockstep mode", 60), sim.output()
    assert h.spin_until(lambda: not sim.alive(), 120), sim.output()
    assert sim.wait(10) == 0, sim.output()
    assert h.spin_until(lambda: len(wired) >= 200 and len(blind) >= 200, 30), (len(wired), len(blind))
    h.spin_for(0.5)

    def by_tag(msgs):
        return {parse_tag(m.layout.dim[0].label): np.array(m.data) for m in msgs}
    o, c, x = by_tag(obs), by_tag(cmds), by_tag(executed)
    # the sim publishes what it applied, with the action's step tag: gain * command, clipped
    common = sorted(set(c) & set(x))
    assert len(common) >= 190, len(common)
    for k in common:
        np.testing.assert_allclose(x[k], np.clip(GAIN * c[k], -2.0, 2.0), rtol=0, atol=1e-12)
    assert max(abs(c[k][0] - x[k][0]) for k in common) > 0.1
    # the wired monitor: each residual is executed a_t minus the model's a_t from s_t and the executed a_{t-1}
    want = []
    for (ep, t) in sorted(x):
        prev = x.get((ep, t - 1), model.reset_action) if t > 0 else model.reset_action
        if (ep, t) in o:
            want.append(float(np.linalg.norm(x[(ep, t)] - model.fast.step(o[(ep, t)], prev).action)))
    want = np.array(want)
    got = np.array([r.action_residual_norm for r in wired if np.isfinite(r.action_residual_norm)])
    assert len(got) >= 150
    assert np.all(np.min(np.abs(got[:, None] - want[None, :]), axis=1) < 1e-9)
    assert np.mean(got > 1e-3) > 0.9 and got.max() > 0.1
    # the monitor fed the command: the residual is 0 by construction, the fault does not reach it
    blind_res = np.array([r.action_residual_norm for r in blind if np.isfinite(r.action_residual_norm)])
    assert len(blind_res) >= 150 and blind_res.max() < 1e-9, (len(blind), blind_res[:10])
