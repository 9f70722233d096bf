# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The chatter readout through the monitor node (issue 26): report.chatter and the diagnostics WARN.

The node runs as its own process with the shipped config/pendulum.yaml (chatter_window 40, deadband 0.1,
chatter_warn 0.75) and a risk detector whose thresholds are out of reach, so a WARN can only be the chatter's.
"""
import math

import pytest
import yaml

from ros_utils import harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros


def _arr(values, tag):
    from salsa_ros.ros.nodes import fill_array
    from salsa_ros.runtime.monitor_core import make_tag
    from std_msgs.msg import Float64MultiArray
    return fill_array(Float64MultiArray(), [float(v) for v in values], make_tag(*tag))


def _status(msg) -> dict:
    st = msg.status[0]
    return {"level": st.level[0] if isinstance(st.level, bytes) else int(st.level), "message": st.message,
            **{kv.key: kv.value for kv in st.values}}


def _drive(h, pubs, episode, actions):
    """Publish tagged (s_t, a_t) pairs of one episode, the pole upright."""
    obs, act = pubs
    for t, a in enumerate(actions):
        obs.publish(_arr([1.0, 0.0, 0.0], (episode, t)))
        act.publish(_arr([a], (episode, t)))
        h.spin_for(0.002)


def test_alternating_command_warns_and_a_steady_one_does_not(ros_domain, procs, harness_factory):  # noqa: F811
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    args = ["--params-file", "config/pendulum.yaml", "-p", "detector:=rho_persistence", "-p", "raise_threshold:=50.0",
            "-p", "clear_threshold:=49.0", "-p", "diagnostics_rate:=5.0", "-p", "kreiss_every:=0",
            # no forecast (ms per step): 80 steps arrive in 0.2 s, and behind them an a_(t-1) can wait longer than
            # pair_timeout, so s_t would pair with an older action (seen beside a live benchmark)
            "-p", "forecast_plant:=''", "-p", "pair_timeout:=30.0"]
    proc = procs(node_cmd("monitor_node", *args), ros_domain, "monitor")
    assert proc.wait_for_output("monitoring model", 60), proc.output()
    h = harness_factory(ros_domain)
    reports = h.collect(StabilityReport, "/salsa/report")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    params = yaml.safe_load(open("config/pendulum.yaml"))["/**/monitor"]["ros__parameters"]
    pubs = (h.publisher(Float64MultiArray, "/" + params["observation_topic"], 1000),
            h.publisher(Float64MultiArray, "/" + params["action_topic"], 1000))  # the executed action there
    assert all(h.wait_for_subscribers(p, 1, 30) for p in pubs)

    _drive(h, pubs, 1, [(-1.0) ** t for t in range(80)])  # ±1 N·m every step: chatter
    assert h.spin_until(lambda: len(reports) >= 80, 30), f"{len(reports)} reports"
    ch = [r.chatter for r in reports]
    # a_{t-1} at step t: a full window of 40 reversal opportunities first at step 41
    assert all(math.isnan(c) for c in ch[:41]) and all(c == 1.0 for c in ch[41:80]), ch
    n = len(diag)
    assert h.spin_until(lambda: any("chatter" in _status(m)["message"] for m in diag[n:]), 10), proc.output()
    d = next(_status(m) for m in diag[n:] if "chatter" in _status(m)["message"])
    assert d["level"] == 1 and d["chatter"] == "1.0" and d["chatter_warn"] == "0.75" and d["chatter_raised"] == "1"

    _drive(h, pubs, 2, [0.5 + 0.001 * t for t in range(80)])  # a slow ramp: no reversal
    assert h.spin_until(lambda: len(reports) >= 160, 30), f"{len(reports)} reports"
    assert all(r.chatter == 0.0 for r in reports[121:160])
    n = len(diag)
    assert h.spin_until(lambda: len(diag) > n + 1, 10)
    last = _status(diag[-1])
    assert last["level"] == 0 and "chatter" not in last["message"] and last["chatter"] == "0.0", last
