# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""How long a subscriber that joins a running full-speed lockstep loop waits for its first messages.

Issue 25 saw a monitor started after a full-speed lockstep sim publish nothing for 3.5 s. This starts the
shipped controller and a lockstep sim (config/pendulum.yaml, ``wait_for_subscribers: 1``: the controller
alone paces it), lets it run two episodes, then starts ``--joins`` fresh processes one after the other, each
a plain rclpy node (no salsa_ros code) with reliable, depth-1000 subscriptions to ``/salsa/observation``
and ``/salsa/executed_action`` (the monitor's, as the shipped file sets them). Each prints the seconds
from its subscriptions' creation to its first message on each topic.

    .venv/bin/python bench/late_join.py --joins 6

Loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), its own ROS_DOMAIN_ID.
"""
from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

PROBE = r'''
import json, time
t0 = time.monotonic()
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("late_joiner")
first = {}
q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
for topic in ("/salsa/observation", "/salsa/executed_action"):
    node.create_subscription(Float64MultiArray, topic, lambda m, t=topic: first.setdefault(t, time.monotonic()), q)
t_up = time.monotonic()
while len(first) < 2 and time.monotonic() - t_up < 20:
    rclpy.spin_once(node, timeout_sec=0.01)
print(json.dumps({"start_s": round(t_up - t0, 2), **{k: round(v - t_up, 2) for k, v in sorted(first.items())}}))
'''


def main(argv=None) -> int:
    from ros_utils import PY, DomainLease, NodeProcess, child_env, node_cmd
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--joins", type=int, default=6)
    ap.add_argument("--log-dir", default="/tmp", help="where the controller's and sim's logs go")
    a = ap.parse_args(argv)
    lease = DomainLease()
    env = child_env(lease.domain_id)
    params = str(REPO / "config" / "pendulum.yaml")
    logs = Path(a.log_dir)
    ctl = NodeProcess(node_cmd("controller_node", "--params-file", params), env, logs / "late_join_controller.log")
    sim = NodeProcess(node_cmd("sim_node", "--params-file", params, "-p", "wait_for_subscribers:=1"), env,
                      logs / "late_join_sim.log")
    try:
        if not sim.wait_for_output("episode 2 ", 180):
            print(sim.output()[-2000:], file=sys.stderr)
            return 1
        for _ in range(a.joins):
            out = subprocess.run([PY, "-c", PROBE], env=env, capture_output=True, text=True, timeout=60)
            print(out.stdout.strip() or out.stderr.strip()[-500:])
    finally:
        for p in (sim, ctl):
            p.proc.send_signal(signal.SIGINT)
        for p in (sim, ctl):
            p.wait(10)
            p.kill()
        lease.release()
    return 0


if __name__ == "__main__":
    sys.exit(main())
