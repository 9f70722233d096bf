# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor and the sim record a run to MCAP; salsa-analyze opens it and its numbers match."""
import json

import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")


def test_recorded_bags_open_in_analyze_and_match_published(ros_domain, procs, harness_factory, ros_model_path,
                                                           tmp_path):
    from std_msgs.msg import Float64

    from salsa_ros import load_model
    from salsa_ros.tools.analyze import analyze_run
    from salsa_ros.ros.recording import read_run
    from salsa_ros.runtime.stability import local_stability

    h = harness_factory(ros_domain)
    published = h.collect(Float64, "/salsa/spectral_radius", depth=1000)
    mon_bag, sim_bag = tmp_path / "mon_bag", tmp_path / "sim_bag"
    margs = ["--params-file", PARAMS, "-p", f"model_file:={ros_model_path}", "-p", "detector:=rho_persistence"]
    mon = procs(node_cmd("monitor_node", *margs, "-p", f"record_path:={mon_bag}"), ros_domain, "monitor")
    ctl = procs(node_cmd("controller_node", *margs), ros_domain, "controller")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    # The sim starts last, once monitor and controller are in the graph on both topics: a lockstep
    # episode takes well under a second, less than DDS discovery can take on a loaded machine.
    node = h.node
    assert h.spin_until(lambda: node.count_subscribers("/salsa/observation") >= 2
                        and node.count_subscribers("/salsa/executed_action") >= 1
                        and node.count_publishers("/salsa/action") >= 1, 60), mon.output() + ctl.output()
    sim = procs(node_cmd("sim_node", "--params-file", PARAMS, "-p", "max_episodes:=1", "-p", "seed:=3",
                         "-p", "wait_for_subscribers:=2", "-p", f"record_path:={sim_bag}"), ros_domain, "sim")
    assert sim.wait_for_output("lockstep mode", 60), sim.output()
    assert h.spin_until(lambda: not sim.alive(), 120), sim.output()
    assert sim.wait(10) == 0, sim.output()
    h.spin_for(0.5)
    for p in (ctl, mon):
        assert p.sigint(20) == 0, p.output()  # closing the recorder on shutdown finishes the file

    model = load_model(ros_model_path)
    mon_run = read_run(mon_bag, action_topic="/salsa/executed_action")  # what the shipped monitor reads
    sim_run = read_run(sim_bag)
    assert len(sim_run.obs) == 200  # one full Pendulum episode, every step recorded by the sim
    assert len(mon_run.obs) >= 150  # the monitor may miss a few under load (KEEP_LAST queues)
    # The monitor's recorded rho is rho(I + A_t) of the recorded observation and previous action.
    want = local_stability(model.dynamics(mon_run.obs, mon_run.prev_action)).spectral_radius
    np.testing.assert_allclose(mon_run.rho, want, atol=1e-9)
    # ... and what it published on /salsa/spectral_radius is what it recorded (the test's
    # subscriber may have joined a step or two late, so compare published -> recorded).
    pub = np.array([m.data for m in published])
    assert len(pub) >= 0.9 * len(mon_run.rho)
    assert np.all(np.min(np.abs(pub[:, None] - mon_run.rho[None, :]), axis=1) < 1e-12)
    # The two recorders saw the same observations (the monitor's are a subset of the sim's).
    d = np.min(np.abs(mon_run.obs[:, None, :] - sim_run.obs[None, :, :]).max(-1), axis=1)
    assert d.max() < 1e-12
    files = analyze_run(ros_model_path, mon_bag, tmp_path / "fig", figures=["timeseries", "rho_vs_action_diff"],
                        gif=False, action_topic="/salsa/executed_action")
    assert any(f.endswith(".png") for f in files)
    summary = json.loads((tmp_path / "fig" / "summary.json").read_text())
    assert summary["rho_recorded_max_abs_diff"] < 1e-9
