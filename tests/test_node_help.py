# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""`--help` on a node prints usage and exits 0 without starting a node (no DDS traffic)."""
import os
import subprocess
import sys

import pytest

from ros_utils import REPO, ros_domain  # noqa: F401


@pytest.mark.parametrize("module,first", [("monitor_node", "stability monitor"), ("sim_node", "gymnasium"),
                                          ("controller_node", "SALSA model")])
def test_help_prints_usage_and_exits(module, first, ros_domain):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(ros_domain))
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    r = subprocess.run([sys.executable, "-m", f"salsa_ros.ros.nodes.{module}", "--help"], env=env, cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: ros2 run salsa_ros ")
    assert first in r.stdout
    assert "cannot start" not in r.stdout + r.stderr  # it did not try to build the node
