# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The controller node runs a foreign policy (ONNX) with step tags while the monitor watches a SALSA model."""
import numpy as np
import pytest
import torch

from ros_utils import harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros

K = [[-2.0, -0.3, -0.9]]
"""Pendulum-v1 policy a = clip(K s, -2, 2)."""


def offline_return(seed: int) -> float:
    from salsa_ros.tools.envs import make_env
    env = make_env("Pendulum-v1")
    obs, _ = env.reset(seed=seed)
    ret, done = 0.0, False
    while not done:
        a = np.clip(np.asarray(K) @ np.asarray(obs, dtype=np.float32).astype(np.float64), -2, 2)
        obs, r, te, tr, _ = env.step(a.astype(np.float32))
        ret, done = ret + float(r), te or tr
    return ret


def test_controller_runs_an_onnx_policy_with_tags_and_the_monitor_reports_on_it(
        ros_domain, procs, harness_factory, ros_model_path, tmp_path):
    from salsa_msgs.msg import EpisodeEvent, StabilityReport
    from std_msgs.msg import Float64MultiArray
    lin = torch.nn.Linear(3, 1, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor(K))
    onnx = tmp_path / "policy.onnx"
    torch.onnx.export(lin, (torch.zeros(1, 3),), str(onnx), input_names=["obs"], dynamic_axes={"obs": {0: "n"}},
                      dynamo=False)
    h = harness_factory(ros_domain)
    events = h.collect(EpisodeEvent, "/salsa/episode")
    actions = h.collect(Float64MultiArray, "/salsa/action", depth=1000)
    reports = h.collect(StabilityReport, "/salsa/report", depth=1000)
    seed = 7
    # monitor and controller first, the sim once this harness hears both: it then sees every action
    mon = procs(node_cmd("monitor_node", "-p", f"model_file:={ros_model_path}", "-p", "qos_reliability:=reliable",
                         "-p", "qos_depth:=1000"), ros_domain, "monitor")
    ctl = procs(node_cmd("controller_node", "-p", f"policy_file:={onnx}", "-p", f"model_file:={ros_model_path}",
                         "-p", "qos_depth:=1000"), ros_domain, "controller")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    assert ctl.wait_for_output("controlling with model onnx:", 60), ctl.output()
    assert h.spin_until(lambda: h.node.count_publishers("/salsa/report") >= 1
                        and h.node.count_publishers("/salsa/action") >= 1, 60)
    h.spin_for(1.0)
    sim = procs(node_cmd("sim_node", "-p", "env_id:=Pendulum-v1", "-p", "max_episodes:=1", "-p", f"seed:={seed}",
                         "-p", "qos_depth:=1000", "-p", "wait_for_subscribers:=2"), ros_domain, "sim")
    assert h.spin_until(lambda: not sim.alive(), 120), sim.output() + ctl.output()
    assert sim.wait(10) == 0, sim.output()
    h.spin_for(0.5)
    end = [e for e in events if e.event == EpisodeEvent.TRUNCATED]
    assert len(end) == 1 and end[0].step == 200
    # every step was the ONNX policy's action: the lockstep return equals the offline loop's
    assert end[0].episode_return == pytest.approx(offline_return(seed), rel=1e-6)
    labels = [a.layout.dim[0].label for a in actions if a.layout.dim]
    # the observation's step tags, copied (a re-published s_0, under load, is answered again with its own tag)
    assert list(dict.fromkeys(labels)) == [f"salsa:0:{k}" for k in range(200)], labels[:3]
    assert len(reports) >= 150 and {r.step for r in reports} >= {1, 100, 199}  # the monitor paired s_t, a_{t-1}
    assert ctl.sigint(20) == 0 and mon.sigint(20) == 0
    for p in (ctl, mon, sim):
        assert "Traceback" not in p.output(), p.output()


def test_controller_with_a_bad_policy_file_stops_in_one_line(ros_domain, procs, tmp_path):
    bad = tmp_path / "policy.onnx"
    bad.write_bytes(b"garbage")
    ctl = procs(node_cmd("controller_node", "-p", f"policy_file:={bad}"), ros_domain, "controller")
    assert ctl.wait(60) == 1, ctl.output()
    out = ctl.output()
    assert "is not an ONNX model onnxruntime can run" in out and "Traceback" not in out, out
