# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The nodes' executor built while a SIGINT shuts the context down: its __init__ raises (the node treats that
as the stop), and the half-built object must not print "Exception ignored ... _sigint_gc" when it is collected
(a fresh-clone run: the sim's output carried that traceback after a SIGINT 0.07 s after start)."""
import subprocess
import sys

import pytest

from ros_utils import DomainLease, child_env

SCRIPT = """
import gc, rclpy
from salsa_ros.ros.nodes import quiet_single_threaded_executor
from rclpy.executors import SingleThreadedExecutor
ctx = rclpy.Context(); rclpy.init(context=ctx); rclpy.shutdown(context=ctx)
cls = {cls}
try:
    cls(context=ctx)
except Exception as e:
    print("raised", type(e).__name__)
gc.collect()
print("end")
"""


@pytest.mark.parametrize("cls, quiet", [("SingleThreadedExecutor", False), ("quiet_single_threaded_executor()", True)])
def test_an_executor_built_on_a_shut_down_context_is_collected_quietly(cls, quiet):
    lease = DomainLease()  # rclpy.init makes a DDS context: loopback and a domain of its own
    try:
        r = subprocess.run([sys.executable, "-c", SCRIPT.format(cls=cls)], capture_output=True, text=True,
                           timeout=60, env=child_env(lease.domain_id))
    finally:
        lease.release()
    assert r.returncode == 0, r.stderr
    assert "raised RCLError" in r.stdout and "end" in r.stdout  # __init__ did fail: the case is real
    # rclpy's own class prints the AttributeError from __del__ (the case can fail); ours does not
    assert ("_sigint_gc" in r.stderr) is not quiet, r.stderr
