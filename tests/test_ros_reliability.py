"""The monitor under crashes and signals, as a process: a SIGKILL loses about a second of recording at most,
SIGINT and SIGTERM under a 1 kHz load exit 0 with the bag closed and the Kreiss worker gone."""
import os
import signal
import time
import warnings

import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")
OBS = [0.9, 0.1, 0.3]


def _feed(h, obs_pub, act_pub, rate_hz: float, seconds: float, episode: int = 0):
    """Tagged observation + action pairs at ``rate_hz`` for ``seconds``; returns the send times (monotonic)."""
    from salsa_ros.runtime.monitor_core import make_tag
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    sent = []
    t0 = time.monotonic()
    step = 0
    while time.monotonic() - t0 < seconds:
        tag = make_tag(episode, step)
        obs_pub.publish(fill_array(Float64MultiArray(), OBS, tag))
        act_pub.publish(fill_array(Float64MultiArray(), [0.1], tag))
        sent.append(time.monotonic())
        step += 1
        nxt = t0 + step / rate_hz
        while time.monotonic() < nxt:
            h.executor.spin_once(timeout_sec=0)
    return sent


def _children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            out += [int(x) for x in f.read().split()]
    return out


def _start(procs, domain, h, *params):
    mon = procs(node_cmd("monitor_node", "--params-file", PARAMS, *sum((["-p", p] for p in params), [])),
                domain, "monitor")
    assert mon.wait_for_output("monitoring model", 60), mon.output()
    obs = h.publisher(type(_msg()), "/salsa/observation", 1000)
    act = h.publisher(type(_msg()), "/salsa/action", 1000)
    assert h.wait_for_subscribers(obs, 1, 30) and h.wait_for_subscribers(act, 1, 30)
    h.spin_for(0.5)
    return mon, obs, act


def _msg():
    from std_msgs.msg import Float64MultiArray
    return Float64MultiArray()


def test_sigkill_loses_at_most_about_a_second_of_recording(ros_domain, procs, harness_factory, tmp_path):
    from salsa_msgs.msg import StabilityReport

    from salsa_ros.ros.recording import read_run
    h = harness_factory(ros_domain)
    got = []  # (arrival time, seq) of each report: the monitor records a step before it publishes it
    h.node.create_subscription(StabilityReport, "/salsa/report", lambda m: got.append((time.monotonic(), m.seq)),
                               1000)
    bag = tmp_path / "run.mcap"
    mon, obs, act = _start(procs, ros_domain, h, f"record_path:={bag}")
    sent = _feed(h, obs, act, 50.0, 4.0)
    killed = time.monotonic()
    os.killpg(mon.pid, signal.SIGKILL)
    mon.wait(10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "no footer": expected after a SIGKILL
        run = read_run(bag)
    # a chunk goes to disk at the first write 1 s after the previous flush, or at the next 1 Hz diagnostics
    # tick when writes stop: every report published more than 2 s before the kill must be on disk
    due = max((seq for t, seq in got if t < killed - 2.0), default=0)
    assert due >= 1, "no report more than 2 s before the kill: the test fed nothing usable"
    assert len(run.obs) >= due, (len(run.obs), due, len(got), len(sent))
    assert len(run.rho) == len(run.obs) and len(run.obs) <= len(sent)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_under_1khz_load_exits_0_with_bag_closed_and_worker_gone(ros_domain, procs, harness_factory,
                                                                        tmp_path, sig):
    from salsa_ros.ros.recording import _has_footer, read_run
    h = harness_factory(ros_domain)
    bag = tmp_path / "run.mcap"
    mon, obs, act = _start(procs, ros_domain, h, f"record_path:={bag}", "kreiss_every:=20")
    kids = _children(mon.pid)
    assert kids, "no Kreiss worker process under the monitor"
    _feed(h, obs, act, 1000.0, 2.0)
    t0 = time.monotonic()
    mon.proc.send_signal(sig)
    code = mon.wait(10)
    took = time.monotonic() - t0
    assert code == 0, (code, mon.output()[-2000:])
    assert "Traceback" not in mon.output()
    assert not any(os.path.exists(f"/proc/{k}") and open(f"/proc/{k}/stat").read().split()[2] != "Z"
                   for k in kids), "the Kreiss worker outlived the monitor"
    assert _has_footer(bag)  # closed, not recovered
    run = read_run(bag)
    # what was evaluated is in the closed file (how much depends on the machine's load: 2000 were sent)
    assert 1 <= len(run.obs) <= 2000 and len(run.rho) == len(run.obs)
    print(f"{signal.Signals(sig).name}: exit 0 after {took:.2f} s")  # timed in bench/bench_fuzz_soak.py
