# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The fleet (salsa_ros.runtime.fleet): N robots of one model, one kernel pass per batch, each robot's reports
equal to a single monitor's on the same messages.

The reference for each robot is its own StabilityMonitor + MonitorPipeline fed that robot's messages in the
same order, evaluated at once (the single-robot node's path). The robots get different observations (the
recorded Pendulum run, offset per robot), so a report handed to the wrong robot differs.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime.fleet import Fleet, KreissShare
from salsa_ros.runtime.monitor_core import OVERFLOW, Rejection, StabilityMonitor
from salsa_ros.runtime.pipeline import MonitorPipeline
from salsa_ros.runtime.risk import RiskConfig

REPO = Path(__file__).resolve().parents[1]
RUN = np.load(REPO / "tests" / "fixtures" / "pre_lean_run.npz")
SHIPPED = REPO / "salsa_ros" / "models" / "pendulum_h3.npz"
FIELDS = ("spectral_radius", "spectral_radius_a", "max_imag", "risk_score", "action_spectral_radius",
          "manifold_gap", "action_residual_norm", "chatter", "kreiss")


@pytest.fixture(scope="module")
def model():
    return load_model(SHIPPED)


def _monitor(model, detector="salsa", kreiss_every=20):
    return StabilityMonitor(model, RiskConfig(0.7148, 0.7148, 2, 5), kreiss_every=kreiss_every, detector=detector,
                            action_diagnostics=True, chatter_window=10)


def _messages(n_robots, steps, seed):
    """Per round t: every robot's observation, then every robot's action, each group in a random order.

    Robot 1 sends its action before its observation every 5th step (the early-action path); robot 2 loses
    every 7th observation (its tag shows the gap); after any message the batch may be run (p = 0.3).
    """
    rng = np.random.default_rng(seed)
    out = []
    for t in range(steps):
        obs = [("obs", i, t) for i in rng.permutation(n_robots) if not (i == 2 and t % 7 == 3)]
        act = [("act", i, t) for i in rng.permutation(n_robots)]
        if t % 5 == 2 and n_robots > 1:
            obs = [m for m in obs if m[1] != 1]
            act = [("act", 1, t), ("obs", 1, t)] + [m for m in act if m[1] != 1]
        for m in obs + act:
            out.append(m)
            if rng.random() < 0.3:
                out.append(("run",))
    return out


def _obs(i, t):
    return RUN["obs"][t] + 0.02 * i * np.array([1.0, -1.0, 3.0])


def _tag(t):
    return tuple(int(x) for x in RUN["tags"][t])


def _feed(msgs, observe, act, run):
    for m in msgs:
        if m[0] == "run":
            run()
        elif m[0] == "obs":
            observe(m[1], _obs(m[1], m[2]), 0.05 * m[2], _tag(m[2]))
        else:
            act(m[1], RUN["act"][m[2]], 0.05 * m[2], _tag(m[2]))
    run()


def _reference(model, msgs, n_robots, **kw):
    got = {i: [] for i in range(n_robots)}
    pipes = {i: MonitorPipeline(_monitor(model, **kw), on_report=lambda r, ctx, i=i: got[i].append(r), worker=False,
                                clock=lambda: 0.0, pair_timeout=1e9) for i in range(n_robots)}
    _feed(msgs, lambda i, o, s, tag: pipes[i].observation(o, s, tag), lambda i, a, s, tag: pipes[i].action(a, s, tag),
          lambda: None)
    return got, {i: p.monitor for i, p in pipes.items()}


def _same(a, b):
    keys = ("seq", "tag", "paired", "regime", "at_risk", "risk_level")
    assert [getattr(a, k) for k in keys] == [getattr(b, k) for k in keys]
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-10, abs=1e-12), (f, a.seq, x, y)
    np.testing.assert_allclose(a.predicted_action, b.predicted_action, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(a.prev_action, b.prev_action)


def test_each_robots_reports_equal_a_single_monitors_on_the_same_messages(model):
    n, steps = 5, 300
    msgs = _messages(n, steps, seed=3)
    ref, ref_mons = _reference(model, msgs, n)
    got = {i: [] for i in range(n)}
    fleet = Fleet({i: _monitor(model) for i in range(n)}, on_report=lambda i, r, ctx: got[i].append(r), worker=False,
                  clock=lambda: 0.0, pair_timeout=1e9, min_batch=2)
    _feed(msgs, fleet.observation, fleet.action, fleet.run)
    fleet.close()
    for i in range(n):
        assert len(got[i]) == len(ref[i]) >= steps - steps // 7 - 1, i
        for a, b in zip(got[i], ref[i]):
            _same(a, b)
        c, rc = fleet.monitor(i).counts, ref_mons[i].counts
        assert c == rc, i  # every counter: received, accepted, missed, mismatches, residuals, risk raised, ...
    assert ref[1][0].spectral_radius != pytest.approx(ref[0][0].spectral_radius, abs=1e-6)  # robots differ
    assert fleet.monitor(2).counts["observations_missed"] >= steps // 7 - 1
    assert len({round(r.risk_score, 6) for r in ref[0]}) > 50  # the scores compared above do vary
    # batched: every evaluation went through a shared pass (none waited for an action here), fewer passes than
    # evaluations, and some pass had every robot in it
    b = fleet.batch
    assert b.rows + b.single_rows == sum(len(g) for g in got.values()) and b.single_rows > 0  # 1-row groups
    assert b.passes < b.rows / 2 and b.largest == n


def test_a_waiting_observation_is_paired_as_a_single_monitor_pairs_it(model):
    """s_t before a_{t-1} (tagged): it waits for the action, then is evaluated with it, in the fleet as alone."""
    got, ref = {0: [], 1: []}, []
    fleet = Fleet({0: _monitor(model), 1: _monitor(model)}, on_report=lambda i, r, ctx: got[i].append(r),
                  worker=False, clock=lambda: 0.0, pair_timeout=1e9, min_batch=1)
    single = MonitorPipeline(_monitor(model), on_report=lambda r, ctx: ref.append(r), worker=False,
                             clock=lambda: 0.0, pair_timeout=1e9)
    for target, obs_of, act_of in ((fleet, lambda t, o: fleet.observation(0, o, t, _tag(t)),
                                    lambda t, a: fleet.action(0, a, t, _tag(t))),
                                   (single, lambda t, o: single.observation(o, t, _tag(t)),
                                    lambda t, a: single.action(a, t, _tag(t)))):
        obs_of(0, _obs(0, 0))
        act_of(0, RUN["act"][0])
        obs_of(1, _obs(0, 1))
        act_of(1, RUN["act"][1])
        assert obs_of(3, _obs(0, 3)) is None  # a_2 not in: s_3 waits
        assert target.waiting
        obs_of(2, _obs(0, 2))                  # s_2 comes late (out of order), evaluated, then a_2 releases s_3
        act_of(2, RUN["act"][2])
        if target is fleet:
            fleet.observation(1, _obs(1, 0), 0.0, _tag(0))
            fleet.run()
    fleet.close()
    assert [r.tag for r in got[0]] == [r.tag for r in ref] and len(ref) == 4
    for a, b in zip(got[0], ref):
        _same(a, b)
    assert len(got[1]) == 1


def test_at_a_streams_start_two_observations_before_the_first_action_are_each_paired_with_their_own(model):
    """Robot 0's arrival s0 s1 s2 a0 a1 (a_0 overtaken on a loaded machine; the multi monitor's one CI mismatch,
    r1 step 1): every report equals the in-order replay s0 a0 s1 a1 s2, no stand-in counted. Robot 1 is in order
    meanwhile, its observations sharing the passes. (Before: s2 released s1, evaluated with the reset action.)"""
    ref_mon = _monitor(model)
    ref = []
    for t in range(3):
        ref.append(ref_mon.on_observation(_obs(0, t), 0.05 * t, _tag(t)))
        if t < 2:
            ref_mon.on_action(RUN["act"][t], 0.05 * t, _tag(t))
    got = {0: [], 1: []}
    fleet = Fleet({0: _monitor(model), 1: _monitor(model)}, on_report=lambda i, r, ctx: got[i].append(r),
                  worker=False, clock=lambda: 0.0, pair_timeout=1e9, min_batch=1)
    for t in range(3):
        fleet.observation(0, _obs(0, t), 0.05 * t, _tag(t))
        fleet.observation(1, _obs(1, t), 0.05 * t, _tag(t))
        fleet.run()
        fleet.action(1, RUN["act"][t], 0.05 * t, _tag(t))
    assert len(got[0]) == 1 and fleet.waiting  # s1 waits for a_0, s2 behind it
    for t in range(2):
        fleet.action(0, RUN["act"][t], 0.05 * t, _tag(t))
    fleet.close()
    assert [r.tag for r in got[0]] == [_tag(t) for t in range(3)]
    for a, b in zip(got[0], ref):
        _same(a, b)
    assert fleet.monitor(0).counts["prev_action_mismatch"] == 0 and len(got[1]) == 3
    alone = _monitor(model)  # s1 with the reset action standing in for a_0: its score differs, so it would show
    alone.on_observation(_obs(0, 0), 0.0, _tag(0))
    assert ref[1].risk_score != pytest.approx(alone.on_observation(_obs(0, 1), 0.05, _tag(1)).risk_score, abs=1e-3)


def test_an_overflowing_row_is_that_robots_rejection_and_the_others_are_evaluated(model):
    got = {i: [] for i in range(3)}
    fleet = Fleet({i: _monitor(model, detector="rho_persistence") for i in range(3)},
                  on_report=lambda i, r, ctx: got[i].append(r), worker=False, min_batch=2)
    for i in range(3):
        r = fleet.observation(i, [1e308, 1e308, 1e308] if i == 1 else _obs(i, 0), 0.0)
        assert r is None  # begun, waiting for the batch (finite input: the overflow shows in the pass)
    fleet.run()
    rejected = fleet.monitor(1).rejections["observation"][OVERFLOW]
    assert rejected == 1 and got[1] == []
    single = _monitor(model, detector="rho_persistence")
    for i in (0, 2):
        assert len(got[i]) == 1
        _same(got[i][0], single.on_observation(_obs(i, 0), 0.0))
        single.reset()
    assert isinstance(fleet.observation(0, [math.nan, 0.0, 0.0], 0.1), Rejection)  # bad input: at once


def test_kreiss_constants_from_one_shared_executor_reach_their_own_robot(model):
    n, steps = 3, 60
    msgs = _messages(n, steps, seed=5)
    ref, _ = _reference(model, msgs, n, detector="rho_persistence", kreiss_every=7)
    got = {i: [] for i in range(n)}
    fleet = Fleet({i: _monitor(model, detector="rho_persistence", kreiss_every=7) for i in range(n)},
                  on_report=lambda i, r, ctx: got[i].append(r), kreiss_executor="thread", max_in_flight=1000,
                  pair_timeout=1e9, min_batch=2)
    assert isinstance(fleet.kreiss, KreissShare)
    _feed(msgs, fleet.observation, fleet.action, fleet.run)
    fleet.close(wait=20.0)
    done = 0
    for i in range(n):
        assert [r.seq for r in got[i]] == [r.seq for r in ref[i]]  # in evaluation order, none lost
        for a, b in zip(got[i], ref[i]):
            assert math.isnan(a.kreiss) == math.isnan(b.kreiss), (i, a.seq)
            if not math.isnan(b.kreiss):
                assert a.kreiss == pytest.approx(b.kreiss, rel=1e-9)
                done += 1
        assert fleet.monitor(i).counts["kreiss_computed"] == sum(1 for r in ref[i] if not math.isnan(r.kreiss))
    assert done >= n * (steps // 7 - 1)


def test_below_min_batch_a_compiled_kernel_steps_the_rows_one_by_one_with_the_same_values(model):
    if model.fast.backend != "c":
        pytest.skip("the compiled step is not built here: every group of two or more rows shares the pass")
    msgs = _messages(4, 40, seed=9)
    out = {}
    for mb in (1, 5):
        got = {i: [] for i in range(4)}
        fleet = Fleet({i: _monitor(model) for i in range(4)}, on_report=lambda i, r, ctx: got[i].append(r),
                      worker=False, clock=lambda: 0.0, pair_timeout=1e9, min_batch=mb)
        _feed(msgs, fleet.observation, fleet.action, fleet.run)
        fleet.close()
        out[mb] = (got, fleet.batch)
    assert out[5][1].passes == 0 and out[5][1].single_rows == sum(len(g) for g in out[5][0].values())
    assert out[1][1].single_rows == 0 and out[1][1].largest == 4
    for i in range(4):
        for a, b in zip(out[1][0][i], out[5][0][i], strict=True):
            _same(a, b)
    with pytest.raises(ValueError, match="min_batch"):
        Fleet({0: _monitor(model)}, min_batch=0)


def test_a_fleet_runs_one_model_and_at_least_one_robot(model, tmp_path):
    with pytest.raises(ValueError, match="at least one robot"):
        Fleet({})
    other = load_model(REPO / "salsa_ros" / "models" / "cartpole_h3.npz")
    with pytest.raises(ValueError, match="same loaded model"):
        Fleet({"a": _monitor(model, "rho_persistence"), "b": StabilityMonitor(other, kreiss_every=0)})
