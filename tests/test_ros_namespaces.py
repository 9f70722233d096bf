# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Two robots in one domain, each sim + controller + monitor under its own namespace (`-r __ns:=/rN`),
from the same parameter file: each monitor evaluates only its own robot's observations."""
import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros

# pendulum_h3.npz's configuration: its A_t is a function of s_t alone, so each report's rho is checked from the
# recorded observation without the actions (config/pendulum.yaml's model also sees a_{t-1})
PARAMS = str(REPO / "config" / "pendulum_h3.yaml")


def test_two_namespaced_robots_side_by_side(ros_domain, procs, harness_factory):
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros import load_model
    from salsa_ros.runtime.monitor_core import parse_tag
    h = harness_factory(ros_domain)
    obs, reps = {}, {}
    for ns in ("r1", "r2"):
        obs[ns] = h.collect(Float64MultiArray, f"/{ns}/salsa/observation", key=f"{ns}/obs")
        reps[ns] = h.collect(StabilityReport, f"/{ns}/salsa/report", key=f"{ns}/rep")
    started = {}
    for ns in ("r1", "r2"):
        remap = ["-r", f"__ns:=/{ns}"]
        started[ns, "monitor"] = procs(node_cmd("monitor_node", "--params-file", PARAMS, *remap), ros_domain,
                                       f"mon_{ns}")
        started[ns, "controller"] = procs(node_cmd("controller_node", "--params-file", PARAMS, *remap), ros_domain,
                                          f"ctl_{ns}")
    node = h.node
    assert h.spin_until(lambda: all(node.count_subscribers(f"/{ns}/salsa/observation") >= 2
                                    and node.count_publishers(f"/{ns}/salsa/report") >= 1 for ns in ("r1", "r2")),
                        60), started["r1", "monitor"].output()
    h.spin_for(1.0)  # matching follows discovery; two episodes so that a late match still leaves one
    for ns, seed in (("r1", 11), ("r2", 12)):
        started[ns, "sim"] = procs(node_cmd("sim_node", "--params-file", PARAMS, "-r", f"__ns:=/{ns}",
                                            "-p", "max_episodes:=2", "-p", f"seed:={seed}",
                                            "-p", "wait_for_subscribers:=3"), ros_domain, f"sim_{ns}")
    assert h.spin_until(lambda: not started["r1", "sim"].alive() and not started["r2", "sim"].alive(), 120)
    h.spin_for(0.5)
    model = load_model(REPO / "salsa_ros" / "models" / "pendulum_h3.npz")
    seen = {}
    for ns in ("r1", "r2"):
        seen[ns] = {parse_tag(m.layout.dim[0].label): np.array(m.data) for m in obs[ns] if m.layout.dim}
        assert len(reps[ns]) >= 150, (ns, len(reps[ns]))
    matched = 0
    for ns, other in (("r1", "r2"), ("r2", "r1")):
        for r in reps[ns]:
            key = (r.episode, r.step)
            if key not in seen[ns] or key not in seen[other]:
                continue
            mine = float(np.abs(np.linalg.eigvals(np.eye(3) + model.dynamics(seen[ns][key]))).max())
            theirs = float(np.abs(np.linalg.eigvals(np.eye(3) + model.dynamics(seen[other][key]))).max())
            assert r.spectral_radius == pytest.approx(mine, abs=1e-9)  # its own robot's observation
            if abs(mine - theirs) > 1e-6:
                assert r.spectral_radius != pytest.approx(theirs, abs=1e-9)
            matched += 1
    assert matched >= 200
    for (ns, name), p in started.items():
        if name != "sim":
            assert p.sigint(20) == 0, p.output()
