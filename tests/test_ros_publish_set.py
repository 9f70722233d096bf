# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor's default publish set (lean, for 1 kHz loops) on a real node, read by real rclpy subscribers.

spectral_radius and the report every evaluation (the report packed to CDR bytes by ReportPacker and
published as bytes: what arrives must equal an in-process monitor fed the same inputs), at_risk only when it
changes (and after a reset), eig_imag not at all. publish_set:=full is tests/test_ros_monitor.py's rig.
"""
import numpy as np
import pytest

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros

N = 25


def test_lean_set_rho_and_reports_every_evaluation_risk_on_change(ros_domain, procs, harness_factory,
                                                                  ros_model_path):
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Bool, Float64, Float64MultiArray
    from std_srvs.srv import Trigger

    from salsa_ros import load_model
    from salsa_ros.ros.nodes import fill_array
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.risk import RiskConfig
    # raise_threshold -100, one step: the first evaluation raises the flag, and it stays raised
    params = ["raise_threshold:=-100.0", "clear_threshold:=-100.0", "raise_steps:=1", "kreiss_every:=4"]
    mon = procs(node_cmd("monitor_node", *sum((["-p", a] for a in [f"model_file:={ros_model_path}", *params]), [])),
                ros_domain, "monitor")
    assert mon.wait_for_output(r"monitoring model", 60), mon.output()
    h = harness_factory(ros_domain)
    rho, reps = h.collect(Float64, "/salsa/spectral_radius"), h.collect(StabilityReport, "/salsa/report")
    imag, risk = h.collect(Float64MultiArray, "/salsa/eig_imag"), h.collect(Bool, "/salsa/at_risk")
    pub = h.publisher(Float64MultiArray, "/salsa/observation", 100)
    assert h.wait_for_subscribers(pub, 1, 30)
    h.spin_for(0.5)
    mirror = StabilityMonitor(load_model(ros_model_path), RiskConfig(-100.0, -100.0, 1, 5), kreiss_every=4)
    rng = np.random.default_rng(5)
    obs = rng.normal(size=(2 * N, 3))
    mine = []

    def send(rows):
        for o in rows:
            pub.publish(fill_array(Float64MultiArray(), o))
            mine.append(mirror.on_observation(o, 0.0))
            h.spin_for(0.02)

    send(obs[:N])
    assert h.spin_until(lambda: len(reps) == N and len(rho) == N, 20), (len(reps), len(rho))
    h.spin_for(0.3)
    assert len(risk) == 1 and risk[0].data is True, [m.data for m in risk]  # raised once, not N times
    cli = h.node.create_client(Trigger, "/monitor/reset")
    assert h.spin_until(cli.service_is_ready, 20)
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done, 10) and fut.result().success
    mirror.reset()
    send(obs[N:])
    assert h.spin_until(lambda: len(reps) == 2 * N, 20), len(reps)
    h.spin_for(0.3)
    # ~/reset latches False at once (a late subscriber must not get the old flag), then the restarted
    # detector's first flag goes out again
    assert [m.data for m in risk] == [True, False, True]
    assert imag == []
    for got, want, r in zip(reps, mine, rho):
        assert got.seq == want.seq and got.regime == want.regime and got.detector == want.detector
        assert got.model_id == want.model_id and got.at_risk == want.at_risk
        np.testing.assert_allclose([got.spectral_radius, got.spectral_radius_a, got.max_imag, got.manifold_gap,
                                    got.action_spectral_radius, r.data],
                                   [want.spectral_radius, want.spectral_radius_a, want.max_imag, want.manifold_gap,
                                    want.action_spectral_radius, want.spectral_radius], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.eig_real, want.eigenvalues.real, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.predicted_action, want.predicted_action, rtol=0, atol=1e-12)
        if (want.seq - 1) % 4:  # every fourth evaluation carries one (unless the executor was busy: skipped)
            assert np.isnan(got.kreiss)
    assert sum(not np.isnan(g.kreiss) for g in reps) >= N // 4
    assert reps[0].header.stamp.sec > 0
