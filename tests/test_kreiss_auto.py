# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The default Kreiss executor (KreissAuto): nothing before the first job, a thread while cheap, a process after.

The switch is decided by the compute time against the wall time (``duty``); the cases pin it with duty = 0
(any time switches) and a huge duty (never), so they do not depend on this machine's speed.
"""
import subprocess
import time

import numpy as np
import pytest

from salsa_ros.runtime.monitor_core import KreissAuto, StabilityMonitor
from salsa_ros.runtime.pipeline import MonitorPipeline
from salsa_ros.runtime.stability import kreiss_constant


def _stable(rng, n=3):
    M = rng.standard_normal((n, n))
    return M * (0.9 / np.abs(np.linalg.eigvals(M)).max())


def _children():
    import os
    out = subprocess.run(["pgrep", "-P", str(os.getpid())], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _drain(ex, n, timeout=60.0):
    end = time.monotonic() + timeout
    while len(ex.results) < n and time.monotonic() < end:
        time.sleep(0.01)
    return {job: (k, ok) for job, k, _, ok in ex.results}


def test_nothing_starts_before_the_first_job():
    before = _children()
    ex = KreissAuto()
    assert ex.kind == "" and ex.alive and ex.outstanding == 0
    assert _children() == before
    ex.close()


@pytest.mark.parametrize("duty,kinds", [(1e9, ["thread"] * 8), (0.0, ["thread"] * 3 + ["process"] * 5)])
def test_jobs_go_to_the_thread_then_to_a_process_once_the_duty_is_exceeded(duty, kinds):
    rng = np.random.default_rng(3)
    Ms = [_stable(rng) for _ in kinds]
    ex = KreissAuto(duty=duty, min_jobs=3)
    seen, jobs = [], []
    try:
        for i, M in enumerate(Ms):
            jobs.append(ex.submit(M))
            seen.append(ex.kind)
            if i < 3:  # the first three results must be in before the switch is considered
                _drain(ex, i + 1)
        res = _drain(ex, len(Ms))
        assert seen == kinds
        assert sorted(jobs) == list(range(len(Ms))) and ex.outstanding == 0
        for job, M in zip(jobs, Ms):  # each result belongs to its own matrix, whichever executor computed it
            k, ok = res[job]
            assert ok and k == pytest.approx(kreiss_constant(M), rel=1e-12)
        assert (len(_children()) == 1) == (kinds[-1] == "process")
    finally:
        ex.close()
    assert not ex.alive and ex.submit(Ms[0]) is None
    assert _children() == [] or kinds[-1] == "thread"


def test_pipeline_with_kreiss_every_zero_starts_no_executor(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    pipe = MonitorPipeline(mon)  # the default executor: auto
    try:
        for t in range(30):
            pipe.observation([0.1 * t, 0.2, 0.3], 0.05 * t)
        assert isinstance(pipe.worker, KreissAuto) and pipe.worker.kind == "" and _children() == []
    finally:
        pipe.close()
