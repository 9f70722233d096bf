# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Kreiss constants off the caller's thread: a worker process, a thread, or the automatic choice between them.

Moved out of monitor_core.py (which re-exports these names) so that each module holds one concern: the
monitor there, the executors here, each computing ``salsa_ros.runtime.stability.kreiss_constant`` of the
matrices it is given and handing results back by job id (see ``MonitorPipeline`` in pipeline.py).
"""
from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from typing import Optional

import numpy as np


# --- Kreiss constants off the caller's thread ----------------------------------------------------------------
_JOB = struct.Struct("<qq")       # job id, n; then n*n float64 of the matrix (C order)
_RESULT = struct.Struct("<qddq")  # job id, value, compute time (us), ok
_READY = -1                       # the job id of the worker's first record: imports done, jobs are answered now


def _read_exact(f, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            raise EOFError
        buf += chunk
    return buf


def kreiss_worker_main() -> None:
    """Run the worker process of ``KreissWorker``: jobs on stdin, results on stdout, until EOF."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop (it closes stdin)
    from salsa_ros.runtime.stability.kreiss import kreiss_constant
    fin, fout = sys.stdin.buffer, sys.stdout.buffer
    try:
        fout.write(_RESULT.pack(_READY, 0.0, 0.0, 1))  # a second or two after the start under load (imports)
        fout.flush()
        while True:
            job, n = _JOB.unpack(_read_exact(fin, _JOB.size))
            M = np.frombuffer(_read_exact(fin, 8 * n * n), dtype=np.float64).reshape(n, n)
            t0 = time.perf_counter()
            try:
                k, ok = float(kreiss_constant(M)), 1
            except Exception:  # a numerical failure is reported, not fatal
                k, ok = math.nan, 0
            fout.write(_RESULT.pack(job, k, (time.perf_counter() - t0) * 1e6, ok))
            fout.flush()
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass


class _KreissJobs:
    """Job numbering and result delivery shared by the two Kreiss executors (process and thread)."""

    def __init__(self, on_result=None):
        self.results: deque = deque()
        self.on_result = on_result
        self.outstanding = 0
        self._next = 0
        self._lock = threading.Lock()

    def _new_job_locked(self) -> int:
        """Take the next job number (the caller holds ``self._lock``)."""
        job = self._next
        self._next += 1
        self.outstanding += 1
        return job

    def _deliver(self, job: int, k: float, us: float, ok: bool) -> None:
        with self._lock:
            self.outstanding -= 1
        self.results.append((job, k, us, ok))
        self._notify()

    def _notify(self) -> None:
        if self.on_result is not None:
            try:
                self.on_result()
            except Exception:  # noqa: BLE001 - e.g. the callback after shutdown
                pass


class KreissWorker(_KreissJobs):
    """Kreiss constants computed in a child process, so that they block neither the caller nor its GIL.

    ``submit(M)`` returns a job id at once; a reader thread puts ``(job, value,
    compute_us, ok)`` on ``results`` as they come back (in submission order) and
    calls ``on_result()`` (e.g. a ROS guard condition's ``trigger``). The value
    is ``salsa_ros.runtime.stability.kreiss.kreiss_constant(M)`` of the same float64
    matrix, so it equals a computation in the caller. ``alive`` turns False if
    the process cannot be started or dies; callers then compute in place.
    ``ready`` turns True once the process has imported what it computes with
    (its first record): jobs submitted before wait for that, up to 2 s under
    load, so MonitorPipeline does not hold reports for them (issue 25).
    """

    kind = "process"

    def __init__(self, on_result=None):
        super().__init__(on_result)
        self.ready = False
        pkg_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # above salsa_ros/
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([pkg_root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c",
                 "from salsa_ros.runtime.kreiss_executors import kreiss_worker_main; kreiss_worker_main()"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True)
        except OSError:
            self._proc = None
            self.alive = False
            return
        self.alive = True
        self._reader = threading.Thread(target=self._read, name="kreiss-results", daemon=True)
        self._reader.start()

    def submit(self, M: np.ndarray) -> Optional[int]:
        """Queue I + A_t (any square float matrix); the job id, or None if the worker is gone."""
        if not self.alive:
            return None
        M = np.ascontiguousarray(M, dtype=np.float64)
        with self._lock:
            job = self._new_job_locked()
        try:
            self._proc.stdin.write(_JOB.pack(job, M.shape[0]) + M.tobytes())
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            self.alive = False
            with self._lock:
                self.outstanding -= 1
            return None
        return job

    def _read(self) -> None:
        out = self._proc.stdout
        try:
            while True:
                job, k, us, ok = _RESULT.unpack(_read_exact(out, _RESULT.size))
                if job == _READY:
                    self.ready = True
                    continue
                self._deliver(job, k, us, bool(ok))
        except (EOFError, OSError, ValueError):
            pass
        self.alive = False
        self._notify()  # let the caller notice (and give up what is still pending)

    def close(self, timeout: float = 2.0) -> None:
        if self._proc is None:
            return
        self.alive = False
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(1.0)
        self._proc = None


class KreissThread(_KreissJobs):
    """Kreiss constants computed in a thread of this process: the ``KreissWorker`` interface, one interpreter.

    The process worker costs a second Python with numpy and scipy (about 50 MB RSS)
    and half a second to start; a thread costs neither, but its Python loops share
    the GIL with the caller (a 3 x 3 Kreiss constant is about 4 ms of mostly Python
    on this machine), so the caller can wait up to one switch interval behind it.
    Jobs run one at a time in submission order; ``results``, ``outstanding``,
    ``alive`` and ``on_result`` mean what they mean for ``KreissWorker``. scipy is
    imported by the thread, not at construction, so it does not delay the caller's start.
    """

    kind = "thread"
    ready = True  # its first job waits only for the scipy import, a fraction of a second

    def __init__(self, on_result=None):
        super().__init__(on_result)
        self.cpu_s = 0.0  # CPU time of the thread in kreiss_constant (KreissAuto's measure: not waits, not load)
        self._wake = threading.Condition(self._lock)
        self._jobs: deque = deque()
        self._closing = False
        self.alive = True
        self._thread = threading.Thread(target=self._run, name="kreiss", daemon=True)
        self._thread.start()

    def submit(self, M: np.ndarray) -> Optional[int]:
        """Queue I + A_t (any square float matrix, copied); the job id, or None if the thread is gone."""
        if not self.alive:
            return None
        M = np.array(M, dtype=np.float64, order="C", copy=True)
        with self._wake:
            job = self._new_job_locked()
            self._jobs.append((job, M))
            self._wake.notify()
        return job

    def _run(self) -> None:
        try:
            from salsa_ros.runtime.stability.kreiss import kreiss_constant
        except Exception:  # noqa: BLE001 - no scipy: behave like a worker that could not start
            kreiss_constant = None
        while kreiss_constant is not None:
            with self._wake:
                while not self._jobs and not self._closing:
                    self._wake.wait()
                if not self._jobs:
                    break
                job, M = self._jobs.popleft()
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                k, ok = float(kreiss_constant(M)), True
            except Exception:  # noqa: BLE001 - a numerical failure is reported, not fatal
                k, ok = math.nan, False
            self.cpu_s += time.thread_time() - c0
            self._deliver(job, k, (time.perf_counter() - t0) * 1e6, ok)
        self.alive = False
        self._notify()  # let the caller notice (and give up what is still pending)

    def close(self, timeout: float = 2.0) -> None:
        """Finish the queued jobs (up to ``timeout`` s), then stop."""
        with self._wake:
            self._closing = True
            self._wake.notify()
        self._thread.join(timeout)
        self.alive = False


class KreissAuto(_KreissJobs):
    """Kreiss constants in a thread while they are cheap, in a worker process once they are not (the default).

    Nothing starts before the first job: with ``kreiss_every`` 0 there is no thread and no second
    process. Jobs go to a ``KreissThread`` (no second interpreter: the worker process costs about
    40 MB); once their compute time has been more than ``duty`` of the wall time since the first job
    (over at least ``min_jobs`` results), the thread's share of the GIL would delay the caller, so
    later jobs go to a ``KreissWorker`` process started then (the thread finishes what it holds).
    The compute time is the thread's CPU time: on a loaded machine the wall time of a job grows
    with the load, its share of this interpreter's GIL does not. A process that cannot start leaves
    the jobs on the thread, and so does one still starting (not ``ready``: its first result would hold
    every report behind it for the second or two its imports take). ``kind`` says which executor was
    chosen for new jobs ("" before the first); the interface is ``KreissWorker``'s.
    """

    def __init__(self, on_result=None, duty: float = 0.02, min_jobs: int = 5):
        super().__init__(on_result)
        self.duty, self.min_jobs = float(duty), int(min_jobs)
        self.alive = True
        self.kind = ""
        self._subs: list = []
        self._map: dict = {}       # (sub-executor index, its job id) -> our job id
        self._map_lock = threading.Lock()
        self._t0 = None
        self._done = 0
        self._no_process = False

    @property
    def ready(self) -> bool:
        """Tell whether a job submitted now is answered without waiting for a process to start."""
        return not self._subs or any(s.ready and s.alive for s in self._subs)

    def _start(self, cls) -> None:
        i = len(self._subs)
        sub = cls(on_result=lambda: self._collect(i))
        self._subs.append(sub)
        self.kind = "process" if cls is KreissWorker else "thread"

    def _collect(self, i: int) -> None:
        sub = self._subs[i]
        while sub.results:
            sj, k, us, ok = sub.results.popleft()
            with self._map_lock:
                job = self._map.pop((i, sj), None)
                self._done += 1
            if job is not None:
                self._deliver(job, k, us, ok)
        if not sub.alive and i == len(self._subs) - 1:
            self.alive = False
            self._notify()

    def submit(self, M: np.ndarray) -> Optional[int]:
        """Queue I + A_t on the current executor (starting or switching it first); the job id, or None."""
        if not self.alive:
            return None
        now = time.monotonic()
        if not self._subs:
            self._t0 = now
            self._start(KreissThread)
        elif (self.kind == "thread" and not self._no_process and self._done >= self.min_jobs
              and self._subs[0].cpu_s > self.duty * (now - self._t0)):
            self._start(KreissWorker)
            if not self._subs[-1].alive:  # no process here: stay on the thread
                self._subs.pop()
                self.kind, self._no_process = "thread", True
        i = len(self._subs) - 1
        if i > 0 and not self._subs[i].ready and self._subs[i - 1].alive:
            i -= 1  # the process is still starting: the thread goes on meanwhile
        with self._map_lock:  # the mapping must be there before the result can come back
            sj = self._subs[i].submit(M)
            if sj is None:
                return None
            with self._lock:
                job = self._new_job_locked()
            self._map[(i, sj)] = job
        return job

    def close(self, timeout: float = 2.0) -> None:
        for sub in {id(s): s for s in self._subs}.values():
            sub.close(timeout)
        self.alive = False


KREISS_EXECUTORS = {"auto": KreissAuto, "process": KreissWorker, "thread": KreissThread}
