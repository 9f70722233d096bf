# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Reports do not wait for a Kreiss worker process to start (issue 25: ~1.8 s behind rho after start or
configure with ``kreiss_executor: process``, every report held behind the first Kreiss job).

The worker says when its imports are done (``KreissWorker.ready``); until then the pipeline hands reports
out at once with kreiss NaN, counted in ``kreiss_skipped``, and ``auto`` keeps new jobs on its thread while
the process it switched to is starting.
"""
import math
import time

import numpy as np
import pytest

from salsa_ros.runtime.monitor_core import KreissAuto, KreissWorker, StabilityMonitor
from salsa_ros.runtime.pipeline import MonitorPipeline
from salsa_ros.runtime.stability import kreiss_constant


def _wait(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not pred() and time.monotonic() < end:
        time.sleep(0.005)
    return bool(pred())


def test_a_worker_process_is_not_ready_until_its_imports_are_done_then_answers():
    w = KreissWorker()
    try:
        assert w.alive and not w.ready  # the interpreter was only just started: numpy is not imported yet
        assert _wait(lambda: w.ready, 60)
        M = np.array([[0.5, 2.0], [0.0, 0.4]])
        assert w.submit(M) == 0  # job ids are unchanged by the ready record
        assert _wait(lambda: len(w.results) == 1, 30)
        job, k, _, ok = w.results[0]
        assert job == 0 and ok and k == kreiss_constant(M)
    finally:
        w.close()


def test_reports_go_out_while_the_worker_process_starts_and_carry_kreiss_once_it_is_ready(stable_model):
    """Every report is handed out as soon as it is evaluated (before: the first one waited for the process's
    imports, and every report behind it too); the due ones evaluated after ``ready`` have their constant."""
    mon = StabilityMonitor(stable_model, kreiss_every=1, action_diagnostics=False)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((r, ctx, time.monotonic())),
                           kreiss_executor="process", max_in_flight=1000)
    obs = np.array([0.9, 0.1, 0.3])
    try:
        assert not pipe.worker.ready
        sent = []
        for i in range(5):  # at start, before the process can have imported numpy
            sent.append(time.monotonic())
            pipe.observation(obs, float(i), None, context=i)
            pipe.action(stable_model.reset_action, float(i))
        pipe.flush()
        assert [ctx for _, ctx, _ in out] == list(range(5))  # all out, none held
        assert max(t - s for (_, _, t), s in zip(out, sent)) < 0.1
        assert all(math.isnan(r.kreiss) for r, _, _ in out) and mon.counts["kreiss_skipped"] == 5
        assert _wait(lambda: pipe.worker.ready, 60)
        for i in range(5, 10):
            pipe.observation(obs, float(i), None, context=i)
            pipe.action(stable_model.reset_action, float(i))
        assert pipe.flush(wait=20.0) == 0
        assert [ctx for _, ctx, _ in out] == list(range(10))
        late = [r for r, ctx, _ in out if ctx >= 5]
        assert all(r.kreiss == kreiss_constant(np.eye(3) + r.A) for r in late)
        assert mon.counts["kreiss_computed"] == 5 and mon.counts["kreiss_skipped"] == 5
    finally:
        pipe.close()


def test_auto_keeps_jobs_on_its_thread_while_the_process_it_switched_to_starts():
    rng = np.random.default_rng(5)
    Ms = [rng.standard_normal((3, 3)) * 0.2 for _ in range(6)]
    ex = KreissAuto(duty=0.0, min_jobs=1)  # any compute time switches after the first result
    try:
        ex.submit(Ms[0])
        assert _wait(lambda: len(ex.results) == 1, 30) and ex.kind == "thread"
        ex.submit(Ms[1])  # the switch: a process is started here
        assert ex.kind == "process" and not ex._subs[-1].ready
        thread, proc = ex._subs
        assert thread._next == 2 and proc._next == 0  # job 1 went to the thread
        assert _wait(lambda: len(ex.results) == 2, 30)
        assert ex.ready  # the thread answers meanwhile
        assert _wait(lambda: proc.ready, 60)
        jobs = [ex.submit(M) for M in Ms[2:]]
        assert _wait(lambda: len(ex.results) == 6, 30)
        assert proc._next == len(jobs) == 4 and thread._next == 2  # once ready, new jobs go to the process
        res = {job: k for job, k, _, _ in ex.results}
        for job, M in zip(range(6), Ms):
            assert res[job] == pytest.approx(kreiss_constant(M), rel=1e-12)
    finally:
        ex.close()
