# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Steps the step tags show never arrived are a diagnostics WARN, not only a counter (issue 24.5)."""
import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401
from test_ros_input_health import _obs, _start, _until

pytestmark = pytest.mark.ros


def test_steps_missing_from_the_tags_turn_diagnostics_warn_then_clear(
        ros_domain, procs, harness_factory, ros_model_path):
    """Episode 0's steps 0-2 and 43-45 arrive, 3-42 never do (lost upstream, say): WARN naming the 40 steps while
    it is recent; after the throughput window with nothing new missing, the WARN goes and the count stays."""
    mon, h, diag = _start(procs, ros_domain, harness_factory, ros_model_path, "throughput_window:=1.5")
    from std_msgs.msg import Float64MultiArray
    pub = h.node.create_publisher(Float64MultiArray, "/salsa/observation", 100)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    for step in [0, 1, 2, 43, 44, 45]:
        pub.publish(_obs([0.3, -0.2, 0.5], (0, step)))
        h.spin_for(0.02)
    warn = _until(h, diag, lambda v: "never arrived" in v["message"], 5)
    assert warn is not None and warn["level"] >= 1, [d.status[0].message for d in diag[-8:]]  # ERROR if at risk
    assert warn["message"].startswith("40 observation step(s) never arrived") or \
        "; 40 observation step(s) never arrived" in warn["message"], warn["message"]
    assert warn["observations_missed"] == "40"
    ok = _until(h, diag, lambda v: "never arrived" not in v["message"], 15)
    assert ok is not None and ok["observations_missed"] == "40"  # counted for good, WARN while recent
    assert mon.sigint(20) == 0 and "Traceback" not in mon.output()
