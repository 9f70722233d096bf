# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor's input-stream bookkeeping (salsa_ros.ros.nodes.input_health), as plain Python."""
import pytest

from salsa_ros.ros.nodes.input_health import MAX_LOST_JUMP, LostEvents, SequenceGaps, ShareWindow


def test_sequence_gaps_count_what_never_arrived_and_take_a_new_baseline_on_a_restart():
    g = SequenceGaps()
    for seq in (500, 501, 505, 506, 510):  # joined at 500 (what came before is not a loss): 3 + 3 missing
        g.update(seq)
    assert g.dropped == 6
    for seq in (1, 2, 4):  # a restarted publisher numbers from 1 again: a new baseline, then 1 gap
        g.update(seq)
    assert g.dropped == 7
    for seq in (None, 0, 2 ** 64 - 1):  # rmw without sequence numbers: nothing counted, baseline dropped
        g.update(seq)
    g.update(100)
    assert g.dropped == 7
    g.counting = False  # several publishers: their interleaved numbers are not gaps
    for seq in (200, 5, 300):
        g.update(seq)
    assert g.dropped == 7


def test_lost_events_use_total_count_deltas_and_ignore_garbage():
    lost = LostEvents()
    lost.update(3)
    lost.update(10)
    assert lost.lost == 10 and lost.ignored == 0
    lost.update(18446744073709551615)  # the rmw total seen after lost 10 MB messages: not believed
    lost.update(9)  # backwards: not believed either
    assert lost.lost == 10 and lost.ignored == 2
    lost.update(12)
    assert lost.lost == 12
    lost.update(12 + MAX_LOST_JUMP)  # the largest believable jump is believed
    assert lost.lost == 12 + MAX_LOST_JUMP and lost.ignored == 2


@pytest.mark.parametrize("window", [1.0, 3.0])
def test_share_window_measures_over_the_window_only(window):
    w = ShareWindow(window, min_offered=10)
    assert w.update(0.0, 0, 0) is None
    assert w.update(1.0, 100, 100) == (100, 100)
    # from t = 1 on only half the offered observations are evaluated
    t, off, ev = 1.0, 100, 100
    for _ in range(10):
        t, off, ev = t + 1.0, off + 100, ev + 50
        res = w.update(t, off, ev)
    span = int(window)  # ticks every 1 s: the window covers `window` ticks of 100 offered, 50 evaluated
    assert res == (50 * span, 100 * span)
    assert w.update(t + 1.0, off + 25, ev + 25) == (50 * (span - 1) + 25, 100 * (span - 1) + 25)


def test_share_window_says_nothing_about_a_trickle():
    w = ShareWindow(5.0, min_offered=20)
    w.update(0.0, 0, 0)
    assert w.update(1.0, 19, 0) is None
    assert w.update(2.0, 20, 0) == (0, 20)
