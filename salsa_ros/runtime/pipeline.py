# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One pass per message through a monitor: publication order, the pairing waits, the Kreiss constants off-thread.

``MonitorPipeline`` is what a node calls for each observation, action and episode event; the
monitor itself (``salsa_ros.runtime.monitor_core.StabilityMonitor``) evaluates one observation and
keeps the counters. Apart from it because this is scheduling (what waits for what, what is handed out
when), not the stability evaluation: the monitor is usable offline without any of it.
"""
from __future__ import annotations

import time
from collections import deque

from salsa_ros.runtime.kreiss_executors import KREISS_EXECUTORS
from salsa_ros.runtime.monitor_core import MAX_WAITING, Rejection, StabilityMonitor


class MonitorPipeline:
    """What the node calls once per message: evaluation, publication order and Kreiss bookkeeping, without ROS.

    ``observation(obs, stamp, tag, context)`` evaluates s_t (``StabilityMonitor``),
    calls ``on_fast(report)`` at once (the node publishes rho, Im lambda and the
    risk flag there) and ``on_report(report, context)`` when the report is
    complete, always in evaluation order. A report whose Kreiss constant is due
    waits for it, computed by a ``KreissWorker`` process or a ``KreissThread``
    (``kreiss_executor``), and so do the reports
    after it (order is kept); ``flush()`` hands out what has come back (the node
    calls it from a short timer while ``held`` is non-zero). No Kreiss constant
    is ever computed in the caller: when the worker is busy (``max_in_flight``
    jobs) or gone, the report goes out with kreiss NaN and counts["kreiss_skipped"]
    counts it, and so while the worker is not yet ``ready`` (a process importing
    at start or configure). With ``worker=False`` (offline use) Kreiss constants are computed
    in the caller and nothing is held.

    Pairing. s_t must be evaluated with the a_{t-1} executed before it, whatever order or rate the
    topics deliver in. With step tags the monitor keeps recent actions by tag, so s_t = (e, t) is
    evaluated with a_(e, t-1) even when later actions came first. When a_(e, t-1) has not come yet
    (``StabilityMonitor.awaits_previous_action``), s_t waits for it; later observations and episode
    events wait behind it, in order. Each waiting observation is evaluated when its action comes, or
    when a later action of its controller proves that action lost, or after ``pair_timeout`` seconds
    (``flush``), or when more than MAX_WAITING wait; the last three use the latest action and count
    ``prev_action_mismatch``. Untagged streams are paired in arrival order. Whether a newer observation
    queues behind a waiting one or releases it is ``StabilityMonitor.queues_behind_waiting``: it queues
    once tagged actions are seen, and at the start of a stream until its first action or first stand-in
    (a_0 may come after s_2; a stream without actions is held up by one pair_timeout at its start, and
    then each observation waits only until the next one comes).
    """

    def __init__(self, monitor: StabilityMonitor, on_fast=None, on_report=None, worker: bool = True,
                 max_in_flight: int = 4, max_held: int = 1000, on_worker_result=None, pair_timeout: float = 0.05,
                 clock=time.monotonic, on_action=None, kreiss_executor: str = "auto", on_episode=None,
                 executor=None):
        self.monitor = monitor
        self.on_fast = on_fast or (lambda r: None)
        self.on_report = on_report or (lambda r, ctx: None)
        self.on_action = on_action or (lambda res, ctx: None)
        self.on_episode = on_episode or (lambda res, ctx: None)
        self.max_in_flight, self.max_held = int(max_in_flight), int(max_held)
        self.pair_timeout = float(pair_timeout)
        self._clock = clock
        self._held: deque = deque()   # (Report, context), in evaluation order
        self._jobs: dict = {}         # worker job id -> Report
        self._waiting: deque = deque()  # ("obs", (obs, stamp, tag, context), arrival) or ("event", ...), in order
        if kreiss_executor not in KREISS_EXECUTORS:
            raise ValueError(f"kreiss_executor must be one of {sorted(KREISS_EXECUTORS)}, got {kreiss_executor!r}")
        if not worker:
            self.worker = None
        elif executor is not None:  # one executor shared by several pipelines (salsa_ros.runtime.fleet)
            self.worker = executor
        else:
            self.worker = KREISS_EXECUTORS[kreiss_executor](on_result=on_worker_result)
        self.batch = None
        """A salsa_ros.runtime.fleet.Batch: new observations are begun and wait there for a kernel pass shared
        with other monitors of the model (None: evaluated at once). Every entry point first settles this
        pipeline's observation there, so its messages are still handled in arrival order."""

    def _settle(self) -> None:
        """Finish this pipeline's observation waiting in the shared batch, if one is (before its next message)."""
        if self.batch is not None and self in self.batch:
            self.batch.run()

    @property
    def held(self) -> int:
        """Count the reports evaluated but not yet handed to on_report (waiting for a Kreiss constant)."""
        return len(self._held)

    def observation(self, obs, stamp: float, tag=None, context=None):
        """Pass one observation through the monitor.

        Returns the Report, the Rejection, or None while it waits for the
        action of an earlier step (see Pairing) or, with a ``batch``, for the
        kernel pass it shares with other monitors of the model.
        """
        self._settle()
        w = self._waiting
        if w:
            if tag is not None and any(k == "obs" and x[2] == tag for k, x, _ in w):
                return self.monitor.duplicate(tag, stamp)  # a re-published copy of a waiting step
            last = next(x[2] for k, x, _ in reversed(w) if k == "obs")
            if tag is not None and tag > last and len(w) < MAX_WAITING and self.monitor.queues_behind_waiting:
                w.append(("obs", (obs, stamp, tag, context), self._clock()))  # in order, behind the others
                return None
            self._release(len(w))  # untagged, out of order, too many, no actions expected: they go with what is there
        if self.monitor.awaits_previous_action(tag):
            w.append(("obs", (obs, stamp, tag, context), self._clock()))
            return None
        if self.batch is not None:  # only here: an observation released from waiting is evaluated at once
            return self.batch.add(self, obs, stamp, tag, context)
        return self._evaluate(obs, stamp, tag, context)

    def episode_event(self, event, episode, step=0, context=None):
        """Pass an EpisodeEvent to the monitor after the observations that came before it.

        Returns the monitor's answer (True, False or the Rejection) or None
        while it waits behind observations; ``on_episode(result, context)``
        is called when it is applied.
        """
        self._settle()
        e = self.monitor.check_episode_event(event, episode, step)
        if isinstance(e, Rejection):
            return e
        if self._waiting:
            self._waiting.append(("event", (e, context), self._clock()))
            return None
        return self._apply_event(e, context)

    def _apply_event(self, e, context):
        res = self.monitor.apply_episode_event(*e)
        self.on_episode(res, context)
        return res

    @property
    def waiting(self) -> bool:
        """Tell whether an observation is waiting for an earlier step's action."""
        return bool(self._waiting)

    def _release(self, n: int) -> None:
        """Evaluate the first ``n`` waiting observations with what there is, then what is ready behind them."""
        w = self._waiting
        while w and n > 0:
            if self._pop_front() == "obs":
                n -= 1
        self._release_ready()

    def _release_ready(self) -> None:
        """Evaluate waiting observations from the front as long as their a_{t-1} is in or proven lost.

        Once observations no longer queue behind a waiting one (a young stream's first wait gave up), those
        queued while it was young go too, all but the newest: as if each had been released by the next.
        """
        w, mon = self._waiting, self.monitor
        while w and not (w[0][0] == "obs" and mon.awaits_previous_action(w[0][1][2])
                         and (mon.queues_behind_waiting or not any(k == "obs" for k, _, _ in list(w)[1:]))):
            self._pop_front()

    def _pop_front(self) -> str:
        """Evaluate (or apply) the first waiting item, whatever it waits for; returns its kind."""
        kind, item, _ = self._waiting.popleft()
        if kind == "obs":
            self._evaluate(*item)
        else:
            self._apply_event(*item)
        return kind

    def _evaluate(self, obs, stamp, tag, context):
        return self.hand_out(self.monitor.on_observation(obs, stamp, tag, complete=self.worker is None), context)

    def hand_out(self, r, context):
        """Publish an evaluated observation's Report (fast topics, Kreiss job, report in order); a Rejection as is."""
        if isinstance(r, Rejection):
            return r
        mon = self.monitor
        self.on_fast(r)
        if r.kreiss_pending:
            w = self.worker
            job = None
            # a worker still starting (a process importing, up to 2 s under load) would hold this report and
            # every one behind it: the report goes out now, without its Kreiss constant (counted as skipped)
            if (w.alive and getattr(w, "ready", True) and w.outstanding < self.max_in_flight
                    and len(self._held) < self.max_held):
                job = w.submit(mon.kreiss_matrix(r))
            if job is None:
                mon.skip_kreiss(r)
            else:
                self._jobs[job] = r
        if not self._held and not r.kreiss_pending:
            self.on_report(r, context)  # the common case: nothing held, hand it out now
        else:
            self._held.append((r, context))
            self.flush()
        return r

    def action(self, action, stamp: float | None = None, tag=None, context=None):
        """Record a_t, then evaluate the observations waiting for it (or for one it proves lost), if any.

        ``on_action(result, context)`` is called once the action is accepted.
        """
        self._settle()
        res = self.monitor.on_action(action, stamp, tag)
        if not isinstance(res, Rejection):
            self.on_action(res, context)
            if self._waiting:
                self._release_ready()
        return res

    def flush(self, wait: float = 0.0) -> int:
        """Attach Kreiss constants that came back, hand out held reports up to the first still pending.

        ``wait`` > 0 waits up to that many seconds for outstanding results (shutdown);
        what is still missing then goes out with kreiss NaN. Returns how many are still held.
        """
        self._settle()
        wt = self._waiting
        if wt and wait > 0:
            self._release(len(wt))
        while wt and self._clock() - wt[0][2] >= self.pair_timeout:
            self._release(1)  # its action did not come in time: evaluated with the latest one
        w = self.worker
        if w is None:
            return 0
        deadline = time.monotonic() + wait
        while True:
            while w.results:
                job, k, us, ok = w.results.popleft()
                r = self._jobs.pop(job, None)
                if r is not None and r.kreiss_pending:
                    self.monitor.apply_kreiss(r, k, us, ok)
            if not self._jobs or time.monotonic() >= deadline or not w.alive:
                break
            time.sleep(0.001)
        if self._jobs and (wait > 0 or not w.alive):
            for r in self._jobs.values():
                if r.kreiss_pending:
                    self.monitor.skip_kreiss(r)
            self._jobs.clear()
        held = self._held
        while held and not held[0][0].kreiss_pending:
            self.on_report(*held.popleft())
        return len(held)

    def close(self, wait: float = 0.5) -> None:
        """Hand out every held report (waiting up to ``wait`` s for Kreiss results), stop the worker."""
        self.flush(wait=wait)
        if self.worker is not None:
            self.worker.close()
            self.worker = None
