# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Kreiss-constant paths of monitor_core: the executors (KreissWorker, KreissThread) and MonitorPipeline.flush/close.

What is checked: the worker process runs this package with the caller's path and leaks no descriptor, a worker
that cannot start or whose pipe breaks refuses jobs without miscounting them, the thread stops (and says so) on
close or without its Kreiss module, job times are the job's own, the pipeline's default limits (max_in_flight,
max_held, pair_timeout), what flush(wait) gives up and what it hands out, late results, and close.

These tests came from the mutation-testing triage of salsa_ros/runtime/monitor_core.py (mutmut): each one
kills mutants that survived the other test modules. A busy executor is made with the real thread or process:
``Gate`` is an ``on_result`` callback that holds the executor's thread (it runs there) until opened, so the
jobs behind it stay outstanding for as long as the test needs, with no sleeps.
"""
import math
import os
import select
import sys
import threading
import time

import numpy as np
import pytest

from conftest import STABLE_M
from salsa_ros.runtime import monitor_core
from salsa_ros.runtime.monitor_core import KreissThread, KreissWorker, StabilityMonitor
from salsa_ros.runtime.pipeline import MonitorPipeline
from salsa_ros.runtime.stability.kreiss import kreiss_constant

OBS = [0.1, 0.2, 0.3]
GATE_S = 3.0
"""At most this long a closed Gate holds a thread (so that a broken executor cannot hang the run)."""


@pytest.fixture(scope="module")
def want():
    return kreiss_constant(STABLE_M)


class Gate:
    """An on_result callback that holds the calling thread until ``opened`` (at most GATE_S per call)."""

    def __init__(self):
        self.entered = threading.Event()
        self.opened = threading.Event()
        self.calls = 0

    def __call__(self):
        self.calls += 1
        self.entered.set()
        self.opened.wait(GATE_S)


def wait_for(pred, timeout: float = 20.0) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` s pass (a condition with a deadline, not an ordering sleep)."""
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


# --- KreissWorker (process) ---------------------------------------------------------------------------------------
@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads the child's environment from /proc")
def test_worker_process_runs_this_package_with_the_callers_path_and_leaks_no_descriptor(tmp_path, monkeypatch):
    """A stale salsa_ros earlier on PYTHONPATH (as a ROS overlay may have) must not be what the worker imports,
    the caller's PYTHONPATH entries must still reach it, and an inheritable descriptor of ours must not."""
    shadow, extra = tmp_path / "shadow", tmp_path / "extra"
    (shadow / "salsa_ros").mkdir(parents=True)
    (shadow / "salsa_ros" / "__init__.py").write_text('raise ImportError("a stale copy of salsa_ros")\n')
    extra.mkdir()
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(shadow), str(extra)]))
    monkeypatch.chdir(tmp_path)  # the child's sys.path[0] (its cwd, for -c) must not find the source tree
    r_fd, w_fd = os.pipe()
    os.set_inheritable(w_fd, True)  # e.g. a pipe handed down by whoever started this process
    w = KreissWorker()
    try:
        os.close(w_fd)
        # our copy of the write end is the only one: the read end sees EOF at once, none is held by the worker
        ready, _, _ = select.select([r_fd], [], [], 10.0)
        assert ready and os.read(r_fd, 1) == b""
        with open(f"/proc/{w._proc.pid}/environ", "rb") as f:
            env = dict(kv.split("=", 1) for kv in f.read().decode().split("\0") if "=" in kv)
        path = env["PYTHONPATH"].split(os.pathsep)
        # this package's root first, then the caller's entries in their order
        first = os.path.join(path[0], "salsa_ros", "runtime", "monitor_core.py")
        assert os.path.isfile(first) and os.path.samefile(first, monitor_core.__file__)
        assert path[1:] == [str(shadow), str(extra)]
        assert w.submit(STABLE_M) == 0
        assert wait_for(lambda: w.results or not w.alive)
        assert w.results and w.results[0][1] == kreiss_constant(STABLE_M) and w.results[0][3]  # it imported ours
    finally:
        w.close()
        os.close(r_fd)


def test_a_worker_process_that_cannot_start_refuses_jobs_and_closes_quietly(stable_model, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))  # Popen raises FileNotFoundError
    w = KreissWorker()
    assert not w.alive and w.submit(STABLE_M) is None and w.outstanding == 0
    w.close()  # nothing to stop: must not raise
    assert not w.alive
    # a pipeline on such a worker hands the report out at once with kreiss NaN, counted as skipped
    mon = StabilityMonitor(stable_model, kreiss_every=1, action_diagnostics=False)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append(r), kreiss_executor="process")
    pipe.observation(OBS, 0.0)
    assert len(out) == 1 and math.isnan(out[0].kreiss) and mon.counts["kreiss_skipped"] == 1
    pipe.close()


def test_a_job_written_to_a_dead_worker_is_refused_and_not_left_outstanding():
    """The child dies while its reader thread is busy (held in on_result), so the death is seen by submit's write."""
    gate = Gate()
    w = KreissWorker(on_result=gate)
    try:
        assert w.submit(STABLE_M) == 0
        assert gate.entered.wait(20)  # job 0 is back; the reader is held and cannot notice the death yet
        assert w.outstanding == 0
        w._proc.kill()
        w._proc.wait(10)
        assert w.alive  # not noticed by the reader: the next write is what finds the broken pipe
        assert w.submit(STABLE_M) is None
        assert not w.alive and w.outstanding == 0  # given up, and not counted as outstanding
        assert w.submit(STABLE_M) is None and w.outstanding == 0
    finally:
        gate.opened.set()
        w.close()


# --- KreissThread --------------------------------------------------------------------------------------------------
def test_thread_reports_its_own_job_time_finishes_queued_jobs_on_close_and_says_it_stopped(want):
    calls = []
    t = KreissThread(on_result=lambda: calls.append(1))
    t0 = time.perf_counter()
    assert t.submit(STABLE_M) == 0
    assert wait_for(lambda: len(t.results) == 1)
    wall_us = (time.perf_counter() - t0) * 1e6
    job, k, us, ok = t.results[0]
    assert (job, k, ok) == (0, want, True)
    assert 1.0 <= us <= wall_us  # microseconds of that job: a solve takes ms, and less than we waited
    assert len(calls) == 1
    for _ in range(3):
        t.submit(STABLE_M)
    t.close()  # finishes the queued jobs, then stops
    assert [r[0] for r in t.results] == [0, 1, 2, 3] and not t.alive
    assert len(calls) == 5  # one per result, and one when the thread stopped
    assert t.submit(STABLE_M) is None


def test_thread_close_gives_up_waiting_after_its_timeout():
    gate = Gate()
    t = KreissThread(on_result=gate)
    try:
        t.submit(STABLE_M)
        t.submit(STABLE_M)
        assert gate.entered.wait(20)  # job 0 is back, the thread is held before job 1
        t.close(timeout=0.05)
        assert not t.alive and len(t.results) == 1  # returned without waiting for job 1
    finally:
        gate.opened.set()
    assert wait_for(lambda: len(t.results) == 2)  # the queued job is still finished behind close


def test_thread_without_its_kreiss_module_stops_like_a_worker_that_could_not_start(monkeypatch):
    monkeypatch.setitem(sys.modules, "salsa_ros.runtime.stability.kreiss", None)  # its import now fails (no scipy)
    calls = []
    t = KreissThread(on_result=lambda: calls.append(1))
    try:
        assert wait_for(lambda: not t.alive, timeout=10.0)
        assert calls  # the caller was told
        assert t.submit(STABLE_M) is None and t.outstanding == 0
    finally:
        t.close()


# --- StabilityMonitor: Kreiss in the caller -------------------------------------------------------------------------
def test_kreiss_in_the_caller_counts_each_failure_and_times_the_computation(stable_model, want):
    mon = StabilityMonitor(stable_model, kreiss_every=1)
    for i in range(2):
        r = mon.on_observation(OBS, float(i), complete=False)
        r.A = np.full((3, 3), np.nan)  # a matrix kreiss_constant refuses: a numerical failure
        mon.compute_kreiss(r)
        assert math.isnan(r.kreiss) and not r.kreiss_pending
    assert mon.counts["kreiss_errors"] == 2 and mon.counts["kreiss_computed"] == 0 and math.isnan(mon.kreiss_last)
    r = mon.on_observation(OBS, 2.0, complete=False)
    before = r.compute_time_us
    t0 = time.perf_counter()
    mon.compute_kreiss(r)
    wall_us = (time.perf_counter() - t0) * 1e6
    assert r.kreiss == pytest.approx(want, rel=1e-5) and mon.counts["kreiss_computed"] == 1
    assert 1.0 <= r.compute_time_us - before <= wall_us + 1e-6  # the computation's microseconds are added


# --- MonitorPipeline ------------------------------------------------------------------------------------------------
def test_busy_executor_caps_jobs_flush_wait_gives_up_late_results_are_dropped_close_stops_it(stable_model, want):
    gate = Gate()
    mon = StabilityMonitor(stable_model, kreiss_every=1, action_diagnostics=False)
    out = []  # (report, seq, kreiss, pending) as on_report saw them
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((r, r.seq, r.kreiss, r.kreiss_pending)),
                           kreiss_executor="thread", on_worker_result=gate)  # default max_in_flight (4)
    w = pipe.worker
    try:
        pipe.observation(OBS, 0.0)  # seq 1, job 0
        assert gate.entered.wait(20)  # the pipeline's on_worker_result is the executor's: job 0 is back
        for i in range(1, 7):
            pipe.observation(OBS, float(i))  # seq 2-5 take the 4 slots; 6 and 7 find none: skipped
        assert mon.counts["kreiss_skipped"] == 2 and w.outstanding == 4
        # seq 1 went out complete; 2-7 are held behind the pending seq 2
        assert [x[1:] for x in out] == [(1, pytest.approx(want, rel=1e-5), False)] and pipe.held == 6
        # shutdown-style flush: what did not come back in time goes out with NaN, counted, in order
        assert pipe.flush(wait=0.05) == 0
        assert [x[1] for x in out] == list(range(1, 8))
        assert all(math.isnan(k) and not p for _, _, k, p in out[1:])
        assert mon.counts["kreiss_skipped"] == 6 and mon.counts["kreiss_computed"] == 1
        gate.opened.set()
        assert wait_for(lambda: len(w.results) == 4)  # the late results of jobs 1-4 come back ...
        assert pipe.flush() == 0  # ... and are dropped: their reports are gone
        assert mon.counts["kreiss_computed"] == 1 and all(math.isnan(r.kreiss) for r, *_ in out[1:])
        pipe.close(wait=20.0)  # nothing outstanding: returns at once (not asserted: no timed assertions)
        assert not w.alive  # the executor is stopped
        assert pipe.flush() == 0  # a flush timer firing after close is harmless
        r = pipe.observation(OBS, 9.0)  # and the Kreiss constant is then computed in the caller
        assert r.kreiss == pytest.approx(want, rel=1e-5) and out[-1][0] is r and pipe.worker is None
    finally:
        gate.opened.set()
        if pipe.worker is not None:
            pipe.worker.close()


def test_reports_held_behind_a_pending_one_are_capped_at_max_held(stable_model):
    gate = Gate()
    mon = StabilityMonitor(stable_model, kreiss_every=1, action_diagnostics=False)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((r.seq, r.kreiss_pending)),
                           kreiss_executor="thread", on_worker_result=gate)  # default max_held (1000)
    try:
        pipe.observation(OBS, 0.0)  # seq 1, job 0: computed, then the thread is held
        assert gate.entered.wait(20)
        pipe.observation(OBS, 1.0)  # seq 2, job 1: queued behind the held thread, stays pending
        mon.reconfigure(kreiss_every=1001)  # the next one due is seq 1002
        for i in range(3, 1003):
            pipe.observation(OBS, float(i))
        # at seq 1002 the 1000 reports 2..1001 were held: no job for it, skipped
        assert pipe.held == 1001 and mon.counts["kreiss_skipped"] == 1
        gate.opened.set()
        assert pipe.flush(wait=20.0) == 0
        assert [s for s, _ in out] == list(range(1, 1003)) and not any(p for _, p in out)
        assert mon.counts["kreiss_computed"] == 2
    finally:
        gate.opened.set()
        pipe.close()


def test_waiting_observations_leave_one_at_a_time_after_pair_timeout_and_all_at_a_flush_with_wait(stable_model):
    now = [10.0]
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append(ctx), worker=False,
                           clock=lambda: now[0])  # default pair_timeout: 50 ms
    pipe.observation(OBS, 0.0, (0, 0), "s0")
    pipe.action([0.5], 0.0, (0, 0))
    assert pipe.observation(OBS, 0.0, (0, 2), "s2") is None  # a_(0,1) not there: waits from t = 10
    now[0] = 10.03125  # (binary fractions: exact differences)
    assert pipe.observation(OBS, 0.0, (0, 3), "s3") is None  # waits behind s2 from t = 10.03125
    assert pipe.flush() == 0 and out == ["s0"]  # 31 ms: neither has timed out
    now[0] = 10.0625
    pipe.flush()
    assert out == ["s0", "s2"] and pipe.waiting  # s2 waited 62 ms and goes; s3 only 31 ms and stays
    assert pipe.flush(wait=0.5) == 0 and out == ["s0", "s2", "s3"] and not pipe.waiting  # shutdown: all go


def test_an_observation_that_waited_exactly_pair_timeout_is_released(stable_model):
    now = [0.0]
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append(ctx), worker=False, clock=lambda: now[0],
                           pair_timeout=0.25)
    pipe.observation(OBS, 0.0, (0, 0), "s0")
    pipe.action([0.5], 0.0, (0, 0))
    assert pipe.observation(OBS, 0.0, (0, 2), "s2") is None
    now[0] = 0.2421875
    pipe.flush()
    assert pipe.waiting
    now[0] = 0.25  # waited exactly pair_timeout
    pipe.flush()
    assert out == ["s0", "s2"] and not pipe.waiting


def test_a_kreiss_constant_of_a_report_made_before_reset_is_not_this_runs_latest(stable_model, want):
    """seq restarts at reset: a late constant for an old report (seq 3) must not become kreiss_last of the new
    run, whose reports have seq 1 and 2, nor enter its counters (found by the mutation triage)."""
    mon = StabilityMonitor(stable_model, kreiss_every=1, action_diagnostics=False)
    old = [mon.on_observation(OBS, float(i), complete=False) for i in range(3)]
    mon.reset()
    new = [mon.on_observation(OBS, 10.0 + i, complete=False) for i in range(2)]
    mon.apply_kreiss(new[1], 2.5, 10.0, True)
    mon.apply_kreiss(old[2], 7.0, 10.0, True)  # late, from before the reset
    mon.skip_kreiss(old[1])
    assert old[2].kreiss == 7.0 and not old[2].kreiss_pending and math.isnan(old[1].kreiss)  # still attached
    assert mon.kreiss_last == 2.5 and mon.kreiss_last_seq == 2
    assert mon.counts["kreiss_computed"] == 1 and mon.counts["kreiss_skipped"] == 0
    assert (old[2].epoch, new[0].epoch) == (old[0].epoch, new[1].epoch) and old[0].epoch != new[0].epoch


def test_worker_process_reports_a_failed_solve_and_goes_on_and_times_each_job(want):
    """In the worker process (mutmut cannot trace into it; these mutants were applied by hand): a matrix
    kreiss_constant refuses comes back as (nan, not ok) and the worker stays alive for the next job, whose
    reported time is the job's own microseconds."""
    w = KreissWorker()
    try:
        assert w.alive
        t0 = time.perf_counter()
        assert w.submit(np.full((3, 3), np.nan)) == 0
        assert w.submit(STABLE_M) == 1
        assert wait_for(lambda: len(w.results) == 2)
        wall_us = (time.perf_counter() - t0) * 1e6
        (j0, k0, _, ok0), (j1, k1, us1, ok1) = w.results
        assert (j0, ok0, j1, ok1) == (0, False, 1, True) and math.isnan(k0)
        assert k1 == pytest.approx(want, rel=1e-12)
        assert 1.0 <= us1 <= wall_us  # a solve takes ms; it cannot take longer than we waited
        assert w.alive and w.outstanding == 0
    finally:
        w.close()
