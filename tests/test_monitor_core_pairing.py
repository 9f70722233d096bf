# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Pairing of observations with actions in monitor_core, edge by edge.

StabilityMonitor evaluates s_t = (e, t) with the action tagged (e, t-1); MonitorPipeline makes an observation
wait for it, queues what comes behind, and releases the queue on a later action, a timeout, an untagged
observation or a full queue. These tests check which action each observation was evaluated with (rho against
numpy written here from the model's arrays, or the exact a_{t-1}), the order of released reports, the counters
and what an episode reset keeps or clears.

They came from the mutation-testing triage of salsa_ros/runtime/monitor_core.py (mutmut 3.10, the pairing
group: StabilityMonitor._actions / awaits_previous_action / episode events / duplicate / _reset_prev / on_action,
MonitorPipeline._waiting / _release / observation / episode_event / _evaluate / action); each test kills
survivors of that run.
"""
import math

import numpy as np
import pytest

from conftest import STABLE_M
from salsa_ros.runtime.monitor_core import (ACTION_MEMORY, EVENT_RESET, EVENT_TRUNCATED, MAX_WAITING, ActionResult,
                                            Report, StabilityMonitor)
from salsa_ros.runtime.pipeline import MonitorPipeline

OBS = [0.1, 0.2, 0.3]  # an observation of the small model (its A_t does not see a_{t-1})


def _ref_A(m, o, prev):
    """A_t written out here from the file's arrays (not the kernel): 2 tanh(W_k relu(... W_0 x + b_0) + b_k)."""
    w = {k: np.asarray(v, dtype=np.float64) for k, v in m.arrays.items()}
    x = (np.asarray(o, float) - w["obs_offset"]) / w["obs_scale"]
    if m.config.dynamics_uses_prev_action:
        x = np.concatenate([x, 2 * (prev - w["action_low"]) / (w["action_high"] - w["action_low"]) - 1])
    layers = sorted({int(k.split(".")[1]) for k in w if k.startswith("dynamics_net.")})
    for j, i in enumerate(layers):
        x = w[f"dynamics_net.{i}.weight"] @ x + w[f"dynamics_net.{i}.bias"]
        if j < len(layers) - 1:
            x = np.maximum(x, 0)
    h = m.latent_dim
    return 2 * np.tanh(x).reshape(h, h)


def _ref_rho(m, o, prev):
    return float(np.abs(np.linalg.eigvals(np.eye(m.latent_dim) + _ref_A(m, o, prev))).max())


def _check_pairs(m, out, obs, prevs):
    """Each report (ctx, prev_action, rho) against the a_{t-1} it should have used, rho from numpy."""
    assert len(out) == len(prevs)
    for (ctx, prev, rho), o, want in zip(out, obs, prevs):
        want = np.clip(want, m.action_low, m.action_high)
        np.testing.assert_array_equal(prev, want, err_msg=str(ctx))
        assert rho == pytest.approx(_ref_rho(m, o, want), abs=1e-10), ctx


def _pipe(mon, out, clock=lambda: 0.0, **kw):
    """An offline pipeline (no Kreiss worker) that records (ctx, a_{t-1}, rho) of each report handed out."""
    return MonitorPipeline(mon, on_report=lambda r, ctx: out.append((ctx, r.prev_action.copy(), r.spectral_radius)),
                           worker=False, clock=clock, **kw)


def _random_run(m, seed, steps, pair_timeout=1.0):
    """Random s_t and a_t for ``steps`` steps of ``m``, a fresh monitor and its recording offline pipeline."""
    rng = np.random.default_rng(seed)
    obs, acts = rng.uniform(-1, 1, size=(steps, m.obs_dim)), rng.uniform(-1, 1, size=(steps, m.action_dim))
    mon, out = StabilityMonitor(m, kreiss_every=0), []
    return obs, acts, mon, out, _pipe(mon, out, pair_timeout=pair_timeout)


# --- the pipeline's waiting queue -------------------------------------------------------------------------------------
def test_duplicate_of_a_waiting_step_is_received_once_and_not_bad_input(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    pipe = _pipe(mon, [], pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (0, 0))
    pipe.action([0.5], 0.0, (0, 0))
    pipe.observation(OBS, 0.1, (0, 1))
    assert pipe.observation(OBS, 0.2, (0, 2)) is None  # waits for a_(0,1)
    dup = pipe.observation(OBS, 0.3, (0, 2))  # a copy of the waiting step: the pipeline answers it
    assert (dup.source, dup.kind, dup.is_bad) == ("observation", "duplicate", False)
    pipe.action([0.25], 0.0, (0, 1))
    assert not pipe.waiting
    # four observation messages came (s0, s1, s2, the copy); three were evaluated
    assert mon.counts["observations_received"] == 4 and mon.counts["duplicates"] == 1
    assert mon.counts["observations_accepted"] == 3 and mon.bad_input_count == 0
    dup = pipe.observation(OBS, 0.4, (0, 2))  # a copy of the last evaluated step: the monitor answers it
    assert dup.source == "observation" and dup.kind == "duplicate"
    assert mon.counts["observations_received"] == 5 and mon.counts["duplicates"] == 2


def test_untagged_observation_releases_the_waiting_ones_first_in_order(model_prev):
    m = model_prev
    rng = np.random.default_rng(21)
    obs, a0 = rng.uniform(-1, 1, size=(5, 4)), rng.uniform(-1, 1, size=2)
    mon = StabilityMonitor(m, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(obs[0], 0.0, (0, 0), "s0")
    pipe.action(a0, 0.0, (0, 0))
    pipe.observation(obs[1], 0.0, (0, 1), "s1")
    assert pipe.observation(obs[2], 0.0, (0, 2), "s2") is None
    assert pipe.observation(obs[3], 0.0, (0, 3), "s3") is None  # behind s2
    r = pipe.observation(obs[4], 0.0, None, "u")  # untagged: the waiting ones go first, with what there is
    assert isinstance(r, Report) and not pipe.waiting
    assert [c for c, _, _ in out] == ["s0", "s1", "s2", "s3", "u"]
    assert mon.counts["prev_action_mismatch"] == 2  # s2 and s3 without their own a_{t-1}
    _check_pairs(m, out, obs, [m.reset_action, a0, a0, a0, a0])


def test_a_full_waiting_queue_goes_out_in_order_and_the_newcomer_waits(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append(ctx), worker=False, clock=lambda: 0.0,
                           pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (0, 0), 0)
    pipe.action([0.5], 0.0, (0, 0))
    pipe.observation(OBS, 0.0, (0, 1), 1)
    for t in range(2, 2 + MAX_WAITING):  # a_(0,1) never comes: MAX_WAITING observations wait
        assert pipe.observation(OBS, 0.0, (0, t), t) is None
    assert out == [0, 1]
    n = 2 + MAX_WAITING
    assert pipe.observation(OBS, 0.0, (0, n), n) is None  # one too many: the queue goes out, this one waits
    assert out == list(range(n)) and pipe.waiting
    assert mon.counts["prev_action_mismatch"] == MAX_WAITING


def test_pair_timeout_releases_only_the_observation_that_timed_out(model_prev):
    m = model_prev
    rng = np.random.default_rng(22)
    obs, a0 = rng.uniform(-1, 1, size=(4, 4)), rng.uniform(-1, 1, size=2)
    now = [0.0]
    mon = StabilityMonitor(m, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, clock=lambda: now[0], pair_timeout=0.05)
    pipe.observation(obs[0], 0.0, (0, 0), "s0")
    pipe.action(a0, 0.0, (0, 0))
    pipe.observation(obs[1], 0.0, (0, 1), "s1")
    assert pipe.observation(obs[2], 0.0, (0, 2), "s2") is None  # arrives at 0.00
    now[0] = 0.03
    assert pipe.observation(obs[3], 0.03, (0, 3), "s3") is None  # arrives at 0.03
    now[0] = 0.06
    pipe.flush()  # s2 has waited 0.06 s > 0.05, s3 only 0.03 s: s3 keeps waiting for a_(0,2)
    assert [c for c, _, _ in out] == ["s0", "s1", "s2"] and pipe.waiting
    now[0] = 0.09
    pipe.flush()
    assert [c for c, _, _ in out] == ["s0", "s1", "s2", "s3"] and not pipe.waiting
    assert mon.counts["prev_action_mismatch"] == 2
    _check_pairs(m, out, obs, [m.reset_action, a0, a0, a0])


def test_at_the_start_a_newer_observation_queues_behind_the_one_waiting_for_the_first_action(model_prev):
    """Arrival s0 s1 s2 a0 a1 (the sim's a_0 overtaken by two observations): s1 goes with a0, s2 with a1.

    The in-order replay (s0 a0 s1 a1 s2 straight into a StabilityMonitor) is the reference. Before the first
    tagged action a newer observation used to release the waiting one: s1 went with the reset action."""
    m = model_prev
    obs, acts, mon, out, pipe = _random_run(m, 23, 3)
    ref_mon = StabilityMonitor(m, kreiss_every=0)
    ref = []
    for t in range(3):
        ref.append(ref_mon.on_observation(obs[t], 0.0, (0, t)).spectral_radius)
        if t < 2:
            ref_mon.on_action(acts[t], 0.0, (0, t))
    assert pipe.observation(obs[0], 0.0, (0, 0), "s0") is not None
    assert pipe.observation(obs[1], 0.0, (0, 1), "s1") is None  # waits for a_(0,0)
    assert pipe.observation(obs[2], 0.0, (0, 2), "s2") is None  # queues behind s1: no action seen yet, young
    assert [c for c, _, _ in out] == ["s0"]
    pipe.action(acts[0], 0.0, (0, 0))
    assert [c for c, _, _ in out] == ["s0", "s1"] and pipe.waiting  # s2 waits for a_(0,1)
    pipe.action(acts[1], 0.0, (0, 1))
    assert [c for c, _, _ in out] == ["s0", "s1", "s2"] and not pipe.waiting
    assert mon.counts["prev_action_mismatch"] == 0
    _check_pairs(m, out, obs, [m.reset_action, acts[0], acts[1]])
    assert [rho for _, _, rho in out] == pytest.approx(ref, abs=1e-12)


def test_a_tagged_action_that_overtakes_the_very_first_observation_is_kept_for_the_next_step(model_prev):
    """Arrival a0 s0 s1 a1 (the monitor's observation subscription matched the sim later than its action one, as
    seen in live joins, BENCHMARKS.md): s1 goes with a0, not with a1 standing in for a lost a0. An untagged action
    before any observation is still refused: nothing says which step it belongs to."""
    m = model_prev
    obs, acts, mon, out, pipe = _random_run(m, 24, 2)
    res = pipe.action(acts[0], 0.0, (0, 0))
    assert isinstance(res, ActionResult) and res.residual is None  # kept; nothing was predicted to compare it with
    assert pipe.observation(obs[0], 0.0, (0, 0), "s0") is not None
    assert pipe.observation(obs[1], 0.0, (0, 1), "s1") is not None  # a_(0,0) is in: no wait
    pipe.action(acts[1], 0.0, (0, 1))
    _check_pairs(m, out, obs, [m.reset_action, acts[0]])
    assert mon.counts["prev_action_mismatch"] == 0 and mon.bad_input_count == 0
    assert mon.counts["actions_received"] == mon.counts["actions_accepted"] == 2
    assert mon.counts["residuals"] == 2  # a0's too: taken when s0 came, as for any action that overtook its step
    mon2 = StabilityMonitor(m, kreiss_every=0)
    r = mon2.on_action(acts[0], 0.0)
    assert r.kind == "action_before_observation" and mon2.bad_input_count == 1
    assert mon2.on_observation(obs[0], 0.0).prev_action.tolist() == list(m.reset_action)


def test_a_stream_without_actions_is_held_up_once_by_pair_timeout_then_one_step(model):
    """Tagged observations, no actions ever: s1 waits pair_timeout (s2, s3 queue behind it); then the stream is
    taken as one without actions and each observation waits only for the next one (the one-step rule)."""
    now = [0.0]
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, clock=lambda: now[0], pair_timeout=0.05)

    def obs(t, when):
        now[0] = when
        return pipe.observation(OBS, when, (0, t), f"s{t}")

    assert obs(0, 0.0) is not None
    assert obs(1, 0.01) is None and obs(2, 0.02) is None and obs(3, 0.03) is None
    now[0] = 0.055
    pipe.flush()  # s1 has waited 0.045 s < 0.05: nothing goes yet
    assert [c for c, _, _ in out] == ["s0"] and mon.expects_tagged_actions is False
    now[0] = 0.065
    pipe.flush()  # s1's wait ran out: s1 with the stand-in, and s2 (as the one-step rule would have let it go)
    assert [c for c, _, _ in out] == ["s0", "s1", "s2"] and pipe.waiting  # s3 waits for the next observation
    assert obs(4, 0.07) is None  # s3 goes at once, s4 waits
    assert [c for c, _, _ in out] == ["s0", "s1", "s2", "s3"]
    assert obs(5, 0.08) is None
    assert [c for c, _, _ in out][-1] == "s4"  # one step behind, no pair_timeout any more
    assert mon.counts["prev_action_mismatch"] == 4  # s1 to s4 had no a_{t-1}
    ra = model.reset_action[0]
    assert all(p[0] == ra for _, p, _ in out)


def test_an_untagged_first_action_ends_the_start_wait_at_once(model):
    """Tagged observations with untagged actions: after the first action a newer observation releases the waiting
    one (as for a stream without actions), with no pair_timeout at the start."""
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (0, 0), "s0")
    assert pipe.observation(OBS, 0.0, (0, 1), "s1") is None
    pipe.action([0.5], 0.0, None)
    assert pipe.observation(OBS, 0.0, (0, 2), "s2") is None
    assert [(c, p[0]) for c, p, _ in out] == [("s0", model.reset_action[0]), ("s1", 0.5)]
    # an overflowing queue at the start ends the start wait too (the action did not come within MAX_WAITING steps)
    mon2 = StabilityMonitor(model, kreiss_every=0)
    out2 = []
    pipe2 = _pipe(mon2, out2, pair_timeout=1.0)
    n = 1 + MAX_WAITING
    for t in range(n):  # s0 evaluated, s1 waits, MAX_WAITING - 1 behind it
        pipe2.observation(OBS, 0.0, (0, t), t)
    assert [c for c, _, _ in out2] == [0]
    pipe2.observation(OBS, 0.0, (0, n), n)  # one too many: the queue goes out, this one waits
    assert [c for c, _, _ in out2] == list(range(n))
    pipe2.observation(OBS, 0.0, (0, n + 1), n + 1)  # from now on one step behind
    assert [c for c, _, _ in out2] == list(range(n + 1))


# --- episode events, actions and Kreiss bookkeeping through the pipeline ----------------------------------------------
def test_pipeline_episode_events_reach_the_monitor_with_their_fields_and_context(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    events, out = [], []
    pipe = _pipe(mon, out, on_episode=lambda res, ctx: events.append((ctx, res)))
    pipe.observation(OBS, 0.0)
    pipe.action([1.5], 0.0)
    assert pipe.episode_event(EVENT_RESET, 1, 0, "reset") is True and events == [("reset", True)]
    r = pipe.observation(OBS, 0.1)  # the RESET put a_{t-1} back to the reset action
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    assert mon.counts["episodes"] == 1
    for t in range(5):
        pipe.observation(OBS, 1.0 + t, (2, t))
        pipe.action([0.5], 1.0 + t, (2, t))
    # truncated after 6 steps: observation 5 never came (one step short is one missed, not zero)
    assert pipe.episode_event(EVENT_TRUNCATED, 2, 6, "end") is True and events[-1] == ("end", True)
    assert mon.counts["observations_missed"] == 1


def test_pipeline_action_hands_the_result_and_context_on_and_keeps_the_stamp(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    got = []
    pipe = MonitorPipeline(mon, worker=False, on_action=lambda res, ctx: got.append((res, ctx)))
    rep = pipe.observation(OBS, 1.0, (0, 0))
    res = pipe.action([0.5], 2.5, (0, 0), "a0")
    assert isinstance(res, ActionResult) and len(got) == 1 and got[0][0] is res and got[0][1] == "a0"
    np.testing.assert_allclose(res.residual, 0.5 - rep.predicted_action, rtol=0, atol=0)
    assert mon.last_action_time == 2.5


@pytest.mark.parametrize("limit", [{"max_in_flight": 0}, {"max_held": 0}])
def test_a_busy_or_full_worker_skips_the_kreiss_constant_at_once(stable_model, limit):
    mon = StabilityMonitor(stable_model, kreiss_every=1)
    seen = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: seen.append((r.kreiss_pending, r.kreiss)),
                           kreiss_executor="thread", **limit)
    try:
        pipe.observation(OBS, 0.0)
        # handed out at once with kreiss NaN, counted as skipped; nothing submitted, nothing held
        assert pipe.held == 0 and len(seen) == 1 and seen[0][0] is False and math.isnan(seen[0][1])
        assert mon.counts["kreiss_skipped"] == 1 and mon.counts["kreiss_computed"] == 0
    finally:
        pipe.close()


def test_reports_are_handed_out_only_with_their_kreiss_constant(stable_model):
    from salsa_ros.runtime.stability import kreiss_constant
    want = kreiss_constant(STABLE_M)
    mon = StabilityMonitor(stable_model, kreiss_every=2)
    seen = []  # what on_report saw at the time it was called
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: seen.append((ctx, r.kreiss_pending, r.kreiss)),
                           kreiss_executor="thread", max_in_flight=10)
    try:
        for i in range(4):
            pipe.observation(OBS, float(i), None, i)
        assert pipe.flush(wait=10.0) == 0
    finally:
        pipe.close()
    assert [c for c, _, _ in seen] == [0, 1, 2, 3]
    assert [p for _, p, _ in seen] == [False] * 4
    assert seen[0][2] == pytest.approx(want, rel=1e-6) and seen[2][2] == pytest.approx(want, rel=1e-6)
    assert math.isnan(seen[1][2]) and math.isnan(seen[3][2])


# --- what an episode start keeps and clears ---------------------------------------------------------------------------
@pytest.mark.parametrize("event", [True, False])
def test_actions_of_a_new_episode_that_came_before_its_first_observation_are_kept(model_prev, event):
    """a_(1,0) overtakes s_(1,0) (and the RESET event, if any): s_(1,1) is still evaluated with it."""
    m = model_prev
    rng = np.random.default_rng(8)
    obs, acts = rng.uniform(-1, 1, size=(4, 4)), rng.uniform(-1, 1, size=(3, 2))
    mon = StabilityMonitor(m, kreiss_every=0)
    mon.on_observation(obs[0], 0.0, (0, 0))
    mon.on_action(acts[0], 0.0, (0, 0))
    r01 = mon.on_observation(obs[1], 0.1, (0, 1))
    mon.on_action(acts[1], 0.1, (0, 1))
    mon.on_action(acts[2], 0.2, (1, 0))
    if event:
        assert mon.on_episode_event(EVENT_RESET, 1, 0) is True
    r10 = mon.on_observation(obs[2], 0.2, (1, 0))
    r11 = mon.on_observation(obs[3], 0.3, (1, 1))
    out = [(t, r.prev_action, r.spectral_radius) for t, r in (("01", r01), ("10", r10), ("11", r11))]
    _check_pairs(m, out, obs[1:], [acts[0], m.reset_action, acts[2]])
    assert mon.counts["prev_action_mismatch"] == 0
    assert mon.counts["episodes"] == 2  # episode 0's start and episode 1's, once each
    assert mon.counts["residuals"] == 3  # a_(1,0)'s residual taken when s_(1,0) came


def test_a_restarted_sim_does_not_reuse_the_earlier_runs_actions(model_prev):
    m = model_prev
    rng = np.random.default_rng(9)
    obs, acts = rng.uniform(-1, 1, size=(5, 4)), rng.uniform(-1, 1, size=(4, 2))
    mon = StabilityMonitor(m, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(obs[0], 0.0, (0, 0), "s00")
    pipe.action(acts[0], 0.0, (0, 0))
    pipe.observation(obs[1], 0.0, (0, 1), "s01")
    pipe.action(acts[1], 0.0, (0, 1))
    pipe.observation(obs[2], 0.0, (1, 0), "s10")
    pipe.action(acts[2], 0.0, (1, 0))
    assert pipe.episode_event(EVENT_RESET, 0, 0) is True  # the sim starts over at episode 0
    assert pipe.observation(obs[3], 0.0, (0, 0), "new s00") is not None
    # the first run's a_(0,0) is not this run's: s_(0,1) waits for the new one
    assert pipe.observation(obs[4], 0.0, (0, 1), "new s01") is None
    pipe.action(acts[3], 0.0, (0, 0))
    assert not pipe.waiting and mon.counts["prev_action_mismatch"] == 0
    _check_pairs(m, out, obs, [m.reset_action, acts[0], m.reset_action, m.reset_action, acts[3]])


def test_a_late_reset_of_a_seen_episode_changes_nothing_and_an_earlier_episode_resets(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    r = mon.on_observation(OBS, 0.0, (1, 0))
    assert mon.on_episode_event(EVENT_RESET, 1, 0) is False  # came after episode 1's first observation
    res = mon.on_action([0.5], 0.1, (1, 0))  # so s_(1,0)'s prediction is still pending: its residual comes
    np.testing.assert_allclose(res.residual, 0.5 - r.predicted_action, rtol=0, atol=0)
    assert mon.counts["episodes"] == 1
    # episode 2's RESET before its first observation, then the sim restarts at episode 1: that is a reset
    assert mon.on_episode_event(EVENT_RESET, 2, 0) is True
    assert mon.on_episode_event(EVENT_RESET, 1, 0) is True
    assert mon.on_episode_reset() is True  # no episode number: resets too, never raises
    assert mon.counts["episodes"] == 4
    # a reset drops the pending prediction: the next action is accepted without a residual
    mon.on_observation(OBS, 0.2, (3, 0))
    assert mon.on_episode_event(EVENT_RESET, 4, 0) is True
    res = mon.on_action([0.25], 0.3, (3, 0))
    assert isinstance(res, ActionResult) and res.residual is None and mon.counts["residuals"] == 1


def test_after_reset_a_tagged_stream_without_actions_is_held_up_only_at_its_start(model):
    now = [0.0]
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, clock=lambda: now[0], pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (0, 0), "s0")
    pipe.action([0.5], 0.0, (0, 0))
    mon.reset()  # forgets that tagged actions were seen: the stream is young again
    pipe.observation(OBS, 0.0, (0, 0), "t0")
    assert pipe.observation(OBS, 0.0, (0, 1), "t1") is None  # right after the last evaluated step: it waits
    now[0] = 0.5
    assert pipe.observation(OBS, 0.5, (0, 2), "t2") is None  # young: behind it, until its a_(0,0) or pair_timeout
    assert [c for c, _, _ in out] == ["s0", "t0"]
    now[0] = 1.0
    pipe.flush()
    assert [c for c, _, _ in out] == ["s0", "t0", "t1"] and pipe.waiting  # t2 waits for the next observation
    assert pipe.observation(OBS, 0.0, (0, 3), "t3") is None
    assert [c for c, _, _ in out] == ["s0", "t0", "t1", "t2"]


# --- awaits_previous_action and the action bookkeeping ----------------------------------------------------------------
def test_step_zero_and_an_observation_whose_action_is_in_never_wait(model):
    """Even after a late action of the previous episode arrived."""
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (1, 0), "s10")
    pipe.action([0.5], 0.0, (1, 0))
    assert pipe.observation(OBS, 0.0, (1, 1), "s11") is not None
    assert pipe.observation(OBS, 0.0, (2, 0), "s20") is not None  # step 0: a_{t-1} is the reset action
    pipe.action([0.75], 0.0, (2, 0))
    pipe.action([-0.5], 0.0, (1, 1))  # late: the action on s_(1,1) after episode 2 began
    r = pipe.observation(OBS, 0.0, (2, 1), "s21")  # a_(2,0) is in
    assert r is not None and not pipe.waiting and mon.counts["prev_action_mismatch"] == 0
    ra = model.reset_action[0]
    assert [(c, p[0]) for c, p, _ in out] == [("s10", ra), ("s11", 0.5), ("s20", ra), ("s21", 0.75)]


@pytest.mark.parametrize("ep", [0, 5])
def test_a_later_action_proves_the_lost_one_even_after_a_late_earlier_action(model_prev, ep):
    """a_3 overtakes s_2 and s_3, a_1 comes after it, a_2 is lost: s_3 does not wait; a_3 (latest by step) stands in."""
    m = model_prev
    rng = np.random.default_rng(13 + ep)
    obs, acts = rng.uniform(-1, 1, size=(4, 4)), rng.uniform(-1, 1, size=(4, 2))
    mon = StabilityMonitor(m, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(obs[0], 0.0, (ep, 0), 0)
    pipe.action(acts[0], 0.0, (ep, 0))
    assert pipe.observation(obs[1], 0.0, (ep, 1), 1) is not None
    pipe.action(acts[3], 0.0, (ep, 3))
    pipe.action(acts[1], 0.0, (ep, 1))
    assert pipe.observation(obs[2], 0.0, (ep, 2), 2) is not None  # with a_1, by its tag
    assert pipe.observation(obs[3], 0.0, (ep, 3), 3) is not None and not pipe.waiting
    assert mon.counts["prev_action_mismatch"] == 1
    _check_pairs(m, out, obs, [m.reset_action, acts[0], acts[1], acts[3]])


def test_a_resent_action_of_the_same_step_replaces_it_also_as_the_stand_in(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.on_observation(OBS, 0.0, (0, 0))
    mon.on_action([0.5], 0.0, (0, 0))
    mon.on_action([0.75], 0.0, (0, 0))  # the same step again, another value: the later one counts
    r1 = mon.on_observation(OBS, 0.1, (0, 1))  # by its tag
    r2 = mon.on_observation(OBS, 0.2, (0, 2))  # a_(0,1) never came: the latest action stands in
    assert r1.prev_action.tolist() == [0.75] and r2.prev_action.tolist() == [0.75]
    assert mon.counts["prev_action_mismatch"] == 1


def test_action_memory_forgets_only_the_oldest_and_a_forgotten_action_still_proves_its_step(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    vals = np.linspace(-1.9, 1.9, ACTION_MEMORY + 1)
    mon.on_observation(OBS, 0.0, (0, 0))
    for t, v in enumerate(vals):  # ACTION_MEMORY + 1 actions ahead of the observations
        assert isinstance(mon.on_action([v], 0.0, (0, t)), ActionResult)
    r1 = mon.on_observation(OBS, 0.1, (0, 1))  # a_(0,0) was forgotten: the latest action stands in, counted
    assert r1.prev_action.tolist() == [vals[-1]] and mon.counts["prev_action_mismatch"] == 1
    r2 = mon.on_observation(OBS, 0.2, (0, 2))  # a_(0,1) is still kept
    assert r2.prev_action.tolist() == [vals[1]] and mon.counts["prev_action_mismatch"] == 1
    # a_(0,300) came first, then ACTION_MEMORY late ones pushed it out: s_(0,301) must not wait for it
    mon = StabilityMonitor(model, kreiss_every=0)
    pipe = MonitorPipeline(mon, worker=False, clock=lambda: 0.0, pair_timeout=1.0)
    pipe.observation(OBS, 0.0, (0, 0))
    pipe.action([1.0], 0.0, (0, 300))
    for t in range(ACTION_MEMORY):
        pipe.action([0.1], 0.0, (0, t))
    r = pipe.observation(OBS, 0.1, (0, 301))
    assert r is not None and r.prev_action.tolist() == [1.0] and not pipe.waiting


def test_residuals_pair_tagged_with_untagged_and_each_clipped_action_counts(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    rep = mon.on_observation(OBS, 0.0, (0, 0))
    res = mon.on_action([0.5], 0.1)  # an untagged action pairs with the pending prediction whatever its tag
    np.testing.assert_allclose(res.residual, 0.5 - rep.predicted_action, rtol=0, atol=0)
    rep = mon.on_observation([0.2, 0.1, 0.3], 0.2)
    res = mon.on_action([0.25], 0.3, (0, 1))  # a tagged action pairs with an untagged prediction
    np.testing.assert_allclose(res.residual, 0.25 - rep.predicted_action, rtol=0, atol=0)
    assert mon.counts["residuals"] == 2
    assert mon.on_action([5.0], 0.4).clipped and mon.on_action([-5.0], 0.5).clipped
    assert mon.counts["actions_clipped"] == 2


def test_status_spells_a_missing_value_as_repr_of_nan_before_and_after_the_first_report(model):
    mon = StabilityMonitor(model, kreiss_every=0, action_diagnostics=False)
    before = dict(mon.status(0.0).values)
    mon.on_observation(OBS, 0.0)
    after = dict(mon.status(0.1).values)
    for k in ("action_spectral_radius", "manifold_gap"):
        assert before[k] == after[k] == repr(math.nan), k


def test_a_late_action_of_the_previous_episode_neither_stands_in_nor_holds_up_the_new_one(model_prev):
    """Episode 2 has begun when a_(1,1) arrives late. Found by the mutation triage: the old rule "another
    episode than the latest action's" took an episode change backwards for a later action too."""
    m = model_prev
    rng = np.random.default_rng(21)
    obs, acts = rng.uniform(-1, 1, size=(5, 4)), rng.uniform(-1, 1, size=(4, 2))
    # (1) a_(2,1) is lost and nothing later has come: s_(2,2) is evaluated with episode 2's latest action
    mon = StabilityMonitor(m, kreiss_every=0)
    mon.on_observation(obs[0], 0.0, (1, 0))
    mon.on_action(acts[0], 0.0, (1, 0))
    mon.on_observation(obs[1], 0.0, (1, 1))
    mon.on_observation(obs[2], 0.0, (2, 0))
    mon.on_action(acts[1], 0.0, (2, 0))
    mon.on_observation(obs[3], 0.0, (2, 1))
    mon.on_action(acts[2], 0.0, (1, 1))  # late, of the previous episode
    r = mon.on_observation(obs[4], 0.0, (2, 2))
    np.testing.assert_array_equal(r.prev_action, np.clip(acts[1], m.action_low, m.action_high))
    assert r.spectral_radius == pytest.approx(_ref_rho(m, obs[4], r.prev_action), abs=1e-10)
    # (2) a_(2,2) has already proved a_(2,1) lost when the late a_(1,1) comes: s_(2,2) still does not wait
    mon = StabilityMonitor(m, kreiss_every=0)
    out = []
    pipe = _pipe(mon, out, pair_timeout=1.0)
    pipe.observation(obs[0], 0.0, (1, 0), "s10")
    pipe.action(acts[0], 0.0, (1, 0))
    pipe.observation(obs[2], 0.0, (2, 0), "s20")
    pipe.action(acts[1], 0.0, (2, 0))
    pipe.action(acts[3], 0.0, (2, 2))  # overtakes s_(2,1) and s_(2,2); a_(2,1) was lost on the way
    pipe.action(acts[2], 0.0, (1, 1))  # late, of the previous episode
    pipe.observation(obs[3], 0.0, (2, 1), "s21")  # with a_(2,0), by its tag
    assert pipe.observation(obs[4], 0.0, (2, 2), "s22") is not None and not pipe.waiting
    _check_pairs(m, out, [obs[0], obs[2], obs[3], obs[4]], [m.reset_action, m.reset_action, acts[1], acts[3]])


def test_an_observation_whose_action_is_kept_never_waits_even_when_the_latest_mark_was_cleared(model):
    """a_(2,0) and a_(3,0) come before s_(2,0); s_(2,0) starts episode 2, keeping its actions but clearing the
    latest-action mark (it was episode 3's). s_(2,1) must not wait: its a_(2,0) is there."""
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.on_observation(OBS, 0.0, (1, 0))
    mon.on_action([0.5], 0.0, (1, 0))
    mon.on_action([0.25], 0.0, (2, 0))
    mon.on_action([-0.25], 0.0, (3, 0))
    mon.on_observation(OBS, 0.1, (2, 0))
    assert not mon.awaits_previous_action((2, 1))
    assert mon.awaits_previous_action((2, 2))  # a_(2,1) has not come and nothing later of episode 2 has
    assert mon.on_observation(OBS, 0.2, (2, 1)).prev_action.tolist() == [0.25]


@pytest.mark.parametrize("event", [True, False])
def test_step_zero_is_evaluated_with_the_reset_action_even_after_a_late_action_of_the_last_episode(model_prev, event):
    """RESET of episode 1 (or none), then a_(0,1) late, then s_(1,0): a_{-1} of a tagged step 0 is the reset action.

    Found by the own-system tutorial's live check: the late a_(0,1) became the stand-in a_{t-1} (no tag had
    been set since the reset), s_(1,0) was evaluated with it, and the residual channel read 0.3 on a nominal
    step 1 (the combined score about 2000)."""
    m = model_prev
    rng = np.random.default_rng(31)
    obs, acts = rng.uniform(-1, 1, size=(4, 4)), rng.uniform(-1, 1, size=(3, 2))
    mon = StabilityMonitor(m, kreiss_every=0)
    mon.on_observation(obs[0], 0.0, (0, 0))
    mon.on_action(acts[0], 0.0, (0, 0))
    mon.on_observation(obs[1], 0.1, (0, 1))
    if event:
        assert mon.on_episode_event(EVENT_RESET, 1, 0) is True
    mon.on_action(acts[1], 0.1, (0, 1))  # late: episode 0's last action, after episode 1 was opened (or not)
    r10 = mon.on_observation(obs[2], 0.2, (1, 0))
    mon.on_action(acts[2], 0.2, (1, 0))
    r11 = mon.on_observation(obs[3], 0.3, (1, 1))
    out = [(t, r.prev_action, r.spectral_radius) for t, r in (("10", r10), ("11", r11))]
    _check_pairs(m, out, obs[2:], [m.reset_action, acts[2]])
    assert mon.counts["prev_action_mismatch"] == 0
