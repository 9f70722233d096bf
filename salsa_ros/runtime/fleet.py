# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Many robots, one process: the monitors of N robots that run one model, stepped together.

Each robot keeps everything a single monitor has: its own ``StabilityMonitor`` (pairing of s_t with
a_{t-1}, step tags, detector state, counters, health) and its own ``MonitorPipeline`` (pairing waits,
publication order). What they share is the kernel pass: an observation that would be evaluated at
once is *begun* (validation, duplicates, tags, pairing: ``StabilityMonitor.begin_observation``) and
waits in a ``Batch``; ``Batch.run`` stacks the begun observations of every robot that has one and
calls ``Kernel.evaluate`` once on the (B, n) rows (the kernel is batched over leading dimensions),
then finishes each robot's report from its row. A robot's next message (observation, action,
episode event, flush) first runs the batch if that robot is in it, so each robot's messages are
handled in arrival order and its reports equal a single monitor's on the same messages (the batched
numpy pass equals the compiled one-row step to 1e-12; tests/test_fleet.py). Robots differ only in
the order across robots, which no robot's result depends on.

The Kreiss constants of all robots go to one executor (``kreiss_executor``: one thread or worker
process for the fleet, not one per robot); each pipeline sees its own jobs and results through a
``KreissShare`` view.

When the pass is shared. The batched numpy pass has a fixed cost per call and the compiled one-row step
(runtime/_ckernel.c) none of numpy's per-call overhead, so below ``min_batch`` rows a compiled kernel steps the
rows one by one (the same values to 1e-12); at or above it, and always on the numpy backend, the rows go
through one ``Kernel.evaluate``. The default, 128, is above every batch measured: per row, the shipped
Pendulum model with diagnostics, the batched pass costs 76 / 32 / 15 us at 3 / 10 / 100 rows against 12-14 us
for the compiled one-row step (4.7 us at 100 rows without diagnostics), and a fleet of 100 robots sharing
every pass cost 117 us of CPU per observation against 106 us for the robots' single pipelines
(bench/bench_many_robots.py, BENCHMARKS.md "Many robots in one process"). The step's arithmetic (the
dynamics network, 21 k multiply-adds per row) is the same either way; what a batch saves is per-call
overhead, which the compiled step has little of. ``min_batch=1`` shares every pass (the numpy backend
shares every group of two or more).

What is not shared: the risk detector, the chatter window and the danger forecast run per robot in
Python (the forecast, 25 closed-loop steps of 8 members, is the costly one: it is not batched across
robots here).
"""
from __future__ import annotations

import time
from collections import deque
from typing import Callable, Optional

import numpy as np

from salsa_ros.runtime.kernel import KernelStep
from salsa_ros.runtime.kreiss_executors import KREISS_EXECUTORS
from salsa_ros.runtime.monitor_core import Rejection, StabilityMonitor
from salsa_ros.runtime.pipeline import MonitorPipeline


def kernel_rows(fast, obs: np.ndarray, prev: np.ndarray, diagnostics: bool) -> Optional[list]:
    """One ``Kernel.evaluate`` on (B, n) / (B, m) rows, split into B KernelSteps of batch one (views).

    None where the batched eigen-solve refused (a non-finite A_t in some row): the caller steps the
    rows one by one, so one robot's overflow is its own rejection, not the fleet's.
    """
    with np.errstate(all="ignore"):
        try:
            k = fast.evaluate(obs, prev, diagnostics)
        except np.linalg.LinAlgError:
            return None
    fields = tuple(k)
    new = tuple.__new__  # the NamedTuple's own __new__ is a Python function: slower
    return [new(KernelStep, tuple(None if f is None else f[i:i + 1] for f in fields)) for i in range(obs.shape[0])]


MIN_BATCH = 128
"""Rows from which a compiled kernel's observations share one batched pass (see the module docstring)."""


class Batch:
    """Begun observations of several monitors of one model, waiting for one shared kernel pass."""

    def __init__(self, min_batch: int = MIN_BATCH):
        if isinstance(min_batch, bool) or int(min_batch) < 1:
            raise ValueError(f"min_batch must be an int >= 1, got {min_batch!r}")
        self.min_batch = int(min_batch)
        self._items: dict = {}  # id(pipeline) -> (pipeline, Begun, context, seconds its begin took)
        self.passes = 0
        """Shared kernel passes run (one per ``run`` and group of one model and diagnostics setting)."""
        self.rows = 0
        """Observations evaluated through those passes."""
        self.largest = 0
        """The most rows one pass has had."""
        self.single_rows = 0
        """Observations of a group below ``min_batch`` rows on a compiled kernel, stepped one by one."""

    def __contains__(self, pipe) -> bool:
        return id(pipe) in self._items

    def __len__(self) -> int:
        return len(self._items)

    def add(self, pipe: MonitorPipeline, obs, stamp: float, tag=None, context=None):
        """Begin ``pipe``'s observation; it waits here for ``run``. Returns None, or the Rejection it got."""
        if pipe in self:  # one per pipeline: its second observation needs the first one's state
            self.run()
        b = pipe.monitor.begin_observation(obs, stamp, tag)
        if isinstance(b, Rejection):
            return b
        self._items[id(pipe)] = (pipe, b, context, time.perf_counter() - b.t0)
        return None

    def run(self) -> int:
        """Evaluate every waiting observation, one kernel pass per model; returns how many were evaluated."""
        items, self._items = list(self._items.values()), {}  # emptied first: handing out may add again
        if not items:
            return 0
        groups: dict = {}
        for it in items:
            mon = it[0].monitor
            groups.setdefault((id(mon.fast), mon.action_diagnostics), []).append(it)
        for group in groups.values():
            mon0 = group[0][0].monitor
            t1 = time.perf_counter()
            rows = None
            shared = len(group) >= self.min_batch or (len(group) > 1 and mon0.fast.backend != "c")
            if shared:
                rows = kernel_rows(mon0.fast, np.stack([it[1].obs for it in group]),
                                   np.stack([it[1].prev for it in group]), mon0.action_diagnostics)
            if rows is None:
                rows = [it[0].monitor.step_kernel(it[1]) for it in group]
            share = (time.perf_counter() - t1) / len(group)  # each robot's share of the pass
            if shared:
                self.passes += 1
                self.rows += len(group)
                self.largest = max(self.largest, len(group))
            else:
                self.single_rows += len(group)
            for (pipe, b, context, began), k in zip(group, rows):
                mon = pipe.monitor
                # compute_time_us: this robot's begin, its share of the pass and its own finish
                r = mon.finish_observation(b, k, complete=pipe.worker is None,
                                           t0=time.perf_counter() - began - share)
                pipe.hand_out(r, context)
        return len(items)


class KreissShare:
    """One Kreiss executor for a fleet; ``view()`` gives each pipeline its own jobs and results.

    The views route results by job id on the caller's thread (``results`` is read there), so a
    pipeline only ever sees its own robot's constants.
    """

    def __init__(self, kind: str = "auto"):
        if kind not in KREISS_EXECUTORS:
            raise ValueError(f"kreiss_executor must be one of {sorted(KREISS_EXECUTORS)}, got {kind!r}")
        self.executor = KREISS_EXECUTORS[kind]()
        self._owner: dict = {}  # job id -> view

    def view(self) -> "KreissView":
        return KreissView(self)

    def route(self) -> None:
        """Move the results that came back to the views that submitted them."""
        res = self.executor.results
        while res:
            job, k, us, ok = res.popleft()
            v = self._owner.pop(job, None)
            if v is not None:
                v.outstanding -= 1
                v._results.append((job, k, us, ok))

    def close(self, timeout: float = 2.0) -> None:
        self.executor.close(timeout)


class KreissView:
    """What a MonitorPipeline needs of a Kreiss executor (submit, results, outstanding, alive, kind), shared."""

    def __init__(self, share: KreissShare):
        self._share = share
        self._results: deque = deque()
        self.outstanding = 0

    @property
    def kind(self) -> str:
        return self._share.executor.kind

    @property
    def alive(self) -> bool:
        return self._share.executor.alive

    @property
    def results(self) -> deque:
        self._share.route()
        return self._results

    def submit(self, M: np.ndarray) -> Optional[int]:
        job = self._share.executor.submit(M)
        if job is not None:
            self._share._owner[job] = self  # before route() can run: both on the caller's thread
            self.outstanding += 1
        return job

    def close(self, timeout: float = 0.0) -> None:
        """Nothing: the fleet closes the shared executor once every pipeline has flushed."""


class Fleet:
    """The monitors of several robots of one model with one kernel pass per batch (see the module docstring).

    ``monitors``: robot name -> StabilityMonitor (all of one loaded model: they share ``model.fast``).
    The callbacks are a MonitorPipeline's with the robot's name first: ``on_fast(name, report)``,
    ``on_report(name, report, context)``, ``on_action(name, result, context)``,
    ``on_episode(name, result, context)``. ``observation`` begins an observation and returns None
    while it waits for the batch (or the Rejection, or None while it waits for an earlier step's
    action); ``run()`` evaluates the batch: the caller calls it when the messages that arrived
    together have been taken (the node: once per executor round). ``min_batch``: see the module docstring.
    """

    def __init__(self, monitors: dict, on_fast: Callable = None, on_report: Callable = None,
                 on_action: Callable = None, on_episode: Callable = None, pair_timeout: float = 0.05,
                 kreiss_executor: str = "auto", worker: bool = True, max_in_flight: int = 4,
                 clock=time.monotonic, min_batch: int = MIN_BATCH):
        if not monitors:
            raise ValueError("a fleet needs at least one robot")
        kernels = {id(m.fast) for m in monitors.values()}
        if len(kernels) != 1:
            raise ValueError("every robot of a fleet must run the same loaded model (one kernel)")
        self.batch = Batch(min_batch)
        self.kreiss = KreissShare(kreiss_executor) if worker else None
        self.pipelines: dict[str, MonitorPipeline] = {}
        bind = lambda f, name: (lambda *a: f(name, *a)) if f is not None else None  # noqa: E731
        for name, mon in monitors.items():
            if not isinstance(mon, StabilityMonitor):
                raise TypeError(f"robot {name!r}: expected a StabilityMonitor, got {type(mon).__name__}")
            pipe = MonitorPipeline(mon, on_fast=bind(on_fast, name), on_report=bind(on_report, name),
                                   on_action=bind(on_action, name), on_episode=bind(on_episode, name),
                                   worker=worker, max_in_flight=max_in_flight, pair_timeout=pair_timeout,
                                   clock=clock, executor=self.kreiss.view() if worker else None)
            pipe.batch = self.batch
            self.pipelines[name] = pipe

    def monitor(self, name: str) -> StabilityMonitor:
        return self.pipelines[name].monitor

    def observation(self, name: str, obs, stamp: float, tag=None, context=None):
        return self.pipelines[name].observation(obs, stamp, tag, context)

    def action(self, name: str, action, stamp: Optional[float] = None, tag=None, context=None):
        return self.pipelines[name].action(action, stamp, tag, context)

    def episode_event(self, name: str, event, episode, step=0, context=None):
        return self.pipelines[name].episode_event(event, episode, step, context)

    def run(self) -> int:
        """Evaluate the observations waiting in the batch (one kernel pass); returns how many."""
        return self.batch.run()

    def flush(self, wait: float = 0.0) -> int:
        """Evaluate the batch, then flush every pipeline (Kreiss results, pairing timeouts); returns reports held."""
        self.batch.run()
        return sum(p.flush(wait) for p in self.pipelines.values())

    @property
    def held(self) -> int:
        return sum(p.held for p in self.pipelines.values())

    @property
    def waiting(self) -> bool:
        return any(p.waiting for p in self.pipelines.values())

    def close(self, wait: float = 0.5) -> None:
        """Hand out everything (waiting up to ``wait`` s for Kreiss results), then stop the shared executor."""
        self.batch.run()
        deadline = time.monotonic() + wait  # one wait for the fleet, not one per robot
        for p in self.pipelines.values():
            p.close(max(0.0, deadline - time.monotonic()))
        if self.kreiss is not None:
            self.kreiss.close()
            self.kreiss = None
