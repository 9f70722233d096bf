# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""sim + controller + monitor as processes: lockstep equals an offline loop, faults, realtime."""
from pathlib import Path

import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401
from salsa_ros.ros.nodes import node_params

PENDULUM_MONITOR = node_params(Path(__file__).resolve().parents[1] / "config" / "pendulum.yaml", "monitor")

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")


def offline_returns(model, env_id, seed, n_episodes, schedule):
    """What the lockstep sim + controller must produce, computed in one loop without ROS (tools.sim_offline)."""
    from salsa_ros.runtime.stability import local_stability
    from salsa_ros.tools.sim_offline import run_offline
    run = run_offline(model, env_id, seed, n_episodes, schedule)
    first = np.r_[True, run.episode[1:] != run.episode[:-1]]
    prev = np.where(first[:, None], model.reset_action, np.roll(run.command, 1, axis=0))
    rhos = [float(local_stability(model.fast.dynamics(o, p)).spectral_radius) for o, p in zip(run.obs, prev)]
    return list(run.returns), np.array(rhos)


def test_lockstep_run_equals_offline_loop_with_faults(ros_domain, procs, harness_factory, ros_model_path):
    from salsa_msgs.msg import EpisodeEvent, StabilityReport
    from std_msgs.msg import Float64MultiArray

    from salsa_ros import load_model
    from salsa_ros.runtime.monitor_core import parse_tag
    from salsa_ros.tools.faults import FaultSchedule
    h = harness_factory(ros_domain)
    events = h.collect(EpisodeEvent, "/salsa/episode")
    reports = h.collect(StabilityReport, "/salsa/report", depth=1000)
    published = h.collect(Float64MultiArray, "/salsa/observation", depth=1000)
    truth = h.collect(Float64MultiArray, "/salsa/true_observation", depth=1000)
    seed = 5
    faults = dict(fault_zero_action="20:60", fault_param_changes="g=15.0@10, m=1.3@30", fault_episodes="1",
                  fault_obs_noise_std=0.01, fault_obs_hold="2/3@100")
    sim_args = ["--params-file", PARAMS, "-p", "max_episodes:=2", "-p", f"seed:={seed}",
                "-p", "true_observation_topic:=salsa/true_observation"]
    for k, v in faults.items():
        sim_args += ["-p", f"{k}:={v}"]
    # the sim starts first: its first observation is re-published until the controller is there
    sim = procs(node_cmd("sim_node", *sim_args), ros_domain, "sim")
    assert sim.wait_for_output("lockstep mode", 60), sim.output()
    h.spin_for(1.0)
    # a test model: the parameter file's calibrated 'salsa' detector belongs to the shipped model
    model_args = ["--params-file", PARAMS, "-p", f"model_file:={ros_model_path}", "-p", "detector:=rho_persistence"]
    mon = procs(node_cmd("monitor_node", *model_args), ros_domain, "monitor")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    # the controller (which lets the sim step) once this harness can hear the monitor's reports
    assert h.spin_until(lambda: h.node.count_publishers("/salsa/report") >= 1, 60), mon.output()
    h.spin_for(1.0)
    ctl = procs(node_cmd("controller_node", *model_args), ros_domain, "controller")
    assert h.spin_until(lambda: not sim.alive(), 120), "sim did not finish 2 episodes:\n" + sim.output()
    assert sim.wait(10) == 0, sim.output()
    h.spin_for(0.5)
    ends = [e for e in events if e.event in (EpisodeEvent.TERMINATED, EpisodeEvent.TRUNCATED)]
    assert [e.episode for e in ends] == [0, 1], events
    assert [e.seed for e in ends] == [seed, seed + 1]
    rets, rhos = offline_returns(load_model(ros_model_path), "salsa/Pendulum-v0", seed, 2,
                                 FaultSchedule.from_strings(**{k[6:]: v for k, v in faults.items()}))
    np.testing.assert_allclose([e.episode_return for e in ends], rets, rtol=1e-9, atol=1e-9)
    assert rets[0] != pytest.approx(rets[1])
    # the held readings (episode 1 from step 100: fresh at 100, 103, ...; held at 101, 102, 104, ...) are the
    # previous published reading bit for bit; the ground truth moves on beneath them
    obs = {parse_tag(m.layout.dim[0].label): bytes(np.asarray(m.data, np.float64).tobytes()) for m in published}
    true = {parse_tag(m.layout.dim[0].label): np.asarray(m.data, np.float64) for m in truth}
    pairs = [(1, t) for t in range(101, 200) if (1, t) in obs and (1, t - 1) in obs]  # episode 0: no noise, no hold
    repeated = [(e, t) for e, t in pairs if obs[e, t] == obs[e, t - 1]]
    assert repeated == [(e, t) for e, t in pairs if (t - 100) % 3 != 0]
    assert len(repeated) >= 40, len(pairs)
    moved = [k for k in repeated if k in true and (k[0], k[1] - 1) in true]
    assert moved and all(not np.array_equal(true[k], true[k[0], k[1] - 1]) for k in moved)
    # the monitor saw the run: each published rho is one of the run's rho(I + A_t)
    assert len(reports) >= 100, len(reports)  # KEEP_LAST 10: a loaded test process may miss some
    got = np.array([r.spectral_radius for r in reports])
    assert np.all(np.min(np.abs(got[:, None] - rhos[None, :]), axis=1) < 1e-9)
    # the parameter file was applied (raise_steps and clear_threshold of pendulum.yaml; defaults 3, 1.0)
    assert h.get_parameters("monitor", ["raise_steps", "clear_threshold"]) == {
        "raise_steps": PENDULUM_MONITOR["raise_steps"], "clear_threshold": PENDULUM_MONITOR["clear_threshold"]}
    for p in (ctl, mon):
        assert p.sigint(20) == 0, p.output()
        assert "Traceback" not in p.output()
    assert "Traceback" not in sim.output()


def test_realtime_mode_steps_at_its_rate_and_takes_fault_changes(ros_domain, procs, harness_factory):
    from salsa_msgs.msg import EpisodeEvent
    from std_msgs.msg import Float64, Float64MultiArray
    h = harness_factory(ros_domain)
    events = h.collect(EpisodeEvent, "/salsa/episode")
    rewards = h.collect(Float64, "/salsa/reward")
    obs = h.collect(Float64MultiArray, "/salsa/observation")
    sim = procs(node_cmd("sim_node", "-p", "mode:=realtime", "-p", "rate_hz:=50.0", "-p", "max_episodes:=1",
                         "-p", "env_id:=Pendulum-v1"), ros_domain, "sim")
    assert h.spin_until(lambda: len(obs) > 0, 60), sim.output()
    bad = h.set_parameters("sim", {"fault_zero_action": "5"})
    assert not bad[0].successful and "START:END" in bad[0].reason
    bad = h.set_parameters("sim", {"fault_obs_hold": "5/5@0"})
    assert not bad[0].successful and "0 <= held < period" in bad[0].reason
    ok = h.set_parameters("sim", {"fault_zero_action": "0:10", "fault_obs_noise_std": 0.0, "fault_obs_hold": "1/2@0"})
    assert all(r.successful for r in ok)
    assert h.spin_until(lambda: not sim.alive(), 60), sim.output()
    assert sim.wait(5) == 0, sim.output()
    h.spin_for(0.3)
    assert [e.event for e in events][-1] == EpisodeEvent.TRUNCATED
    assert events[-1].step == 200  # the sim's own count: Pendulum's 200-step limit
    # Under load the reward subscription can match seconds after the first observation, so
    # only some of the 200 rewards reach us; each is a Pendulum reward (in [-16.3, 0]).
    assert len(rewards) >= 20
    assert all(-16.3 <= r.data <= 0.0 for r in rewards)
    assert "faults now: zero action [0,10); obs held 1 of every 2 steps from step 0" in sim.output()


# A reader of the executed actions only, stopped (SIGSTOP) once it is matched: it cannot acknowledge anything.
_FROZEN_READER = """
import rclpy, sys
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("frozen_reader")
sub = node.create_subscription(Float64MultiArray, "/salsa/executed_action", lambda m: None,
                               QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
while node.count_publishers("/salsa/executed_action") < 1:
    rclpy.spin_once(node, timeout_sec=0.05)
rclpy.spin_once(node, timeout_sec=0.5)
print("matched", flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def test_the_sim_waits_for_its_executed_actions_to_be_acknowledged_before_it_exits(
        ros_domain, procs, harness_factory):
    """A loaded reader of executed_action (the multi monitor test's recorder) lost the run's last 52 of 200 actions
    when the sim exited before they were acknowledged; its replay then paired s_t with the wrong a_{t-1}."""
    import signal
    import sys

    from std_msgs.msg import Float64MultiArray
    h = harness_factory(ros_domain)
    obs = h.collect(Float64MultiArray, "/salsa/observation")
    sim = procs(node_cmd("sim_node", "--params-file", PARAMS, "-p", "max_episodes:=1", "-p", "seed:=3",
                         "-p", "wait_for_subscribers:=2", "-p", "finish_timeout:=4.0"), ros_domain, "sim")
    reader = procs([sys.executable, "-c", _FROZEN_READER], ros_domain, "reader")
    assert reader.wait_for_output("matched", 90), reader.output()
    reader.proc.send_signal(signal.SIGSTOP)
    try:
        ctl = procs(node_cmd("controller_node", "--params-file", PARAMS), ros_domain, "ctl")
        assert h.spin_until(lambda: len(obs) >= 100, 120), sim.output()  # the run is under way
        assert h.spin_until(lambda: not sim.alive(), 120), sim.output()
        # what was not acknowledged is named, and only after finish_timeout (before: it exited at once, silently)
        assert "exiting with messages not acknowledged" in sim.output(), sim.output()
    finally:
        reader.proc.send_signal(signal.SIGCONT)
    assert ctl.sigint(20) == 0, ctl.output()
