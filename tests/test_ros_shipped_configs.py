# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The CartPole, LunarLander and BipedalWalker parameter files as a user runs them: sim, controller and monitor as
processes with the file alone (its shipped model, its detector), one lockstep episode, checked against
the same episode computed offline."""
import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401
from salsa_ros.ros.nodes import node_params
from test_ros_sim_controller import offline_returns

pytestmark = pytest.mark.ros

# config -> (episode seed fixed in advance, whether the config's flag may rise on it); CartPole's alarm (the
# calibrated obs_novelty, 1 false alarm per hour of the benchmark's noisy nominal operation) on the sim's
# noise-free episode
CASES = {"cartpole.yaml": (11, False), "lunarlander.yaml": (11, None), "bipedalwalker.yaml": (11, None)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_parameter_file_runs_its_shipped_model_in_lockstep(name, ros_domain, procs, harness_factory):
    from salsa_msgs.msg import EpisodeEvent, StabilityReport

    from salsa_ros import load_model
    from salsa_ros.runtime.risk import RiskConfig, RiskFlag
    from salsa_ros.tools.faults import FaultSchedule
    seed, may_raise = CASES[name]
    params = str(REPO / "config" / name)
    mon_p, sim_p = node_params(params, "monitor"), node_params(params, "sim")
    model = load_model(REPO / mon_p["model_file"])
    h = harness_factory(ros_domain)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    # transient-local as the sim offers it: the events arrive even if this harness matches the sim late
    events = h.collect(EpisodeEvent, "/salsa/episode", qos=QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    reports = h.collect(StabilityReport, "/salsa/report", depth=2000)
    # The monitor is passive; the file's sim starts episode 0 only once the monitor and the controller both
    # hear its observations (wait_for_subscribers: 2), so the order of the sim and the controller does not
    # matter. The monitor first, heard by this harness, else its report on s_0 can be lost to the harness.
    assert sim_p["wait_for_subscribers"] == 2
    mon = procs(node_cmd("monitor_node", "--params-file", params), ros_domain, "monitor")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    assert h.spin_until(lambda: h.node.count_publishers("/salsa/report") >= 1, 60), mon.output()
    h.spin_for(1.0)
    procs(node_cmd("controller_node", "--params-file", params), ros_domain, "controller")
    sim = procs(node_cmd("sim_node", "--params-file", params, "-p", "max_episodes:=1", "-p", f"seed:={seed}"),
                ros_domain, "sim")
    assert sim.wait_for_output("lockstep mode", 60), sim.output()
    ended = (EpisodeEvent.TERMINATED, EpisodeEvent.TRUNCATED)
    assert h.spin_until(lambda: any(e.event in ended for e in events), 180), "no episode end:\n" + sim.output()
    assert sim.wait(30) == 0, sim.output()
    rets, rhos = offline_returns(model, sim_p["env_id"], seed, 1, FaultSchedule.from_strings())
    missing = sorted(set(range(len(rhos))) - {r.step for r in reports})
    assert h.spin_until(lambda: len(reports) >= len(rhos), 30), (len(reports), len(rhos), missing[:10])
    ends = [e for e in events if e.event in ended]
    assert [(e.episode, e.seed) for e in ends] == [(0, seed)], events
    assert ends[0].episode_return == pytest.approx(rets[0], rel=1e-9, abs=1e-9)
    # every step evaluated once, in order, with the shipped model (reliable, depth 1000 in the file)
    assert [r.step for r in reports] == list(range(len(rhos)))
    assert {r.model_id for r in reports} == {model.model_id}
    np.testing.assert_allclose([r.spectral_radius for r in reports], rhos, rtol=0, atol=1e-9)
    # the flag follows the file's detector: on those radii for rho_persistence; else on the detector's own score
    # (a calibrated density: config/cartpole_calibration.yaml), reported on every step
    flag = RiskFlag(RiskConfig(mon_p["raise_threshold"], mon_p["clear_threshold"], mon_p["raise_steps"],
                               mon_p["clear_steps"]))
    if mon_p["detector"] == "rho_persistence":
        want = flag.run(rhos)
    else:
        scores = [r.risk_score for r in reports]
        assert np.isfinite(scores).all()
        want = flag.run(scores)
    assert [r.at_risk for r in reports] == want
    assert {r.detector for r in reports} == {mon_p["detector"]}
    if may_raise is False:
        assert not any(want)
