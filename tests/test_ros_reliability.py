# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor under crashes and signals, as a process: a SIGKILL loses about a second of recording at most,
SIGINT and SIGTERM under a 1 kHz load exit 0 with the bag closed and the Kreiss worker gone."""
import os
import signal
import time
import warnings

import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain, wait_until  # noqa: F401

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")
OBS = [0.9, 0.1, 0.3]


def _feed(h, obs_pub, act_pub, rate_hz: float, seconds: float, episode: int = 0, jitter: float = 0.0):
    """Tagged observation + action pairs at ``rate_hz`` for ``seconds``; returns the send times (monotonic).

    Paced with timed waits (a busy-waiting feeder takes a whole core from the monitor it feeds); ``jitter``:
    uniform noise of that size on the observation (data that does not compress to nothing).
    """
    from salsa_ros.runtime.monitor_core import make_tag
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    rng = np.random.default_rng(episode)
    sent = []
    t0 = time.monotonic()
    step = 0
    while time.monotonic() - t0 < seconds:
        tag = make_tag(episode, step)
        o = np.asarray(OBS) + (rng.uniform(-jitter, jitter, 3) if jitter else 0.0)
        obs_pub.publish(fill_array(Float64MultiArray(), o.tolist(), tag))
        act_pub.publish(fill_array(Float64MultiArray(), [0.1], tag))
        sent.append(time.monotonic())
        step += 1
        nxt = t0 + step / rate_hz
        while (left := nxt - time.monotonic()) > 0:
            h.executor.spin_once(timeout_sec=left)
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
    act = h.publisher(type(_msg()), "/salsa/executed_action", 1000)  # the monitor's action topic in PARAMS
    assert h.wait_for_subscribers(obs, 1, 30) and h.wait_for_subscribers(act, 1, 30)
    h.spin_for(0.5)
    return mon, obs, act


def _msg():
    from std_msgs.msg import Float64MultiArray
    return Float64MultiArray()


def test_sigkill_loses_at_most_about_a_second_of_recording(ros_domain, procs, harness_factory, tmp_path):
    """What the monitor recorded and then flushed survives a SIGKILL; only the last second may be lost.

    Made deterministic (issue 25.8; it once failed on its own guard under load): the test waits for the
    evidence instead of for wall time: the reports of the first batch (recorded before they are
    published), then three diagnostics ticks (each writes a chunk that is due), then a second batch,
    and the kill at once.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport

    from salsa_ros.ros.recording import read_run
    h = harness_factory(ros_domain)
    got = h.collect(StabilityReport, "/salsa/report")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    bag = tmp_path / "run.mcap"
    mon, obs, act = _start(procs, ros_domain, h, f"record_path:={bag}")
    first = _feed(h, obs, act, 50.0, 2.0)
    assert h.spin_until(lambda: any(m.seq >= len(first) for m in got), 60), (len(got), len(first))
    ticks = len(diag)
    assert h.spin_until(lambda: len(diag) >= ticks + 3, 30), "no diagnostics ticks"  # 1 Hz in PARAMS
    second = _feed(h, obs, act, 50.0, 1.0, episode=1)
    os.killpg(mon.pid, signal.SIGKILL)
    mon.wait(10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "no footer": expected after a SIGKILL
        run = read_run(bag)
    assert len(first) <= len(run.obs) <= len(first) + len(second), (len(run.obs), len(first), len(second))
    assert len(run.rho) == len(run.obs)


def test_reports_held_for_kreiss_at_sigint_are_recorded(ros_domain, procs, harness_factory, tmp_path):
    """Every observation evaluated before SIGINT is in the closed recording with its report, the ones held
    for their Kreiss constant at that moment too (the pipeline hands them out before the recorder closes;
    the reverse order lost up to kreiss_every of them and survived the suite: issue 25.8)."""
    import re

    from salsa_ros.runtime.recordings import _has_footer, read_run
    h = harness_factory(ros_domain)
    bag = tmp_path / "run.mcap"
    # kreiss_every 1: every report waits for the worker, so some are held whenever the signal comes under load
    mon, obs, act = _start(procs, ros_domain, h, f"record_path:={bag}", "kreiss_every:=1")
    _feed(h, obs, act, 1000.0, 1.0)
    mon.proc.send_signal(signal.SIGINT)
    _feed(h, obs, act, 1000.0, 0.2, episode=1)  # still coming while it stops
    assert mon.wait(20) == 0, mon.output()[-2000:]
    m = re.search(r"stopped: (\d+) observations evaluated, (\d+) reports handed out, (\d+) of them held",
                  mon.output())
    assert m, mon.output()[-2000:]
    evaluated, emitted, held = int(m.group(1)), int(m.group(2)), int(m.group(3))
    assert held >= 1, f"nothing was held at SIGINT ({evaluated} evaluated): the test did not test the order"
    assert _has_footer(bag)
    run = read_run(bag)
    assert len(run.obs) == emitted and len(run.rho) == emitted  # every report handed out is recorded
    # and every evaluation is handed out: one evaluated while SIGINT shut the context down used to raise in
    # its publish and never reach the recorder (3 of 3 runs: 135/134, 77/76, 98/97 evaluated/handed out)
    assert emitted == evaluated


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_under_1khz_load_exits_0_with_bag_closed_and_worker_gone(ros_domain, procs, harness_factory,
                                                                        tmp_path, sig):
    from salsa_ros.runtime.recordings import _has_footer, read_run
    h = harness_factory(ros_domain)
    bag = tmp_path / "run.mcap"
    # the worker process explicitly: the default executor ("auto") starts one only when a thread cannot keep up
    mon, obs, act = _start(procs, ros_domain, h, f"record_path:={bag}", "kreiss_every:=20",
                           "kreiss_executor:=process")
    kids = _children(mon.pid)
    assert kids, "no Kreiss worker process under the monitor"
    _feed(h, obs, act, 1000.0, 2.0)
    t0 = time.monotonic()
    mon.proc.send_signal(sig)
    code = mon.wait(10)
    took = time.monotonic() - t0
    assert code == 0, (code, mon.output()[-2000:])
    assert "Traceback" not in mon.output()

    def worker_alive():
        try:
            return any(os.path.exists(f"/proc/{k}") and open(f"/proc/{k}/stat").read().split()[2] != "Z"
                       for k in kids)
        except OSError:  # it went between the two reads
            return False
    # the worker exits when the monitor closes its stdin; under load that can trail the monitor by a moment
    assert wait_until(lambda: not worker_alive(), 2.0), "the Kreiss worker outlived the monitor by 2 s"
    assert _has_footer(bag)  # closed, not recovered
    # observations and reports only: at load 26 the monitor took none of the queued actions before the signal
    # (a recording with no action topic, which read_run's default action_topic refuses)
    run = read_run(bag, action_topic=None)
    # what was evaluated is in the closed file (how much depends on the machine's load: 2000 were sent)
    assert 1 <= len(run.obs) <= 2000 and len(run.rho) == len(run.obs)
    print(f"{signal.Signals(sig).name}: exit 0 after {took:.2f} s")  # timed in bench/bench_fuzz_soak.py


def _limit_file_size():
    """In the child: files may not grow beyond 64 KiB (writes fail with EFBIG instead of killing it)."""
    import resource
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))


def test_recording_that_fails_midway_stops_recording_and_monitoring_goes_on(ros_domain, harness_factory, tmp_path):
    """A write error under way (the disk full, here a 64 KiB file-size limit on the process) is reported in
    diagnostics and the log; evaluation and publishing go on; SIGINT still exits 0."""
    import subprocess

    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport

    from ros_utils import PY, child_env
    h = harness_factory(ros_domain)
    reps, diag = h.collect(StabilityReport, "/salsa/report"), h.collect(DiagnosticArray, "/diagnostics")
    log = open(tmp_path / "monitor.log", "wb")
    cmd = [PY, "-m", "salsa_ros.ros.nodes.monitor_node", "--ros-args", "--params-file", PARAMS,
           "-p", f"record_path:={tmp_path / 'run.mcap'}", "-p", "diagnostics_rate:=5.0"]
    mon = subprocess.Popen(cmd, env=child_env(ros_domain), cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                           preexec_fn=_limit_file_size, start_new_session=True)
    try:
        obs = h.publisher(type(_msg()), "/salsa/observation", 1000)
        act = h.publisher(type(_msg()), "/salsa/executed_action", 1000)  # the monitor's action topic in PARAMS
        assert h.wait_for_subscribers(obs, 1, 60) and h.wait_for_subscribers(act, 1, 30)
        h.spin_for(0.5)

        def stopped():
            return any(kv.key == "recording_error" for d in diag for kv in d.status[0].values)
        sent = 0
        while not stopped() and sent < 40000:  # noisy observations: identical ones compress to a few bytes each
            _feed(h, obs, act, 500.0, 1.0, episode=sent // 500, jitter=0.05)
            sent += 500
        assert stopped(), "the recording never failed: the file-size limit did not bite"
        d = next(d for d in diag if any(kv.key == "recording_error" for kv in d.status[0].values))
        assert d.status[0].level[0] >= 1 and "recording stopped" in d.status[0].message
        n = len(reps)
        _feed(h, obs, act, 200.0, 1.0, episode=10 ** 6)
        assert h.spin_until(lambda: len(reps) > n + 50, 20), "no reports after the recording failed"
        assert mon.poll() is None
        mon.send_signal(signal.SIGINT)
        assert mon.wait(30) == 0
    finally:
        if mon.poll() is None:
            mon.kill()
        log.close()
    out = (tmp_path / "monitor.log").read_text()
    assert "recording stopped" in out and "monitoring goes on" in out and "Traceback" not in out


def test_unusable_record_path_is_one_line_at_start(ros_domain, procs):
    target = "/proc/salsa_no_such_dir/run.mcap"  # not creatable, for root too
    p = procs(node_cmd("monitor_node", "--params-file", PARAMS, "-p", f"record_path:={target}"), ros_domain, "rp")
    assert p.wait(60) == 1
    lines = [x for x in p.output().splitlines() if x.strip()]
    assert len(lines) == 1 and "cannot record to" in lines[0] and "Traceback" not in p.output(), p.output()
