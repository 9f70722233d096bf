# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""What the monitor knows about its input streams beyond the messages it evaluates (plain Python, no rclpy).

* ``SequenceGaps``: messages that never reached the callback, from the gaps in the publisher's
  ``publication_sequence_number`` (rmw MessageInfo): a subscription queue that overflowed under load,
  best-effort loss on the wire. Counted only while one publisher writes the topic (MessageInfo does not
  say which publisher sent a message, and two interleaved writers' numbers are not gaps).
* ``LostEvents``: the rmw ``message_lost`` event, by deltas of its ``total_count`` (its
  ``total_count_change`` has been seen at 2147483647 and ``total_count`` at 1.8e19 after lost large
  messages: a total that goes backwards or jumps by more than ``MAX_LOST_JUMP`` is ignored, counted).
* ``ShareWindow``: the share of offered observations that were evaluated over the last ``window``
  seconds, from counter snapshots taken at each diagnostics tick.
* ``stamp_ns``: the header stamp of a stamped message as integer nanoseconds.
"""
from __future__ import annotations

from collections import deque

#: rmw's value for "no sequence number" (RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED) and rclpy's None
_UNSUPPORTED = (None, 0, 2 ** 64 - 1)

MAX_LOST_JUMP = 1 << 32
"""A message_lost total that grows by more than this between two events is not believed (no monitor sees
4e9 messages between two events)."""


class SequenceGaps:
    """Messages of one topic that did not reach the callback, from publication sequence numbers."""

    def __init__(self):
        self.dropped = 0
        self.counting = True  # set by the node from the graph: False while several publishers write the topic
        self._last = None

    def update(self, seq) -> None:
        """Take the publication_sequence_number of one received message."""
        if seq in _UNSUPPORTED or not self.counting:
            self._last = None
            return
        last, self._last = self._last, int(seq)
        if last is not None and seq > last + 1:
            self.dropped += int(seq) - last - 1
        # seq <= last: a new (or restarted) publisher; its numbers start a new baseline


class LostEvents:
    """The rmw message_lost event of one subscription, as a sane running total."""

    def __init__(self):
        self.lost = 0
        self.ignored = 0  # events whose total went backwards or jumped implausibly
        self._total = 0

    def update(self, total_count) -> None:
        total = int(total_count)
        delta = total - self._total
        if delta < 0 or delta > MAX_LOST_JUMP:
            self.ignored += 1
            return
        self._total = total
        self.lost += delta


class ShareWindow:
    """Evaluated / offered observations over the last ``window`` seconds of diagnostics ticks."""

    def __init__(self, window: float = 5.0, min_offered: int = 20):
        self.window = float(window)
        self.min_offered = int(min_offered)
        self._snaps: deque = deque()

    def update(self, now: float, offered: int, evaluated: int):
        """Add a snapshot of the running totals; returns (evaluated, offered) over the window, or None.

        None while fewer than ``min_offered`` observations were offered in the window (a trickle
        says nothing about overload).
        """
        s = self._snaps
        s.append((float(now), int(offered), int(evaluated)))
        while len(s) > 2 and s[1][0] <= now - self.window:
            s.popleft()  # keep the newest snapshot at or before the window's start as its base
        t0, o0, e0 = s[0]
        d_off, d_eval = offered - o0, evaluated - e0
        if d_off < self.min_offered:
            return None
        return d_eval, d_off

    def clear(self) -> None:
        self._snaps.clear()


def stamp_ns(msg):
    """Return the header stamp of ``msg`` in integer nanoseconds, or None for an unstamped type or a zero stamp."""
    h = getattr(msg, "header", None)
    if h is None:
        return None
    ns = int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)
    return ns or None
