# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""StabilityMonitor's per-observation path and its set-up, pinned value by value.

Came from the mutation triage of salsa_ros/runtime/monitor_core.py (mutmut 3.10, the ``__init__`` /
``_check_range`` / ``reject`` / ``reset_counters`` / ``on_observation`` / ``make_detector`` /
``KreissWorker.close`` survivors): the Report's bookkeeping fields (stamp, model_id, kernel,
bad_input_count), the risk-change flag and the risk_raised counter, the step-tag counters at their
edges, an early action of a new episode used (clipped) as a_{t-1}, ``reject`` for each source, what
a fresh monitor and ``reset_counters`` start from, the plausible-range check's conversion, the
detector seam's config and model handling, floating-point warnings kept off the hot path, and a
Kreiss worker that does not finish in time being killed. Expected values come from the model's
arrays (numpy) or are written out here; stamps are injected, nothing sleeps.
"""
import math
import time
import warnings

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime.monitor_core import (DUPLICATE, KreissWorker, Rejection, Report, StabilityMonitor,
                                            make_detector)
from salsa_ros.runtime.risk import RiskConfig


def _ref_A(m, o):
    """A_t from the file's arrays (not the kernel): 2 tanh(W_k relu(... W_0 x + b_0) + b_k), no a_{t-1} input."""
    w = {k: np.asarray(v, dtype=np.float64) for k, v in m.arrays.items()}
    x = (np.asarray(o, float) - w["obs_offset"]) / w["obs_scale"]
    layers = sorted({int(k.split(".")[1]) for k in w if k.startswith("dynamics_net.")})
    for j, i in enumerate(layers):
        x = w[f"dynamics_net.{i}.weight"] @ x + w[f"dynamics_net.{i}.bias"]
        if j < len(layers) - 1:
            x = np.maximum(x, 0)
    h = m.latent_dim
    return 2 * np.tanh(x).reshape(h, h)


OBS = [0.1, 0.2, 0.3]


# --- the Report's own fields -----------------------------------------------------------------------------------
def test_report_carries_stamp_model_id_kernel_and_bad_input_count(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    assert mon.on_observation([np.nan, 0.0, 0.0], 1.0).kind == "nan"  # one bad input before the report
    r = mon.on_observation(OBS, 12.25)
    assert isinstance(r, Report) and r.seq == 1
    assert r.stamp == 12.25 and isinstance(r.stamp, float)  # the caller's clock, as given
    assert r.model_id == stable_model.model_id != ""
    assert r.bad_input_count == 1 == mon.bad_input_count  # counted so far, as status shows it
    # the report against numpy on the model's own arrays
    A = _ref_A(stable_model, OBS)
    np.testing.assert_allclose(r.A, A, atol=1e-12)
    lam = np.linalg.eigvals(np.eye(3) + A)
    assert r.spectral_radius == pytest.approx(np.abs(lam).max(), abs=1e-12)
    assert r.max_imag == pytest.approx(np.abs(lam.imag).max(), abs=1e-12)
    np.testing.assert_allclose(np.sort(r.eigenvalues.real), np.sort(lam.real), atol=1e-12)
    # the kernel pass is attached (detectors read it): the same step the report was built from
    assert r.kernel is not None
    np.testing.assert_array_equal(r.kernel.A[0], r.A)
    assert float(r.kernel.spectral_radius[0]) == r.spectral_radius
    np.testing.assert_array_equal(r.kernel.action[0], r.predicted_action)


def test_compute_time_lies_inside_the_call(stable_model):
    # not a timing assertion: the monitor's own interval is inside the one measured around the call
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    t_a = time.perf_counter()
    r = mon.on_observation(OBS, 0.0)
    t_b = time.perf_counter()
    assert 0.0 <= r.compute_time_us <= (t_b - t_a) * 1e6


# --- risk flag changes and the risk_raised counter --------------------------------------------------------------
def test_risk_changed_and_risk_raised_count_only_raises(stable_model):
    # rho(I + A) is 0.5 at every step; the thresholds move around it (reconfigure keeps the flag's state)
    above, below = RiskConfig(0.4, 0.3, 1, 1), RiskConfig(0.7, 0.6, 1, 1)
    mon = StabilityMonitor(stable_model, RiskConfig(0.4, 0.3, 1, 1), kreiss_every=0)
    seen = []
    for cfg in (above, above, below, below, above, above):
        mon.reconfigure(risk_config=RiskConfig(**vars(cfg)))
        r = mon.on_observation(OBS, 0.0)
        seen.append((r.at_risk, r.risk_changed, mon.counts["risk_raised"]))
    assert seen == [(True, True, 1), (True, False, 1),     # raised once, then held: no change
                    (False, True, 1), (False, False, 1),   # cleared: a change, but not a raise
                    (True, True, 2), (True, False, 2)]     # raised again: counted on


# --- step-tag counters at their edges ---------------------------------------------------------------------------
def test_missed_and_out_of_order_counters_at_their_edges(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    for step in (0, 2):
        mon.on_observation(OBS, 0.0, tag=(3, step))
    assert mon.counts["observations_missed"] == 1
    mon.on_observation(OBS, 0.0, tag=(3, 1))  # late: the last missed one came after all, down to 0
    assert mon.counts["observations_missed"] == 0 and mon.counts["observations_out_of_order"] == 1
    mon2 = StabilityMonitor(stable_model, kreiss_every=0)
    for step in (0, 3, 1):
        mon2.on_observation(OBS, 0.0, tag=(6, step))
    assert mon2.counts["observations_missed"] == 1 and mon2.counts["observations_out_of_order"] == 1
    # the highest step again (not the last one): a replayed step, a duplicate (issue 25); neither a gap nor late
    r = mon2.on_observation(OBS, 0.0, tag=(6, 3))
    assert isinstance(r, Rejection) and r.kind == DUPLICATE and mon2.counts["duplicates"] == 1
    assert mon2.counts["observations_missed"] == 1 and mon2.counts["observations_out_of_order"] == 1


def test_episode_end_event_tail_counted_back_to_zero(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    for step in range(5):
        mon.on_observation(OBS, float(step), tag=(2, step))
    assert mon.on_episode_event(2, 2, 6) is True  # truncated after 6 steps: observation 5 not seen
    assert mon.counts["observations_missed"] == 1
    mon.on_observation(OBS, 5.0, tag=(2, 5))  # it overtook the event: nothing missed after all
    assert mon.counts["observations_missed"] == 0


def test_early_action_of_a_new_episode_is_its_next_steps_clipped_previous_action(stable_model):
    m = stable_model
    hi = float(m.action_high[0])
    assert float(m.reset_action[0]) != hi
    mon = StabilityMonitor(m, kreiss_every=0)
    mon.on_observation(OBS, 0.0, tag=(5, 9))  # step 9 > episode 6: a later episode is not a restart
    mismatched = mon.counts["prev_action_mismatch"]  # (step 9 came without the action of step 8)
    res = mon.on_action([hi + 1.0], 0.1, tag=(6, 0))  # episode 6's first action; its observation was lost
    assert res.clipped
    r = mon.on_observation(OBS, 0.2, tag=(6, 1))
    np.testing.assert_array_equal(r.prev_action, [hi])  # kept across the new episode, the clipped value
    assert mon.counts["prev_action_mismatch"] == mismatched and mon.counts["observations_missed"] == 1


# --- reject(): messages the caller could not turn into a vector -------------------------------------------------
def test_reject_counts_each_source_once(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    assert isinstance(mon.on_observation(OBS, 0.0), Report)  # observations_received starts at 1
    r1 = mon.reject("observation", "not_numeric", "joint 'x' missing")
    r2 = mon.reject("observation", "not_numeric", "joint 'y' missing")
    assert r1 == Rejection("observation", "not_numeric", "joint 'x' missing") and r1.is_bad
    assert mon.counts["observations_received"] == 3 and mon.counts["observations_accepted"] == 1
    assert mon.rejections["observation"]["not_numeric"] == 2 and mon.last_rejection is r2
    ra = mon.reject("action", "empty", "no effort")
    assert (ra.source, ra.kind, ra.detail) == ("action", "empty", "no effort")
    assert mon.counts["actions_received"] == 1 and mon.rejections["action"]["empty"] == 1
    re = mon.reject("episode", "bad_event", "unreadable event")
    assert (re.source, re.kind, re.detail) == ("episode", "bad_event", "unreadable event")
    assert mon.counts["episode_events_received"] == 1 and mon.rejections["episode"]["bad_event"] == 1
    assert mon.counts["observations_received"] == 3 and mon.counts["actions_received"] == 1  # each its own
    assert mon.bad_input_count == 4 and mon.last_rejection is re
    assert all(isinstance(v, str) for _, v in mon.status(0.1).values)  # /diagnostics values stay strings


# --- a fresh monitor, and what reset_counters clears ---------------------------------------------------------------
def test_fresh_monitor_and_reset_start_from_nothing(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=1)
    assert mon.kreiss_last_seq == 0 and math.isnan(mon.kreiss_last)  # no Kreiss constant yet: no report has one
    assert mon.last_action_time is None
    assert mon.expects_tagged_actions is False  # a bool, before any tagged action
    assert dict(mon.status(0.0).values)["compute_time_us_max"] == "0.0"  # nothing computed yet
    mon.on_observation(OBS, 0.0)
    assert mon.kreiss_last_seq == 1
    mon.reset_counters()
    assert mon.kreiss_last_seq == 0 and dict(mon.status(0.1).values)["compute_time_us_max"] == "0.0"
    mon.on_observation(OBS, 0.2)
    mon.reset()
    assert mon.kreiss_last_seq == 0 and dict(mon.status(0.3).values)["compute_time_us_max"] == "0.0"


def test_untagged_stream_without_tagged_actions_does_not_wait(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    mon.on_observation(OBS, 0.0, tag=(0, 0))
    # no tagged action seen: only the step right after the last one waits, not a later one
    assert mon.awaits_previous_action((0, 1)) is True and mon.awaits_previous_action((0, 5)) is False


def test_tagged_action_after_untagged_observations_is_used(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    mon.on_observation(OBS, 0.0)  # untagged: no episode start from a tag
    res = mon.on_action([0.25], 0.1, tag=(0, 0))
    assert not isinstance(res, Rejection) and res.residual is not None
    assert mon.on_observation(OBS, 0.2).prev_action.tolist() == [0.25]


# --- configuration -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rng_", [(["a", "b", "c"], [1, 1, 1]), ([None, 0, 0], [1, 1, 1])])
def test_non_numeric_plausible_range_is_a_value_error(stable_model, rng_):
    with pytest.raises(ValueError, match="observation_range"):
        StabilityMonitor(stable_model, observation_range=rng_)


def test_make_detector_hands_its_config_on_and_refuses_a_missing_model():
    shipped = load_model("salsa_ros/models/pendulum_h3.npz")
    det = make_detector("salsa", RiskConfig(0.987, 0.5, 3, 4), shipped)
    assert det.detector.threshold == 0.987  # the monitor's threshold, not the calibrated one
    with pytest.raises(ValueError):  # the node catches ValueError: no model is refused, not an AttributeError
        make_detector("salsa", RiskConfig(), None)


# --- floating point on the hot path --------------------------------------------------------------------------
HUGE = [1.7e308, 0.0, 1.7e308]
"""Finite, and overflows inside the dynamics net of ``model`` while A_t stays finite (tanh saturates)."""


def test_overflow_inside_the_net_raises_no_warning(model):
    was = model.fast.backend
    model.fast.set_backend("numpy")  # numpy's kernel does overflow on it (the compiled one is silent)
    try:
        with np.errstate(over="warn"), pytest.warns(RuntimeWarning):
            k = model.fast.evaluate(np.asarray(HUGE)[None], model.reset_action[None], True)
    finally:
        model.fast.set_backend(was, strict=False)
    assert np.isfinite(k.A).all()
    mon = StabilityMonitor(model, kreiss_every=0)
    with np.errstate(all="warn"), warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = mon.on_observation(HUGE, 0.0)
    assert isinstance(r, Report) and np.isfinite(r.spectral_radius)


def test_non_finite_a_is_rejected_not_raised(model):
    # found by the triage: the kernel's eigen-solve raised LinAlgError on the NaN A_t before the OVERFLOW check
    mon = StabilityMonitor(model, kreiss_every=0)
    r = mon.on_observation([1.7e308] * 3, 0.0)  # finite input; the net gives inf - inf = NaN
    assert isinstance(r, Rejection) and (r.source, r.kind) == ("observation", "overflow")
    assert mon.rejections["observation"]["overflow"] == 1 and mon.bad_input_count == 1
    assert isinstance(mon.on_observation([0.1, 0.2, 0.3], 0.1), Report)  # and it goes on


# --- the Kreiss worker process ------------------------------------------------------------------------------------
def test_kreiss_worker_close_kills_a_busy_child_and_is_idempotent():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((60, 60))
    M *= 0.9 / np.abs(np.linalg.eigvals(M)).max()  # stable: a finite Kreiss constant of seconds of work
    w = KreissWorker()
    assert w.alive
    proc = w._proc
    assert w.submit(M) == 0
    w.close(timeout=0.1)  # the child is still importing or computing (seconds): not waited for
    assert proc.returncode is not None and proc.returncode < 0  # killed by a signal, not a clean exit
    assert not w.alive
    w.close()  # a second close is a no-op
    assert w.submit(np.eye(2)) is None


# --- replays, time going back, duplicate resets (issue 25) ------------------------------------------------------
def test_a_replayed_step_range_is_rejected_as_duplicates_and_new_steps_still_count(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    for step in range(10):
        assert isinstance(mon.on_observation(OBS, float(step), tag=(1, step)), Report)
    replay = [mon.on_observation(OBS, 20.0 + step, tag=(1, step)) for step in range(3, 8)]
    assert all(isinstance(r, Rejection) and r.kind == DUPLICATE for r in replay)
    assert mon.counts["duplicates"] == 5 and mon.counts["observations_accepted"] == 10
    assert mon.bad_input_count == 0  # a replay is not bad input
    assert isinstance(mon.on_observation(OBS, 30.0, tag=(1, 10)), Report)  # the stream goes on
    # a restarted sim (step 0 of the same episode number again) is not a replay: it starts over
    assert isinstance(mon.on_observation(OBS, 31.0, tag=(1, 0)), Report)
    assert isinstance(mon.on_observation(OBS, 32.0, tag=(1, 1)), Report)
    assert mon.counts["observations_accepted"] == 13


def test_reset_pairing_forgets_actions_and_tags_but_keeps_detector_and_counters(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    mon.on_observation(OBS, 0.0, tag=(0, 0))
    mon.on_action([0.5], 0.0, tag=(0, 0))
    r = mon.on_observation(OBS, 0.1, tag=(0, 1))
    assert r.prev_action[0] == pytest.approx(0.5)
    episodes = mon.counts["episodes"]
    mon.reset_pairing()
    r = mon.on_observation(OBS, 0.0, tag=(0, 1))  # a step already evaluated is still a duplicate
    assert isinstance(r, Rejection) and r.kind == DUPLICATE
    r = mon.on_observation(OBS, 0.0, tag=(0, 2))  # a new one is paired afresh: a_(0, 1) was forgotten
    assert isinstance(r, Report)
    assert np.array_equal(r.prev_action, np.asarray(stable_model.reset_action, dtype=float))
    assert mon.counts["observations_accepted"] == 3 and mon.counts["episodes"] == episodes
    assert mon.counts["prev_action_mismatch"] == 1


def test_a_duplicate_reset_event_is_not_counted_as_an_episode(stable_model):
    mon = StabilityMonitor(stable_model, kreiss_every=0)
    assert mon.on_episode_event(0, 4, 0) is True
    assert mon.on_episode_event(0, 4, 0) is False  # the same RESET again, nothing observed in between
    assert mon.counts["episodes"] == 1
    mon.on_observation(OBS, 0.0)
    assert mon.on_episode_event(0, 5, 0) is True and mon.counts["episodes"] == 2
