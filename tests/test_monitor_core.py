# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
import math
import time

import numpy as np
import pytest

from conftest import STABLE_M
from salsa_ros import load_model
from salsa_ros.runtime.monitor_core import (ERROR, OK, STALE, WARN, Rejection, Report, StabilityMonitor, make_detector,
                                            make_tag, parse_tag)
from salsa_ros.runtime.risk import RiskConfig, RiskFlag
from salsa_ros.runtime.stability import action_jacobian, local_stability, manifold_gap


def _obs(rng, n):
    return rng.uniform(-2, 2, size=n)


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


@pytest.mark.parametrize("which", ["model", "model_prev"])
def test_report_matches_reference_functions(which, request):
    m = request.getfixturevalue(which)
    rng = np.random.default_rng(0)
    mon = StabilityMonitor(m, kreiss_every=0)
    prev = m.reset_action.copy()
    for _ in range(20):
        o = _obs(rng, m.obs_dim)
        r = mon.on_observation(o, 0.0)
        assert isinstance(r, Report)
        A = _ref_A(m, o, prev)
        lam = np.linalg.eigvals(np.eye(m.latent_dim) + A)
        assert r.spectral_radius == pytest.approx(np.abs(lam).max(), abs=1e-12)
        assert r.spectral_radius_a == pytest.approx(np.abs(np.linalg.eigvals(A)).max(), abs=1e-12)
        assert r.max_imag == pytest.approx(np.abs(lam.imag).max(), abs=1e-12)
        ref = local_stability(m.fast.dynamics(o, prev))
        assert r.spectral_radius == pytest.approx(float(ref.spectral_radius), abs=1e-12)
        assert r.spectral_radius_a == pytest.approx(float(ref.spectral_radius_A), abs=1e-12)
        assert r.max_imag == pytest.approx(float(ref.max_imag), abs=1e-12)
        assert r.regime == ref.regime
        np.testing.assert_allclose(np.abs(r.eigenvalues), np.abs(ref.eigenvalues), atol=1e-12)
        assert np.all(np.diff(np.abs(r.eigenvalues)) <= 1e-12)
        np.testing.assert_allclose(r.predicted_action, m.fast.step(o, prev).action, atol=1e-12)
        np.testing.assert_allclose(r.predicted_action, m.act(o, prev), atol=1e-5)  # torch float32
        assert r.action_spectral_radius == pytest.approx(float(action_jacobian(m, o, prev).spectral_radius), abs=1e-4)
        assert r.manifold_gap == pytest.approx(float(manifold_gap(m, o, prev)), abs=1e-5)
        np.testing.assert_array_equal(r.prev_action, prev)
        a = rng.uniform(m.action_low, m.action_high)
        res = mon.on_action(a)
        np.testing.assert_allclose(res.residual, a - r.predicted_action)
        prev = a


def test_complete_false_leaves_only_the_kreiss_constant_pending(stable_model):
    from salsa_ros.runtime.stability import kreiss_constant
    mon = StabilityMonitor(stable_model, kreiss_every=1)
    r = mon.on_observation([0.1, 0.2, 0.3], 0.0, complete=False)
    assert r.kreiss_pending and math.isnan(r.kreiss)
    assert r.predicted_action.size == 1 and not math.isnan(r.manifold_gap)  # one kernel pass filled the rest
    np.testing.assert_allclose(mon.kreiss_matrix(r), STABLE_M, atol=1e-6)  # I + A_t is what the worker gets
    mon.compute_kreiss(r)
    A = _ref_A(stable_model, [0.1, 0.2, 0.3], stable_model.reset_action)
    # of I + A_t, not of A_t (to rounding: the compiled step's A_t may differ from numpy's in the last bits)
    assert not r.kreiss_pending and r.kreiss == pytest.approx(kreiss_constant(np.eye(3) + A), rel=1e-12, abs=0)
    assert 1.0 < r.kreiss < np.inf and r.kreiss != kreiss_constant(A) and mon.kreiss_last == r.kreiss


@pytest.mark.parametrize("obs,kind", [([], "empty"), ([1.0, 2.0], "wrong_length"), ([1, 2, 3, 4], "wrong_length"),
                                      ([np.nan, 0, 0], "nan"), ([0, np.inf, 0], "inf"), ([0, -np.inf, np.nan], "nan"),
                                      (["a", "b", "c"], "not_numeric"), (None, "not_numeric")])
def test_bad_observations_are_typed_rejections(model, obs, kind):
    mon = StabilityMonitor(model)
    r = mon.on_observation(obs, 0.0)
    assert isinstance(r, Rejection) and r.kind == kind and r.source == "observation" and r.is_bad
    assert mon.bad_input_count == 1 and mon.rejections["observation"][kind] == 1
    assert mon.last_report is None
    assert isinstance(mon.on_observation([0.0, 0.0, 0.0], 1.0), Report)  # still works


def test_huge_finite_values_never_raise(model):
    mon = StabilityMonitor(model)
    r = mon.on_observation([1e308, -1e308, 1e308], 0.0)
    assert isinstance(r, Report) or r.kind == "overflow"
    assert isinstance(mon.on_observation([1e6, 1e6, 0.0], 0.0), Report)


def test_actions(model):
    mon = StabilityMonitor(model)
    r = mon.on_action([0.5])
    assert isinstance(r, Rejection) and r.kind == "action_before_observation"
    for a, kind in (([], "empty"), ([1.0, 2.0], "wrong_length"), ([np.nan], "nan"), ([np.inf], "inf")):
        assert mon.on_action(a).kind == kind
    assert mon.bad_input_count == 5
    rep = mon.on_observation([0.0, 0.1, 0.2], 0.0)
    res = mon.on_action([5.0])  # outside the box: clipped before use as a_{t-1}
    assert res.clipped and res.residual_norm == pytest.approx(abs(5.0 - rep.predicted_action[0]))
    assert mon.on_action([0.3]).residual is None  # no pending prediction for a second action
    nxt = mon.on_observation([0.0, 0.1, 0.2], 0.1)
    np.testing.assert_array_equal(nxt.prev_action, [0.3])
    np.testing.assert_allclose(nxt.action_residual, [5.0 - rep.predicted_action[0]])
    mon.on_episode_reset()
    np.testing.assert_array_equal(mon.on_observation([0, 0, 0], 0.2).prev_action, model.reset_action)


def test_step_tags(model):
    assert parse_tag(make_tag(3, 17)) == (3, 17)
    assert parse_tag("eig_imag") is None and parse_tag("salsa:x:1") is None and parse_tag(None) is None
    mon = StabilityMonitor(model)
    r0 = mon.on_observation([0, 0, 0], 0.0, tag=(0, 0))
    dup = mon.on_observation([0, 0, 0], 0.1, tag=(0, 0))
    assert dup.kind == "duplicate" and not dup.is_bad and mon.bad_input_count == 0
    assert mon.counts["duplicates"] == 1 and mon.last_obs_time == 0.1
    mon.on_action([1.0], tag=(0, 0))
    assert mon.on_observation([0, 0, 1], 0.2, tag=(0, 1)).prev_action[0] == 1.0
    assert mon.counts["prev_action_mismatch"] == 0
    mon.on_observation([0, 0, 1], 0.3, tag=(0, 2))  # the action of step 1 not seen yet
    assert mon.counts["prev_action_mismatch"] == 1
    mon.on_action([1.5], tag=(0, 2))
    r = mon.on_observation([0, 0, 1], 0.4, tag=(1, 0))  # new episode: a_{t-1} reset from the tag alone
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    assert not mon.on_episode_reset(1)  # the late RESET event for it is ignored
    mon.on_action([1.5], tag=(1, 0))
    assert mon.on_observation([0, 0, 1], 0.5, tag=(1, 1)).prev_action[0] == 1.5
    assert r0.tag == (0, 0)


def test_risk_follows_riskflag_on_rho(model):
    rng = np.random.default_rng(1)
    obs = rng.uniform(-3, 3, size=(300, 3))
    rho = local_stability(model.dynamics(obs)).spectral_radius
    cfg = RiskConfig(float(np.quantile(rho, 0.6)), float(np.quantile(rho, 0.4)), 2, 3)
    mon = StabilityMonitor(model, RiskConfig(**vars(cfg)), kreiss_every=0, action_diagnostics=False)
    flags = [mon.on_observation(o, 0.0).at_risk for o in obs]
    assert flags == RiskFlag(RiskConfig(**vars(cfg))).run(rho)
    assert any(flags) and not all(flags)


def test_reconfigure_validates_before_changing(model):
    mon = StabilityMonitor(model)
    before = mon.risk_config
    with pytest.raises(ValueError, match="clear_threshold"):
        mon.reconfigure(risk_config=RiskConfig(1.0, 2.0, 1, 1))
    with pytest.raises(ValueError, match="unknown detector"):
        mon.reconfigure(detector="nope", kreiss_every=3)
    with pytest.raises(ValueError, match="kreiss_every"):
        mon.reconfigure(kreiss_every=-1)
    assert mon.risk_config is before and mon.kreiss_every == 50
    mon.reconfigure(risk_config=RiskConfig(2.0, 1.5, 1, 1), kreiss_every=0, stale_timeout=5.0)
    assert mon.detector.config.raise_threshold == 2.0 and mon.kreiss_every == 0 and mon.stale_timeout == 5.0
    with pytest.raises(ValueError):
        make_detector("nope", RiskConfig())


def test_kreiss_schedule_and_absence(model, monkeypatch):
    mon = StabilityMonitor(model, kreiss_every=3)
    ks = [mon.on_observation([0.1 * i, 0, 0], 0.0).kreiss for i in range(7)]
    computed = [not math.isnan(k) for k in ks]
    assert computed == [True, False, False, True, False, False, True]


def test_status_levels(model):
    rng = np.random.default_rng(2)
    obs = rng.uniform(-3, 3, size=(200, 3))
    rho = local_stability(model.dynamics(obs)).spectral_radius
    hi, lo = obs[np.argmax(rho)], obs[np.argmin(rho)]
    thr = float((rho.max() + rho.min()) / 2)
    mon = StabilityMonitor(model, RiskConfig(thr, thr, 2, 1), stale_timeout=1.0)
    assert mon.status(0.0).level == STALE
    mon.on_observation(lo, 10.0)
    h = mon.status(10.5)
    assert h.level == OK and dict(h.values)["observations_accepted"] == "1"
    mon.on_observation(hi, 10.6)
    assert mon.status(10.7).level == WARN  # counting towards raising
    mon.on_observation(hi, 10.8)
    assert mon.status(10.9).level == ERROR
    mon.on_observation(lo, 11.0)
    mon.on_observation([np.nan, 0, 0], 11.0)
    h = mon.status(11.1)
    assert h.level == WARN and "bad input" in h.message and dict(h.values)["rejected_observation_nan"] == "1"
    assert mon.status(11.2).level == OK  # only new rejections warn
    h = mon.status(12.5)
    assert h.level == STALE and "no observation" in h.message


# --- the pipeline: one pass per observation, Kreiss constants from the worker, in order -----------------------------
def _wait(pred, timeout: float) -> bool:
    import time as _time
    end = _time.monotonic() + timeout
    while not pred() and _time.monotonic() < end:
        _time.sleep(0.01)
    return bool(pred())


def _pipeline_run(model, n, kreiss_every, **kw):
    from salsa_ros.runtime.pipeline import MonitorPipeline
    mon = StabilityMonitor(model, kreiss_every=kreiss_every)
    fast, done = [], []
    pipe = MonitorPipeline(mon, on_fast=lambda r: fast.append(r.seq), on_report=lambda r, ctx: done.append((r, ctx)),
                           **kw)
    rng = np.random.default_rng(4)
    obs = rng.uniform(-2, 2, size=(n, 3))
    return mon, pipe, obs, fast, done


@pytest.mark.parametrize("executor", ["process", "thread"])
def test_pipeline_hands_out_every_report_in_order_with_the_workers_kreiss(stable_model, executor):
    from salsa_ros.runtime.stability import kreiss_constant
    model = stable_model  # finite Kreiss constants: K(I + A) is told from K(A) and K(I - A)
    want = kreiss_constant(STABLE_M)
    assert 1.0 < want < np.inf and kreiss_constant(2 * np.eye(3) - STABLE_M) == np.inf
    mon, pipe, obs, fast, done = _pipeline_run(model, 40, 5, max_in_flight=100, kreiss_executor=executor)
    # a process still starting gets no jobs (tests/test_kreiss_startup.py): this case is the running worker's
    assert _wait(lambda: pipe.worker.ready, 60)
    # the caller never computes a Kreiss constant itself
    mon._kreiss = lambda A: (_ for _ in ()).throw(AssertionError("Kreiss computed in the caller"))
    prev = model.reset_action
    for i, o in enumerate(obs):
        r = pipe.observation(o, float(i), None, context=i)
        assert fast[-1] == r.seq == i + 1  # fast outputs at once, before the report
        pipe.action(prev, float(i))
    assert pipe.flush(wait=10.0) == 0
    pipe.close()
    assert [ctx for _, ctx in done] == list(range(40))
    assert [r.seq for r, _ in done] == list(range(1, 41))
    for r, i in done:
        if i % 5 == 0:
            assert r.kreiss == kreiss_constant(np.eye(3) + r.A) and r.kreiss == pytest.approx(want, rel=1e-6), i
        else:
            assert math.isnan(r.kreiss), i
    assert mon.counts["kreiss_computed"] == 8 and mon.counts["kreiss_skipped"] == 0


@pytest.mark.parametrize("executor", ["process", "thread"])
def test_pipeline_without_a_worker_skips_instead_of_blocking(model, executor):
    mon, pipe, obs, fast, done = _pipeline_run(model, 12, 2, kreiss_executor=executor)
    mon._kreiss = lambda A: (_ for _ in ()).throw(AssertionError("Kreiss computed in the caller"))
    pipe.worker.close()  # the worker is gone (as if it had died)
    for i, o in enumerate(obs):
        pipe.observation(o, float(i), None, context=i)
    assert pipe.flush() == 0
    assert [ctx for _, ctx in done] == list(range(12))
    assert all(math.isnan(r.kreiss) for r, _ in done)
    assert mon.counts["kreiss_skipped"] == 6


def test_pipeline_refuses_an_unknown_kreiss_executor(model):
    from salsa_ros.runtime.pipeline import MonitorPipeline
    with pytest.raises(ValueError, match="kreiss_executor must be one of"):
        MonitorPipeline(StabilityMonitor(model, kreiss_every=1), kreiss_executor="gpu")


def test_pipeline_offline_computes_in_place(model):
    from salsa_ros.runtime.stability import kreiss_constant
    mon, pipe, obs, fast, done = _pipeline_run(model, 6, 3, worker=False)
    for i, o in enumerate(obs):
        pipe.observation(o, float(i), None, context=i)
    assert [ctx for _, ctx in done] == list(range(6))  # nothing held
    assert done[3][0].kreiss == kreiss_constant(np.eye(3) + done[3][0].A)


# --- episode events: validated, counted, never fatal -------------------------------------------------------------
def test_episode_events_are_validated_and_restarts_recognised(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.on_observation([0.1, 0.2, 0.3], 0.0, (0, 0))
    mon.on_action([1.5], 0.0, (0, 0))
    r = mon.on_episode_event(7, 1, 0)  # unknown event value
    assert isinstance(r, Rejection) and r.kind == "bad_event" and mon.rejections["episode"]["bad_event"] == 1
    r = mon.on_episode_event(0, 2 ** 64 - 1, 0)  # a corrupt episode number is refused, not stored
    assert isinstance(r, Rejection) and mon.bad_input_count == 2
    assert mon.on_episode_event(0, 1, 0) is True  # the next genuine reset still works
    np.testing.assert_array_equal(mon._prev, model.reset_action)
    # a sim restarted in episode 1: step 0 again after step 5 evaluates with the reset action
    for t in range(6):
        mon.on_observation([0.1 * t, 0.2, 0.3], 0.0, (1, t))
        mon.on_action([1.5], 0.0, (1, t))
    r = mon.on_observation([0.0, 0.2, 0.3], 0.0, (1, 0))
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    # a lower episode number (restarted sim) also resets
    mon.on_action([1.5], 0.0, (1, 0))
    assert mon.on_episode_event(0, 0, 0) is True
    np.testing.assert_array_equal(mon._prev, model.reset_action)


def test_stale_does_not_hide_rejected_input(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    for _ in range(160):
        mon.on_observation([1.0, 2.0], 0.0)  # wrong length, never accepted
    h = mon.status(1.0)
    assert h.level == STALE and "160 input message(s) rejected" in h.message and "expected 3" in h.message


def test_pipeline_pairs_each_observation_with_its_previous_action_whatever_the_arrival_order(model):
    """s_(0,1) arrives before a_(0,0): it waits for it, and is evaluated with a_(0,0), not the reset action."""
    from salsa_ros.runtime.pipeline import MonitorPipeline
    now = [0.0]
    mon = StabilityMonitor(model, kreiss_every=0)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((ctx, r.prev_action.copy())), worker=False,
                           clock=lambda: now[0], pair_timeout=0.05)
    assert pipe.observation([0.1, 0.2, 0.3], 0.0, (0, 0), "s0") is not None
    assert pipe.observation([0.2, 0.2, 0.3], 0.0, (0, 1), "s1") is None and pipe.waiting  # a_0 not there yet
    pipe.action([1.25], 0.0, (0, 0))
    assert [c for c, _ in out] == ["s0", "s1"] and out[1][1][0] == 1.25
    # the action of step 1 never comes: the timeout evaluates s2 with the latest action (a_0), counted
    assert pipe.observation([0.3, 0.2, 0.3], 0.0, (0, 2), "s2") is None
    now[0] = 0.01
    pipe.flush()
    assert pipe.waiting
    now[0] = 0.06
    pipe.flush()
    assert not pipe.waiting and out[-1][0] == "s2" and out[-1][1][0] == 1.25
    assert mon.counts["prev_action_mismatch"] == 1
    # untagged streams are paired in arrival order, nothing waits
    assert pipe.observation([0.1, 0.1, 0.1], 0.0, None, "u") is not None


def test_late_stale_action_does_not_replace_the_action_of_the_step_before(model):
    """a_1 = 1 arrives, then a late a_0 = -1: s_2 is evaluated with a_1 (by its tag), not with the last arrival."""
    mon = StabilityMonitor(model, kreiss_every=0)
    for t in range(2):
        mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, t))
    mon.on_action([1.0], tag=(0, 1))
    mon.on_action([-1.0], tag=(0, 0))
    r = mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, 2))
    assert r.prev_action.tolist() == [1.0] and mon.counts["prev_action_mismatch"] == 1  # s_1 had no a_0 then
    mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, 3))  # a_2 never came: the latest by step (a_1) stands in
    assert mon.last_report.prev_action.tolist() == [1.0] and mon.counts["prev_action_mismatch"] == 2


def test_action_that_overtakes_its_observation_is_kept_for_the_next_step_and_its_residual(model):
    """a_0 and a_1 both arrive before s_1: s_1 goes with a_0, s_2 with a_1, and a_1's residual is taken at s_1."""
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, 0))
    mon.on_action([0.5], tag=(0, 0))
    mon.on_action([-0.75], tag=(0, 1))
    r1 = mon.on_observation([0.2, 0.2, 0.3], 0.0, tag=(0, 1))
    assert r1.prev_action.tolist() == [0.5] and mon.counts["prev_action_mismatch"] == 0
    assert mon.counts["residuals"] == 2 and mon.last_residual_norm == pytest.approx(
        abs(-0.75 - r1.predicted_action[0]), abs=1e-15)
    r2 = mon.on_observation([0.3, 0.2, 0.3], 0.0, tag=(0, 2))
    assert r2.prev_action.tolist() == [-0.75] and mon.counts["prev_action_mismatch"] == 0
    np.testing.assert_allclose(r2.action_residual, [-0.75 - r1.predicted_action[0]], rtol=0, atol=0)
    # a restarted sim reuses step tags: what was kept of the earlier run is not used
    mon.on_action([1.5], tag=(0, 2))
    mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, 0))
    r = mon.on_observation([0.1, 0.2, 0.3], 0.0, tag=(0, 1))
    assert mon.counts["prev_action_mismatch"] == 1 and r.prev_action.tolist() == list(model.reset_action)


def test_pipeline_queues_observations_behind_the_one_that_waits(model):
    """Arrival order s0 a0 s1 s2 s3 a1 a2 EVENT(reset 1) s(1,0) a3 (lost: none); each s_t with a_{t-1}."""
    from salsa_ros.runtime.pipeline import MonitorPipeline
    mon = StabilityMonitor(model, kreiss_every=0)
    out, events = [], []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((ctx, r.prev_action[0])), worker=False,
                           clock=lambda: 0.0, pair_timeout=0.05,
                           on_episode=lambda res, ctx: events.append((ctx, res, len(out))))
    o = [0.1, 0.2, 0.3]
    pipe.observation(o, 0.0, (0, 0), "s0")
    pipe.action([0.25], 0.0, (0, 0))
    assert pipe.observation(o, 0.0, (0, 1), "s1") is not None  # a_0 is in: evaluated at once
    assert pipe.observation(o, 0.0, (0, 2), "s2") is None and pipe.observation(o, 0.0, (0, 3), "s3") is None
    dup = pipe.observation(o, 0.0, (0, 3), "s3 again")
    assert dup.kind == "duplicate" and mon.counts["duplicates"] == 1
    assert pipe.episode_event(0, 1, 0, "reset 1") is None  # waits behind s3
    pipe.action([0.5], 0.0, (0, 1))
    assert [c for c, _ in out] == ["s0", "s1", "s2"] and events == []
    pipe.action([0.75], 0.0, (0, 2))
    assert [c for c, _ in out] == ["s0", "s1", "s2", "s3"] and events == [("reset 1", True, 4)]
    assert [a for _, a in out] == [model.reset_action[0], 0.25, 0.5, 0.75]
    assert mon.counts["prev_action_mismatch"] == 0 and not pipe.waiting
    # step 1 of episode 1 waits for a_(1,0); that action is lost, a_(1,1) proves it: evaluated at once, counted
    pipe.observation(o, 0.0, (1, 0), "e1s0")
    assert pipe.observation(o, 0.0, (1, 1), "e1s1") is None
    pipe.action([-0.5], 0.0, (1, 1))
    assert out[-1] == ("e1s1", -0.5) and mon.counts["prev_action_mismatch"] == 1 and not pipe.waiting


@pytest.mark.parametrize("first", [1, 0], ids=["after_a0", "from_s0"])
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_pipeline_pairs_by_tag_under_any_interleaving_of_the_two_streams(model_prev, seed, first):
    """Both streams in order, interleaved at random after the first action, or from the very first message (a0 may
    come before s0, s2 before a0: the start of a stream): every s_t gets a_{t-1}.

    The model's A_t depends on a_{t-1}, so a wrong pairing changes rho; the reference is numpy written here.
    """
    from salsa_ros.runtime.pipeline import MonitorPipeline
    rng = np.random.default_rng(seed)
    T = 60
    obs = rng.uniform(-1, 1, size=(T, 4))
    acts = rng.uniform(-1, 1, size=(T, 2))
    mon = StabilityMonitor(model_prev, kreiss_every=0)
    out = []
    pipe = MonitorPipeline(mon, on_report=lambda r, ctx: out.append((ctx, r.spectral_radius)), worker=False,
                           clock=lambda: 0.0, pair_timeout=1.0)
    if first:
        pipe.observation(obs[0], 0.0, (0, 0), 0)
        pipe.action(acts[0], 0.0, (0, 0))
    order = ["o"] * (T - first) + ["a"] * (T - first)
    rng.shuffle(order)
    i = j = first
    for k in order:
        if k == "o":
            pipe.observation(obs[i], 0.0, (0, i), i)
            i += 1
        else:
            pipe.action(acts[j], 0.0, (0, j))
            j += 1
    assert [c for c, _ in out] == list(range(T)) and mon.counts["prev_action_mismatch"] == 0
    assert mon.bad_input_count == 0 and not pipe.waiting
    lo, hi = model_prev.action_low, model_prev.action_high
    for t in range(1, T):
        A = _ref_A(model_prev, obs[t], np.clip(acts[t - 1], lo, hi))
        assert out[t][1] == pytest.approx(np.abs(np.linalg.eigvals(np.eye(3) + A)).max(), abs=1e-10)


def test_oversized_messages_are_refused_before_they_are_copied(model):
    mon = StabilityMonitor(model, kreiss_every=0, max_message_size=100)
    r = mon.on_observation(np.zeros(10 ** 6), 0.0)
    assert isinstance(r, Rejection) and r.kind == "too_large" and "1000000 elements" in r.detail
    assert mon.rejections["observation"]["too_large"] == 1
    assert isinstance(mon.on_observation(np.zeros(3), 0.0), Report)  # normal input still works
    r = mon.on_action(np.zeros(101), 0.0)
    assert isinstance(r, Rejection) and r.kind == "too_large"
    with pytest.raises(ValueError, match="max_message_size"):
        StabilityMonitor(model, max_message_size=0)


# --- plausible ranges, sequence gaps, reset, evaluation rate ---------------------------------------------------
def test_observation_outside_plausible_range_is_rejected_not_evaluated(model):
    low, high = [-1.0, -1.0, -8.0], [1.0, 1.0, 8.0]
    mon = StabilityMonitor(model, kreiss_every=0, observation_range=(low, high))
    r = mon.on_observation([0.5, 0.2, 8.5], 0.0)
    assert isinstance(r, Rejection) and r.kind == "out_of_range"
    assert "observation[2] = 8.5" in r.detail
    assert mon.rejections["observation"]["out_of_range"] == 1 and mon.bad_input_count == 1
    assert mon.last_report is None and mon.counts["observations_accepted"] == 0
    edge = [1.0, -1.0, 8.0]  # on the bounds: inside
    r = mon.on_observation(edge, 0.1)
    assert isinstance(r, Report) and r.seq == 1
    want = np.abs(np.linalg.eigvals(np.eye(3) + _ref_A(model, edge, model.reset_action))).max()
    assert r.spectral_radius == pytest.approx(want, abs=1e-12)
    st = dict(mon.status(0.2).values)
    assert st["rejected_observation_out_of_range"] == "1"


@pytest.mark.parametrize("rng_", [([0, 0], [1, 1, 1]), ([0, 0, 2], [1, 1, 1]), ([0, np.nan, 0], [1, 1, 1]), "ab"])
def test_bad_plausible_range_refused(model, rng_):
    with pytest.raises(ValueError, match="observation_range"):
        StabilityMonitor(model, observation_range=rng_)


def test_step_tags_count_missed_and_out_of_order_observations(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    o = [0.1, 0.2, 0.3]
    for step in (0, 1, 4, 5, 3, 9):
        mon.on_observation(o, float(step), tag=(7, step))
    # steps 2, 3 missing at 4; 3 arrives late (out of order, no longer missing); 6, 7, 8 missing at 9
    assert mon.counts["observations_missed"] == 2 - 1 + 3
    assert mon.counts["observations_out_of_order"] == 1
    mon.on_observation(o, 10.0, tag=(8, 3))  # the next episode's steps 0-2 never came
    mon.on_observation(o, 11.0, tag=(8, 4))
    assert mon.counts["observations_missed"] == 4 + 3
    fresh = StabilityMonitor(model, kreiss_every=0)
    fresh.on_observation(o, 0.0, tag=(5, 40))  # joined mid-episode at start: no loss
    assert fresh.counts["observations_missed"] == 0


def test_reset_clears_previous_action_detector_and_counters(model):
    mon = StabilityMonitor(model, kreiss_every=0, risk_config=RiskConfig(0.0, 0.0, 1, 1))
    o = np.array([0.3, -0.4, 1.0])
    mon.on_observation(o, 0.0, tag=(0, 0))
    mon.on_action([1.7], 0.01, tag=(0, 0))
    mon.on_observation([np.nan, 0, 0], 0.02)
    assert mon.detector.at_risk and mon.counts["observations_accepted"] == 1 and mon.bad_input_count == 1
    mon.reset()
    assert mon.bad_input_count == 0 and mon.counts["observations_accepted"] == 0 and not mon.detector.at_risk
    assert mon.status(0.03).level == STALE
    r = mon.on_observation(o, 0.04, tag=(0, 1))  # a_{t-1} is the reset action again, not 1.7
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    assert r.seq == 1 and mon.counts["episodes"] == 1  # the episode tracking restarted: joined at step 1


def test_status_reports_evaluation_rate(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    assert dict(mon.status(0.0).values)["evaluation_rate_hz"] == "nan"
    for i in range(10):
        mon.on_observation([0.1, 0.2, 0.3], 0.1 * i)
    assert dict(mon.status(2.0).values)["evaluation_rate_hz"] == "5.0"
    assert dict(mon.status(3.0).values)["evaluation_rate_hz"] == "0.0"


def test_episode_end_event_counts_the_lost_tail(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    for step in range(5):
        mon.on_observation([0.1, 0.2, 0.3], float(step), tag=(2, step))
    assert mon.on_episode_event(2, 2, 9) is True  # truncated after 9 steps: observations 5..8 never came
    assert mon.counts["observations_missed"] == 4
    assert mon.on_episode_event(1, 2, 9) is True  # a repeated end event does not count them twice
    assert mon.counts["observations_missed"] == 4
    mon.on_episode_event(2, 7, 50)  # another episode's end: nothing of ours
    assert mon.counts["observations_missed"] == 4
    # the end event overtook the last observations on the way: 5 and 8 come after all, 6 and 7 stay missed
    mon.on_observation([0.1, 0.2, 0.3], 5.0, tag=(2, 5))
    mon.on_observation([0.1, 0.2, 0.3], 8.0, tag=(2, 8))
    assert mon.counts["observations_missed"] == 2 and mon.counts["observations_accepted"] == 7


def test_status_values_are_exactly_the_last_report_and_counters(model):
    """Every diagnostics value a user reads, against the report it comes from (tests issue: status() mutants)."""
    mon = StabilityMonitor(model, RiskConfig(5.0, 4.0, 2, 3), kreiss_every=0, stale_timeout=1.0)
    v0 = dict(mon.status(0.0).values)
    assert v0["spectral_radius"] == v0["spectral_radius_a"] == v0["max_imag"] == "nan"
    assert v0["regime"] == "" and v0["seconds_since_observation"] == "inf" and v0["compute_time_us_mean"] == "nan"
    assert v0["raise_threshold"] == "5" and v0["clear_threshold"] == "4" and v0["at_risk"] == "False"
    assert v0["risk_level"] == "0" and v0["detector"] == "rho_persistence" and v0["model_id"] == model.model_id
    assert v0["kreiss_worker_us_mean"] == "nan" and v0["last_rejection"] == "" and v0["bad_input_count"] == "0"
    mon.on_observation([0.2, -0.1, 0.4], 1.0)
    mon.on_action([0.5], 1.01)
    r = mon.on_observation([0.9, 0.3, -1.2], 1.25)
    h = mon.status(1.5)
    v = dict(h.values)
    assert h.level == OK and h.message == f"{r.regime}, rho(I+A) {r.spectral_radius:.4f}"
    assert v["spectral_radius"] == repr(r.spectral_radius) and v["spectral_radius_a"] == repr(r.spectral_radius_a)
    assert v["max_imag"] == repr(r.max_imag) and v["regime"] == r.regime
    assert v["action_spectral_radius"] == repr(r.action_spectral_radius) and v["manifold_gap"] == repr(r.manifold_gap)
    assert v["action_residual_norm"] == repr(mon.last_residual_norm) and v["kreiss_last"] == "nan"
    assert v["seconds_since_observation"] == "0.250"
    assert v["observations_accepted"] == "2" and v["actions_accepted"] == "1"
    assert v["compute_time_us_mean"] == f"{mon._compute_us_sum / 2:.1f}"
    assert v["compute_time_us_max"] == f"{mon._compute_us_max:.1f}" and mon._compute_us_max > 0
    # exactly at stale_timeout it is not stale yet; just after, it is, and says for how long
    assert mon.status(2.25).level == OK
    h = mon.status(2.5)
    assert h.level == STALE and h.message == "no observation for 1.2 s (stale_timeout 1 s)"
    mon.on_observation([1.0, 2.0], 2.6)  # wrong length
    h = mon.status(2.7)
    assert h.level == STALE and h.message.endswith("; 1 input message(s) rejected, last: observation has 2 numbers, "
                                                   "expected 3")
    assert dict(h.values)["last_rejection"] == "observation has 2 numbers, expected 3"
    assert dict(h.values)["bad_input_count"] == "1"


def test_status_messages_of_the_risk_levels(model):
    mon = StabilityMonitor(model, RiskConfig(0.0, 0.0, 2, 1), kreiss_every=0)
    r = mon.on_observation([0.1, 0.2, 0.3], 0.0)  # rho > 0: one step above a 0 threshold
    h = mon.status(0.1)
    assert h.level == WARN and h.message == f"risk rising: rho_persistence score {r.risk_score:.4g}"
    assert dict(h.values)["risk_level"] == "1"
    r = mon.on_observation([0.1, 0.2, 0.3], 0.2)
    h = mon.status(0.3)
    assert h.level == ERROR and h.message == f"at risk: rho_persistence score {r.risk_score:.4g}"
    assert dict(h.values)["at_risk"] == "True" and dict(h.values)["risk_level"] == "2"
    assert mon.counts["risk_raised"] == 1


def test_risk_steps_apply_to_logistic_detectors(model):
    """raise_steps / clear_steps / clear_threshold shape the flag of a logistic detector as documented.

    The code before ignored them for every detector but the persistence ones (the shipped `salsa` flag
    had no hysteresis although config/pendulum.yaml sets clear_steps 5). Reference: RiskFlag run by hand
    over the detector's own scores.
    """
    from salsa_ros.runtime.detectors import LogisticDetector, MonitorDetector
    rng = np.random.default_rng(11)
    obs = rng.uniform(-2, 2, size=(60, 3))
    det = LogisticDetector(("rho", "gap"), "test_logistic", max_window=3, coef=[1.0, 0.0, 0.5, 0.0],
                           mean=[0.0] * 4, scale=[1.0] * 4)
    plain = MonitorDetector(det, model, env="")  # no RiskConfig: the per-step alarm
    scores, steps = [], []
    mon = StabilityMonitor(model, kreiss_every=0)
    for i, o in enumerate(obs):
        r = mon.on_observation(o, 0.05 * i)
        scores.append(plain.update(r))
        steps.append(plain.at_risk)
    thr = float(np.median(scores))
    cfg = RiskConfig(thr, thr - 0.05, 2, 3)
    want = RiskFlag(cfg).run(scores)
    assert want != [s > thr for s in scores]  # the case does tell hysteresis from a per-step alarm
    det2 = LogisticDetector(("rho", "gap"), "test_logistic", max_window=3, coef=[1.0, 0.0, 0.5, 0.0],
                            mean=[0.0] * 4, scale=[1.0] * 4)
    md = MonitorDetector(det2, model, env="")
    md.reconfigure(cfg)
    mon2 = StabilityMonitor(model, kreiss_every=0)
    got, levels = [], []
    for i, o in enumerate(obs):
        r = mon2.on_observation(o, 0.05 * i)
        s = md.update(r)
        assert s == scores[i]
        got.append(md.at_risk)
        levels.append(md.level)
    assert got == want
    ref = RiskFlag(cfg)
    want_levels = [(ref.update(s), ref.level)[1] for s in scores]
    assert levels == want_levels and 1 in levels  # WARN while counting towards raising, as for persistence
    md.reset()
    assert not md.at_risk and md.level == 0


def test_episode_event_fields_bounds_and_counts(model):
    from salsa_ros.runtime.monitor_core import MAX_EPISODE
    mon = StabilityMonitor(model, kreiss_every=0)
    r = mon.on_episode_event("x", 1, 0)
    assert isinstance(r, Rejection) and (r.source, r.kind) == ("episode", "bad_event")
    assert r.detail == "episode event fields are not integers: 'x', 1"
    r = mon.on_episode_event(7, 1, 0)
    assert r.detail == "unknown episode event value 7 (0 reset, 1 terminated, 2 truncated)"
    assert isinstance(mon.on_episode_event(0, MAX_EPISODE, 0), Rejection)      # one past the last valid
    assert isinstance(mon.on_episode_event(1, 3, MAX_EPISODE), Rejection)
    assert isinstance(mon.on_episode_event(0, -1, 0), Rejection)
    assert isinstance(mon.on_episode_event(1, 3, -1), Rejection)
    assert mon.on_episode_event(0, MAX_EPISODE - 1, 0) is True                  # the last valid ones
    assert mon.on_episode_event(1, MAX_EPISODE - 1, MAX_EPISODE - 1) is True
    assert mon.counts["episode_events_received"] == 8
    assert mon.rejections["episode"]["bad_event"] == 6 and mon.bad_input_count == 6
    assert mon.last_rejection.detail == "episode 3 / step -1 out of bounds [0, 2^53)"


def test_episode_end_event_tail_edges(model):
    o = [0.1, 0.2, 0.3]
    mon = StabilityMonitor(model, kreiss_every=0)
    for step in (0, 1, 2, 3, 5):  # step 4 never comes: 1 missed before the end event
        mon.on_observation(o, float(step), tag=(3, step))
    assert mon.counts["observations_missed"] == 1
    assert mon.on_episode_event(2, 3, 6) is True  # ended after 6 steps (0..5): nothing more is missing
    assert mon.counts["observations_missed"] == 1
    assert mon.on_episode_event(1, 3, 9) is True  # (a corrected end: 9 steps) 6, 7, 8 missing, added to the 1
    assert mon.counts["observations_missed"] == 4
    mon.on_observation(o, 6.0, tag=(3, 6))        # the tail's first step arrives late: no longer missing
    assert mon.counts["observations_missed"] == 3 and mon.counts["observations_out_of_order"] == 0
    mon.on_observation(o, 8.0, tag=(3, 8))        # and its last
    assert mon.counts["observations_missed"] == 2
    mon.on_observation(o, 4.0, tag=(3, 4))        # the gap before the tail: out of order, not tail
    assert mon.counts["observations_missed"] == 1 and mon.counts["observations_out_of_order"] == 1
    mon.on_observation(o, 9.0, tag=(3, 9))        # one past the ended episode's last step, right after 8:
    assert mon.counts["observations_missed"] == 1 and mon.counts["observations_out_of_order"] == 1  # no gap


@pytest.mark.parametrize("executor", ["process", "thread"])
def test_kreiss_executors_number_jobs_copy_matrices_and_report_failures(executor):
    """Both executors: ids from 0 in order, the matrix copied at submit, a failed solve is (NaN, not ok)."""
    import threading
    import time as _time

    from salsa_ros.runtime.monitor_core import KREISS_EXECUTORS
    from salsa_ros.runtime.stability import kreiss_constant
    calls = []
    w = KREISS_EXECUTORS[executor](on_result=lambda: calls.append(1))
    try:
        assert w.alive and w.outstanding == 0
        M1 = np.array([[0.5, 2.0], [0.0, 0.4]])
        want1 = kreiss_constant(M1.copy())
        assert w.submit(M1) == 0
        M1[:] = 0.0  # the caller reuses its buffer: the job must have its own copy
        assert w.submit(np.array([[np.nan, 0.0], [0.0, 0.1]])) == 1  # kreiss_constant refuses NaN
        assert w.submit(np.diag([0.3, 0.2])) == 2
        t_end = _time.monotonic() + 20
        while len(w.results) < 3 and _time.monotonic() < t_end:
            _time.sleep(0.01)
        res = list(w.results)
        assert [r[0] for r in res] == [0, 1, 2]
        assert res[0][1] == want1 and res[0][3] is True and res[0][2] > 0
        assert np.isnan(res[1][1]) and res[1][3] is False
        assert res[2][1] == kreiss_constant(np.diag([0.3, 0.2])) and res[2][3] is True
        assert w.outstanding == 0 and len(calls) >= 3
        # the thread that computes (thread) or reads results (process) never keeps the process alive at exit
        t = [x for x in threading.enumerate() if x.name == ("kreiss" if executor == "thread" else "kreiss-results")]
        assert t and all(x.daemon for x in t)
    finally:
        w.close()
    assert not w.alive and w.submit(np.eye(2)) is None


def test_available_detectors_lists_every_detector_once():
    from salsa_ros.runtime import detectors as D
    from salsa_ros.runtime.monitor_core import available_detectors
    names = available_detectors()
    assert names[0] == "rho_persistence" and len(names) == len(set(names))
    assert set(names) == {"rho_persistence", *D.MONITOR_DETECTORS, *D.FORECAST_DETECTORS}
    assert "salsa" in names and "danger" in names and "nominal_density" in names


def test_reconfigure_swaps_the_detector_with_this_model_and_toggles_diagnostics():
    from salsa_ros.runtime.monitor_core import make_detector as core_make_detector
    shipped = load_model("salsa_ros/models/pendulum_h3.npz")
    cfg = RiskConfig(0.7148, 0.7148, 1, 5)
    mon = StabilityMonitor(shipped, cfg, kreiss_every=0)
    before = mon.detector
    mon.reconfigure(detector="rho_persistence")  # the same name keeps the same detector (and its state)
    assert mon.detector is before
    mon.reconfigure(detector="salsa")
    assert mon.detector.name == "salsa" and mon.risk_config is cfg and mon.kreiss_every == 0
    ref = core_make_detector("salsa", cfg, shipped, None)  # built independently from the same file
    o = np.array([0.98, 0.2, -0.5])
    r = mon.on_observation(o, 0.0)
    assert r.detector == "salsa" and r.risk_score == ref.update(r)
    assert np.isfinite(r.manifold_gap)
    mon.reconfigure(action_diagnostics=False)
    assert mon.action_diagnostics is False
    r2 = mon.on_observation(o, 0.05)
    assert np.isnan(r2.manifold_gap) and np.isnan(r2.action_spectral_radius)
    mon.reconfigure(action_diagnostics=True, stale_timeout=3.0)
    assert mon.action_diagnostics is True and mon.stale_timeout == 3.0 and mon.kreiss_every == 0


def test_reset_clears_the_residual_and_the_last_kreiss(model):
    mon = StabilityMonitor(model, kreiss_every=1)
    r = mon.on_observation([0.1, 0.2, 0.3], 0.0)  # complete=True: Kreiss computed here
    assert not math.isnan(mon.kreiss_last)  # computed (inf when rho(I + A) > 1)
    mon.on_action([0.5], 0.01)
    assert mon.on_observation([0.1, 0.2, 0.3], 0.02).action_residual.size == 1
    mon.reset()
    assert math.isnan(mon.kreiss_last) and dict(mon.status(0.0).values)["kreiss_last"] == "nan"
    assert mon.last_residual.size == 0 and math.isnan(mon.last_residual_norm)
    r = mon.on_observation([0.1, 0.2, 0.3], 0.03)
    assert r.action_residual.size == 0 and math.isnan(r.action_residual_norm)


def test_kreiss_results_applied_from_elsewhere_are_counted_and_timed_apart(model):
    """apply_kreiss: values, errors and the worker's time go to their own counters, not to compute_time_us."""
    mon = StabilityMonitor(model, kreiss_every=1)
    r1 = mon.on_observation([0.1, 0.2, 0.3], 0.0, complete=False)
    r2 = mon.on_observation([0.2, 0.2, 0.3], 0.05, complete=False)
    r3 = mon.on_observation([0.3, 0.2, 0.3], 0.1, complete=False)
    t1, t3 = r1.compute_time_us, r3.compute_time_us
    mon.apply_kreiss(r1, 2.5, 100.0, True)
    mon.apply_kreiss(r2, 7.0, 999.0, False)  # an error: the value is dropped, its time not counted
    mon.apply_kreiss(r3, 3.5, 200.0, True)
    assert (r1.kreiss, r3.kreiss) == (2.5, 3.5) and math.isnan(r2.kreiss)
    assert not (r1.kreiss_pending or r2.kreiss_pending or r3.kreiss_pending)
    assert r1.compute_time_us == t1 and r3.compute_time_us == t3  # the caller's time only
    assert mon.counts["kreiss_computed"] == 2 and mon.counts["kreiss_errors"] == 1
    v = dict(mon.status(0.2).values)
    assert v["kreiss_worker_us_mean"] == "150.0" and v["kreiss_last"] == "3.5"
    # computed in the caller (offline): counted as computed, one more each time
    r4 = mon.on_observation([0.4, 0.2, 0.3], 0.15)
    r5 = mon.on_observation([0.5, 0.2, 0.3], 0.2)
    assert mon.counts["kreiss_computed"] == 4 and mon.counts["kreiss_errors"] == 1
    assert not math.isnan(r4.kreiss) and mon.kreiss_last == r5.kreiss


def test_a_dead_worker_process_refuses_jobs_without_counting_them():
    from salsa_ros.runtime.monitor_core import KreissWorker
    w = KreissWorker()
    try:
        assert w.submit(np.eye(2, dtype=np.int64) * 2) == 0  # integers are sent as float64
        t_end = time.monotonic() + 20
        while not w.results and time.monotonic() < t_end:
            time.sleep(0.01)
        from salsa_ros.runtime.stability import kreiss_constant
        assert w.results[0][1] == kreiss_constant(2.0 * np.eye(2)) and w.results[0][3]
        w._proc.kill()
        w._proc.wait(5)
        t_end = time.monotonic() + 5
        while w.alive and time.monotonic() < t_end:
            time.sleep(0.01)
        assert w.submit(np.eye(2)) is None and not w.alive and w.outstanding == 0
    finally:
        w.close()


def test_every_rejection_kind_with_its_exact_detail_and_counters(model):
    """(source, kind, detail) of each bad input, written out here; counters move by exactly one."""
    mon = StabilityMonitor(model, kreiss_every=0, max_message_size=5)
    cases = [
        (None, "not_numeric", "observation is not numeric: NoneType"),
        ("1,2,3", "not_numeric", "observation is not numeric: str"),
        ([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "too_large", "observation has 6 elements, more than max_message_size 5"),
        ([], "empty", "observation is empty, expected 3 numbers"),
        ([1.0, 2.0, 3.0, 4.0, 5.0], "wrong_length", "observation has 5 numbers, expected 3"),  # 5 = the limit: passes
        ([0.0, np.inf, np.nan], "nan", "observation contains NaN at index 2"),
        ([0.0, -np.inf, 1.0], "inf", "observation contains Inf at index 1"),
        ([object(), 1.0, 2.0], "not_numeric", None),
    ]
    for i, (x, kind, detail) in enumerate(cases):
        r = mon.on_observation(x, 0.0)
        assert isinstance(r, Rejection) and (r.source, r.kind) == ("observation", kind), (i, r)
        if detail is not None:
            assert r.detail == detail, (i, r.detail)
        else:
            assert r.detail.startswith("observation is not numeric: ")
        assert mon.counts["observations_received"] == i + 1 and mon.bad_input_count == i + 1
        assert mon.rejections["observation"][kind] >= 1 and mon.last_rejection is r
    assert mon.counts["observations_accepted"] == 0
    r = mon.on_action([np.nan], 0.0)
    assert (r.source, r.kind, r.detail) == ("action", "nan", "action contains NaN at index 0")  # checked first
    # a (3, 1) column is read as the 3-vector it holds
    r = mon.on_observation(np.array([[0.1], [0.2], [0.3]]), 0.0)
    assert isinstance(r, Report) and r.obs.tolist() == [0.1, 0.2, 0.3]
    # finite but huge: the model's A_t is not finite
    r = mon.on_observation([1e308, -1e308, 1e308], 0.0)
    if isinstance(r, Rejection):
        assert (r.source, r.kind) == ("observation", "overflow")
        assert r.detail == "observation gives a non-finite A_t (max |s| 1e+308)"
    else:
        assert np.isfinite(r.A).all()


def test_tag_counters_restarts_and_mismatches(model):
    o = [0.1, 0.2, 0.3]
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.on_observation(o, 0.0, tag=(4, 0))
    mon.on_action([1.5], 0.0, tag=(4, 0))
    mon.on_observation(o, 0.0, tag=(4, 1))
    assert mon.counts["prev_action_mismatch"] == 0
    r = mon.on_observation(o, 0.0, tag=(4, 1))  # the same step again: a duplicate, not bad input
    assert (r.kind, r.detail) == ("duplicate", "re-published observation (4, 1)") and mon.bad_input_count == 0
    assert mon.counts["duplicates"] == 1 and mon.counts["observations_received"] == 3
    mon.on_observation(o, 0.0, tag=(4, 2))  # the action of step 1 never came: a stale a_{t-1}
    assert mon.counts["prev_action_mismatch"] == 1
    mon.on_observation(o, 0.0, tag=(4, 3))
    assert mon.counts["prev_action_mismatch"] == 2
    mon.on_observation(o, 0.0, tag=(4, 3))  # a second duplicate: counted on
    assert mon.counts["duplicates"] == 2
    # step 0 again after step 3 in the same episode: a restarted sim, a_{t-1} back to the reset action
    mon.on_action([1.5], 0.0, tag=(4, 3))
    r = mon.on_observation(o, 0.0, tag=(4, 0))
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    assert mon.counts["prev_action_mismatch"] == 2 and mon.counts["observations_missed"] == 0
    # a restart after only step 1 is a restart too
    mon2 = StabilityMonitor(model, kreiss_every=0)
    mon2.on_observation(o, 0.0, tag=(5, 0))
    mon2.on_observation(o, 0.0, tag=(5, 1))
    mon2.on_action([1.5], 0.0, tag=(5, 1))
    r = mon2.on_observation(o, 0.0, tag=(5, 0))
    np.testing.assert_array_equal(r.prev_action, model.reset_action)
    assert mon2.counts["episodes"] == 2  # episode 5 seen, then its restart
    # a new episode starting at step 1 when earlier episodes were seen: its step 0 is missed
    mon2.on_observation(o, 0.0, tag=(6, 1))
    assert mon2.counts["observations_missed"] == 1
    # one step ahead of the top is no gap; two ahead is one missed; late ones are out of order
    mon2.on_observation(o, 0.0, tag=(6, 2))
    assert mon2.counts["observations_missed"] == 1
    mon2.on_observation(o, 0.0, tag=(6, 4))
    mon2.on_observation(o, 0.0, tag=(6, 3))
    assert mon2.counts["observations_missed"] == 1 and mon2.counts["observations_out_of_order"] == 1
    mon2.on_observation(o, 0.0, tag=(6, 3))  # (a duplicate of the last one: not out of order)
    assert mon2.counts["observations_out_of_order"] == 1
    mon2.on_observation(o, 0.0, tag=(6, 6))
    mon2.on_observation(o, 0.0, tag=(6, 5))  # a second late one: counted on
    assert mon2.counts["observations_out_of_order"] == 2 and mon2.counts["observations_missed"] == 1


def test_action_counters_residual_pairing_and_clipping(model):
    """Counts, the residual only against the prediction of the same step, and clipping to the action box."""
    mon = StabilityMonitor(model, kreiss_every=0)
    r = mon.on_action([0.5], 1.0)
    assert (r.kind, r.detail) == ("action_before_observation", "action received before any observation")
    assert mon.counts["actions_received"] == 1 and mon.counts["actions_accepted"] == 0 and mon.bad_input_count == 1
    rep = mon.on_observation([0.1, 0.2, 0.3], 2.0, tag=(1, 0))
    res = mon.on_action([0.5], 2.5, tag=(1, 7))  # another step's action: no residual against this prediction
    assert res.residual is None and math.isnan(res.residual_norm) and mon.counts["residuals"] == 0
    assert mon.last_action_time == 2.5 and mon.counts["actions_accepted"] == 1
    res = mon.on_action([0.5], None, tag=(1, 0))  # the matching one; a missing stamp keeps the last time
    np.testing.assert_allclose(res.residual, 0.5 - rep.predicted_action, rtol=0, atol=0)
    assert res.residual_norm == pytest.approx(abs(0.5 - rep.predicted_action[0]), abs=1e-15)
    assert mon.counts["residuals"] == 1 and mon.last_action_time == 2.5 and mon.counts["actions_received"] == 3
    res = mon.on_action([0.7], 3.0, tag=(1, 0))  # the prediction is used once
    assert res.residual is None and mon.counts["residuals"] == 1
    # untagged actions pair with the pending prediction whatever its tag
    rep = mon.on_observation([0.1, 0.2, 0.4], 3.1)
    res = mon.on_action([0.2], 3.2)
    np.testing.assert_allclose(res.residual, 0.2 - rep.predicted_action, rtol=0, atol=0)
    # outside the action box [-2, 2]: counted, and a_{t-1} is the clipped value
    assert not res.clipped and mon.counts["actions_clipped"] == 0
    res = mon.on_action([5.0], 3.3)
    assert res.clipped and mon.counts["actions_clipped"] == 1
    np.testing.assert_array_equal(mon._prev, [2.0])
    assert mon.on_observation([0.1, 0.2, 0.3], 3.4).prev_action.tolist() == [2.0]
    res = mon.on_action([-2.0], 3.5)  # on the bound: not clipped
    assert not res.clipped and mon.counts["actions_clipped"] == 1 and mon.counts["actions_accepted"] == 6


# --- boundaries and counters the mutation run found unchecked (bench/results/mutation_survivors.txt) -----------
def test_regime_boundaries_written_out():
    from salsa_ros.runtime.monitor_core import _regime
    from salsa_ros.runtime.stability import classify_regime
    cases = [((1.0, 0.0, 0.1), "stable"),            # rho exactly 1: on the circle, not outside
             ((1.0 + 1e-12, 0.0, 0.1), "unstable"),
             ((0.9, 0.1, 0.1), "stable"),            # |Im| equal to the tolerance: not oscillatory
             ((0.9, 0.15, 0.1), "oscillatory"),      # above it (rho <= 1: the tolerance is not scaled)
             ((0.9, 0.05, 0.1), "stable")]
    for (rho, im, tol), want in cases:
        assert _regime(rho, im, tol) == want, (rho, im, tol)
        assert str(classify_regime(np.array([rho]), np.array([im]), tol)[0]) == want  # the batched rule agrees


def test_detector_gets_its_config_and_refuses_another_models_calibration(tmp_path, model):
    import yaml
    from salsa_ros.runtime.monitor_core import make_detector as core_make_detector
    cfg = RiskConfig(1.5, 1.2, 3, 4)
    det = core_make_detector("rho_persistence", cfg, model, None)
    assert det.config.raise_threshold == 1.5 and det.config.raise_steps == 3
    shipped = load_model("salsa_ros/models/pendulum_h3.npz")
    from salsa_ros.runtime.detectors import default_calibration_path
    doc = yaml.safe_load(default_calibration_path().read_text())
    p = tmp_path / "cal.yaml"
    p.write_text(yaml.safe_dump(doc))
    assert core_make_detector("salsa", cfg, shipped, str(p)).name == "salsa"  # the shipped model's own file
    with pytest.raises(ValueError, match=model.model_id):
        core_make_detector("salsa", cfg, model, str(p))  # calibrated for another model
    # the monitor keeps the file it was given: a later switch of detector reads the same file
    mon = StabilityMonitor(shipped, cfg, kreiss_every=0, calibration_file=str(p))
    p.write_text(yaml.safe_dump({**doc, "model_id": "000000000000"}))
    with pytest.raises(ValueError, match="000000000000"):
        mon.reconfigure(detector="salsa")


@pytest.mark.parametrize("kw", [dict(kreiss_every=2.5), dict(kreiss_every="5"), dict(stale_timeout=0.0),
                                dict(stale_timeout=math.inf), dict(stale_timeout=-1.0)])
def test_settings_outside_their_domain_are_refused(model, kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        StabilityMonitor(model, **kw)


def test_settings_on_the_edge_of_their_domain_are_accepted(model):
    mon = StabilityMonitor(model, max_message_size=1, kreiss_every=0)
    assert isinstance(mon.on_action(0.5), Rejection)  # (no observation yet) but not refused at construction
    # a fixed sensor: low == high is a valid plausible range; nested bounds are flattened
    mon = StabilityMonitor(model, kreiss_every=0, observation_range=([[0.0, -1.0, -8.0]], [[0.0, 1.0, 8.0]]))
    assert isinstance(mon.on_observation([0.0, 0.5, 1.0], 0.0), Report)
    assert mon.on_observation([1e-9, 0.5, 1.0], 0.0).kind == "out_of_range"


def test_scalar_action_for_a_one_dimensional_box(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    r0 = mon.on_observation([0.1, 0.2, 0.3], 0.0)
    assert r0.action_residual.shape == (0,)  # no residual before the first action
    res = mon.on_action(0.5, 0.1)  # a bare float (no __len__) for action_dim 1
    assert not isinstance(res, Rejection) and res.residual.shape == (1,)
    assert mon.on_observation([0.1, 0.2, 0.3], 0.2).prev_action.tolist() == [0.5]
    r = mon.on_observation(np.array([[0.1], [0.2], [0.3]]), 0.3)  # a column: flattened, not refused
    assert isinstance(r, Report) and r.obs.shape == (3,)


def test_stale_timeout_default_and_warn_after_reset(model):
    mon = StabilityMonitor(model, RiskConfig(100.0, 100.0, 1, 1), kreiss_every=0)  # never at risk here
    mon.on_observation([0.1, 0.2, 0.3], 10.0)
    assert mon.status(11.9).level != STALE and mon.status(12.1).level == STALE  # 2.0 s by default
    mon.reset()
    mon.on_observation([np.nan, 0.2, 0.3], 20.0)  # one bad input after a reset ...
    mon.on_observation([0.1, 0.2, 0.3], 20.0)
    h = mon.status(20.1)
    assert h.level == WARN and h.message == "1 bad input message(s) rejected since last report"  # ... is news
    v = dict(h.values)
    assert v["rejected_action_nan"] == "0" and v["rejected_episode_bad_event"] == "0"


def test_status_rates_means_and_rejection_values(model):
    mon = StabilityMonitor(model, kreiss_every=0)
    mon.status(10.0)
    reps = [mon.on_observation([0.1 * i, 0.2, 0.3], 10.0 + 0.1 * i) for i in range(5)]
    v = dict(mon.status(12.0).values)
    assert v["evaluation_rate_hz"] == "2.5"  # 5 accepted in 2 s
    assert dict(mon.status(12.0).values)["evaluation_rate_hz"] == "nan"  # no time passed: no rate, no error
    assert v["compute_time_us_mean"] == f"{sum(r.compute_time_us for r in reps) / 5:.1f}"
    assert v["compute_time_us_max"] == f"{max(r.compute_time_us for r in reps):.1f}"
    mon.on_action([np.nan], 12.1)
    mon.on_action([np.inf], 12.2)
    mon.on_episode_event(9, 0, 0)
    v = dict(mon.status(12.3).values)
    assert v["rejected_action_nan"] == "1" and v["rejected_action_inf"] == "1"
    assert v["rejected_episode_bad_event"] == "1"


def test_kreiss_bookkeeping_exact(stable_model):
    """The matrix sent out is I + A_t; errors count one each; a skipped (NaN) newer result keeps kreiss_last;
    time spent elsewhere is not added to the caller's time; Kreiss computed in the caller has no worker mean."""
    from salsa_ros.runtime.stability import kreiss_constant
    mon = StabilityMonitor(stable_model, kreiss_every=1)
    r1 = mon.on_observation([0.1, 0.2, 0.3], 0.0, complete=False)
    np.testing.assert_allclose(mon.kreiss_matrix(r1), STABLE_M, atol=1e-6)
    t1 = r1.compute_time_us
    mon.apply_kreiss(r1, 2.0, 999.0, ok=True)
    assert r1.kreiss == 2.0 and r1.kreiss_pending is False and r1.compute_time_us == t1  # worker time not added
    r2 = mon.on_observation([0.1, 0.2, 0.3], 0.1, complete=False)
    t2 = r2.compute_time_us
    mon.skip_kreiss(r2)
    assert math.isnan(r2.kreiss) and r2.compute_time_us == t2 and mon.kreiss_last == 2.0
    r3 = mon.on_observation([0.1, 0.2, 0.3], 0.2, complete=False)
    r4 = mon.on_observation([0.1, 0.2, 0.3], 0.3, complete=False)
    mon.apply_kreiss(r3, 5.0, 1.0, ok=False)
    mon.apply_kreiss(r4, 5.0, 1.0, ok=False)
    assert mon.counts["kreiss_errors"] == 2 and math.isnan(r3.kreiss) and mon.kreiss_last == 2.0
    # computed in the caller: the caller's time grows by the computation, no worker time to average
    mon2 = StabilityMonitor(stable_model, kreiss_every=1)
    r = mon2.on_observation([0.1, 0.2, 0.3], 0.0, complete=False)
    before = r.compute_time_us
    mon2.compute_kreiss(r)
    assert r.kreiss == pytest.approx(kreiss_constant(STABLE_M), rel=1e-6) and r.compute_time_us > before
    assert mon2.counts["kreiss_computed"] == 1 and dict(mon2.status(0.1).values)["kreiss_worker_us_mean"] == "nan"


def test_read_exact_assembles_short_reads():
    from salsa_ros.runtime.monitor_core import _read_exact

    class ShortReads:
        """A pipe that hands out at most 3 bytes per read (as a pipe may)."""
        def __init__(self, data):
            self.data = data

        def read(self, n):
            out, self.data = self.data[:min(n, 3)], self.data[min(n, 3):]
            return out
    f = ShortReads(b"abcdefghijkl")
    assert _read_exact(f, 7) == b"abcdefg" and f.data == b"hijkl"
    with pytest.raises(EOFError):
        _read_exact(f, 6)


def test_worker_death_is_noticed_and_reported():
    from salsa_ros.runtime.monitor_core import KreissWorker
    calls = []
    w = KreissWorker(on_result=lambda: calls.append(1))
    try:
        w._proc.kill()
        t_end = time.monotonic() + 10
        while w.alive is not False and time.monotonic() < t_end:
            time.sleep(0.01)
        assert w.alive is False and calls  # the reader saw the pipe close and told the caller
    finally:
        w.close()
    assert w.alive is False
