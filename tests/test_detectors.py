# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Early-warning detectors: online == offline, the fault simulator, failure definitions, a benchmark smoke run."""
import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from salsa_ros.runtime import detectors as D
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.runtime.risk import RiskConfig, RiskFlag

REPO = Path(__file__).resolve().parent.parent


# --- the simulator -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 3, 17])
def test_batched_pendulum_matches_gymnasium(seed):
    gym = pytest.importorskip("gymnasium")
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=seed)
    th, thd = S.pendulum_reset(seed)
    np.testing.assert_allclose(S.pendulum_obs(np.array(th), np.array(thd)), obs, atol=1e-6)  # float32 obs
    rng = np.random.default_rng(seed)
    th, thd = np.array([th]), np.array([thd])
    for _ in range(60):
        u = rng.uniform(-2.5, 2.5, 1)  # outside the box too: both clip
        obs, *_ = env.step(u.astype(np.float32))
        th, thd = S.pendulum_step(th, thd, u.astype(np.float32).astype(np.float64))
        # gymnasium evaluates 3/(m l^2) u in float32 when u is float32 (NEP 50): ~1e-9 per step
        np.testing.assert_allclose(env.unwrapped.state, [th[0], thd[0]], rtol=0, atol=1e-6)


def _label(theta, fault="control_loss", t_arm=None, t_onset=None):
    sc = S.SCENARIOS["pendulum_heavy" if fault == "heavy" else "pendulum_control_loss"]
    theta = np.atleast_2d(theta)
    N, T = theta.shape
    z = np.zeros((N, T, 3))
    t_arm = np.array([-1] * N if t_arm is None else t_arm)
    t_onset = np.array([-1] * N if t_onset is None else t_onset)
    return S.label_episodes(sc, np.arange(N), z, z[..., :1], z[..., :1], theta, np.zeros((N, T)), t_arm, t_onset,
                            np.full(N, np.nan))


def test_failure_definition_upright_scenarios():
    T = 100
    th = np.zeros((3, T))
    th[0, 70:] = 1.2            # falls at 70, after onset 50
    th[1, 40:45] = -1.5         # a big excursion before the onset does not count
    th[2, 60:] = 0.9            # stays below the 1 rad bound: no failure
    ep = _label(th, t_arm=[30, 30, 30], t_onset=[50, 50, 50])
    assert ep.t_fail.tolist() == [70, -1, -1]
    assert ep.window_start.tolist() == [30, 30, 30] and ep.window_end.tolist() == [70, T, T]
    never = _label(np.ones((1, T)) * 2.0, t_arm=[-1], t_onset=[-1])
    assert not never.valid[0] and never.t_fail[0] == -1


def test_failure_definition_heavy():
    T = 200
    ep = _label(np.ones((3, T)) * 2.0, fault="heavy", t_arm=[-1, 60, 40])
    th = np.zeros((1, T))
    th[0, 150:] = 1.3
    ep2 = _label(th, fault="heavy", t_arm=[40])
    # never settled: not a failure that happens at a time; excluded (counted apart by the benchmark)
    assert ep.t_fail[0] == -1 and ep.window_start[0] == -1 and not ep.valid[0]
    assert ep.t_fail[1] == 61 and ep.t_fail[2] == 41       # settled, then |theta| = 2 > 1 right after
    assert ep2.t_fail[0] == 150 and ep2.window_start[0] == S.HEAVY_WINDOW_START


def test_impulse_scenario_pushes_once_at_onset(small_model):
    ep = S.simulate("pendulum_impulse", small_model, np.arange(12), torque_noise=0.0, sensor_noise=0.0)
    pushed = np.flatnonzero(ep.t_onset >= 0)
    assert pushed.size and np.all(np.abs(ep.fault_param[pushed]) >= 0.5) and np.all(np.abs(ep.fault_param) <= 3.0)
    for i in pushed:
        t = ep.t_onset[i]
        # the recorded theta_dot at the onset step is the pushed one: the kick equals the drawn size
        # up to the one-step dynamics, far from the few tenths of rad/s a settled pendulum moves
        nominal = S.simulate("pendulum_nominal", small_model, ep.seeds[i:i + 1], torque_noise=0.0, sensor_noise=0.0)
        np.testing.assert_allclose(ep.theta[i, :t], nominal.theta[0, :t], atol=1e-12)  # same until the push
        assert ep.thdot[i, t] - nominal.thdot[0, t] == pytest.approx(ep.fault_param[i], abs=1e-12)


def test_simulate_control_loss_zeroes_executed_action():
    # the shipped model (it swings up and settles, so the fault starts; the small test model never arms)
    from salsa_ros import load_model
    model = load_model("salsa_ros/models/pendulum_h3.npz")
    ep = S.simulate("pendulum_control_loss", model, np.arange(6))
    started = np.flatnonzero(ep.t_onset >= 0)
    assert started.size >= 1
    for i in started:
        on = ep.t_onset[i]
        assert np.all(ep.action[i, on:] == 0.0) and np.any(ep.action[i, :on] != 0.0)
        cmd = model.fast.step(ep.obs[i, on:on + 5], ep.prev_action[i, on:on + 5]).action
        assert np.any(cmd != 0.0)  # the controller still commands torque: only the executed one is zero
    np.testing.assert_array_equal(ep.prev_action[:, 1:], ep.action[:, :-1])
    # episodes are independent of their batch mates (up to BLAS rounding of a different batch size)
    k = int(started[0])
    one = S.simulate("pendulum_control_loss", model, np.arange(k, k + 1))
    np.testing.assert_allclose(one.theta[0], ep.theta[k], rtol=0, atol=1e-9)
    assert one.t_onset[0] == ep.t_onset[k] and one.t_arm[0] == ep.t_arm[k]
    np.testing.assert_array_equal(one.fault_param, ep.fault_param[k:k + 1])  # NaN for control loss: equal as NaN


# --- window operations ----------------------------------------------------------------------------------------------
def test_running_min_and_trend():
    x = np.array([3.0, 1.0, 2.0, 5.0, 4.0])
    assert D.running_min(x, 2).tolist() == [3, 1, 1, 2, 4]
    assert D.running_max(x, 3).tolist() == [3, 3, 3, 5, 5]
    y = np.array([0.5, 0.6, 0.7, 0.9, 0.8, 1.0, 1.1, 1.3])
    tr = D.rising_trend(y, 2)
    np.testing.assert_allclose(tr, [0, 0, 0.2, 0.3, 0, 0, 0.3, 0.3], atol=1e-12)


# --- features and detectors: online == offline -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def episodes(small_model):
    ep = S.simulate("pendulum_heavy", small_model, np.arange(3))
    return ep


def test_features_from_the_monitors_kernel_pass_equal_a_fresh_pass(small_model, episodes):
    """The monitor hands its own kernel pass to the detector; the features must be those of a fresh pass."""
    fast = small_model.fast
    fx_a, fx_b = D.FeatureExtractor(small_model, kreiss_every=0), D.FeatureExtractor(small_model, kreiss_every=0)
    for t in range(30):
        o, p = episodes.obs[0, t], episodes.prev_action[0, t]
        a = fx_a.step(o, p)
        b = fx_b.step(o, p, fast.evaluate(o[None], p[None]))
        assert a == b
        assert a["pred_diff"] == pytest.approx(float(np.abs(fast.step(o[None], p[None]).action[0] - p).sum()),
                                               abs=1e-12)


def test_online_features_equal_offline(small_model, episodes):
    fx = D.FeatureExtractor(small_model, kreiss_every=7)
    off = fx.batch(episodes.obs[:2, :60], episodes.prev_action[:2, :60])
    for i in range(2):
        fx.reset()
        for t in range(60):
            on = fx.step(episodes.obs[i, t], episodes.prev_action[i, t])
            for k, v in on.items():
                assert v == pytest.approx(off[k][i, t], abs=1e-9), (k, i, t)
    # skipping Kreiss evaluations before a window start leaves the window's values unchanged
    part = fx.batch(episodes.obs[:2, :60], episodes.prev_action[:2, :60], kreiss_from=np.array([23, -1]))
    np.testing.assert_array_equal(part["log_kreiss"][0, 23:], off["log_kreiss"][0, 23:])
    assert not part["log_kreiss"][1].any()


def _fitted_detectors(feats, T):
    dets = D.default_detectors(k_persist=3, k_trend=2)
    labels = np.zeros(feats["rho"].shape, bool)
    labels[:, T - 15:] = True
    mask = np.ones_like(labels)
    for d in dets:
        if isinstance(d, D.LogisticDetector):
            d.fit(feats, labels, mask)
        elif isinstance(d, D.NoveltyDetector):
            d.fit_nominal(feats, mask & ~labels)
        s = d.score_batch(feats)
        d.threshold = float(np.median(s))  # a threshold that alarms sometimes
        d.reset()
    return dets


def test_every_detector_online_equals_offline(small_model, episodes):
    T = 80
    fx = D.FeatureExtractor(small_model, kreiss_every=5)
    feats = fx.batch(episodes.obs[:, :T], episodes.prev_action[:, :T])
    dets = _fitted_detectors(feats, T)
    assert {d.name for d in dets} == set(D.DETECTORS)
    for d in dets:
        scores, alarms = d.run(feats)
        for i in range(len(episodes.seeds)):
            d.reset()
            fx.reset()
            first_on = None
            for t in range(T):
                r = d.update(fx.step(episodes.obs[i, t], episodes.prev_action[i, t]))
                assert r.score == pytest.approx(scores[i, t], rel=1e-9, abs=1e-9), (d.name, i, t)
                if isinstance(d, D.PersistenceDetector):
                    if r.alarm and first_on is None:
                        first_on = t
                elif abs(scores[i, t] - d.threshold) > 1e-9:  # rounding decides exact ties
                    assert r.alarm == alarms[i, t], (d.name, i, t)
            if isinstance(d, D.PersistenceDetector):  # RiskFlag raises where the batched score crosses
                first_off = int(np.argmax(alarms[i])) if alarms[i].any() else None
                assert first_on == first_off


def test_persistence_detector_is_riskflag(rng):
    x = rng.random(200) * 2
    d = D.PersistenceDetector("rho", k=3, threshold=1.2, clear_margin=0.3, clear_steps=4)
    flag = RiskFlag(RiskConfig(raise_threshold=1.2, clear_threshold=0.9, raise_steps=3, clear_steps=4))
    for v in x:
        assert d.update({"rho": v}).alarm == flag.update(v)


def test_detector_params_round_trip(small_model, episodes):
    T = 80
    feats = D.FeatureExtractor(small_model, kreiss_every=0).batch(episodes.obs[:, :T], episodes.prev_action[:, :T])
    for d in _fitted_detectors(feats, T):
        p = json.loads(json.dumps(d.params()))
        d2 = D.detector_from_params(d.name, p)
        np.testing.assert_allclose(d2.score_batch(feats), d.score_batch(feats), rtol=1e-12, atol=1e-12)
        assert d2.threshold == d.threshold


def test_monitor_detector_reads_reports(small_model, episodes):
    T = 40
    fx = D.FeatureExtractor(small_model, kreiss_every=10)
    feats = fx.batch(episodes.obs[:1, :T], episodes.prev_action[:1, :T])
    cal = {"residual": {"threshold": 0.01}, "rho_persistence": {"threshold": 1.0, "k": 2, "feature": "rho"}}
    md = D.make_detector("residual", RiskConfig(raise_threshold=0.01, clear_threshold=0.01), model=small_model,
                         calibration=cal)
    assert D.make_detector("residual", None, model=small_model, calibration=cal).detector.threshold == 0.01
    for t in range(T):
        rep = SimpleNamespace(obs=episodes.obs[0, t], prev_action=episodes.prev_action[0, t], tag=(0, t))
        assert md.update(rep) == pytest.approx(feats["residual"][0, t], abs=1e-9)
        assert md.at_risk == (feats["residual"][0, t] > 0.01)
    with pytest.raises(ValueError, match="needs the model"):
        D.make_detector("residual", RiskConfig())
    with pytest.raises(ValueError, match="unknown detector"):
        D.make_detector("nope", RiskConfig(), model=small_model)
    # a fitted logistic detector through the monitor seam equals the offline one
    f0 = D.FeatureExtractor(small_model, kreiss_every=0).batch(episodes.obs[:, :T], episodes.prev_action[:, :T])
    sal = next(d for d in _fitted_detectors(f0, T) if d.name == "salsa")
    cal_s = {"salsa": json.loads(json.dumps(sal.params()))}
    ms = D.make_detector("salsa", None, model=small_model, calibration=cal_s)
    on = [ms.update(SimpleNamespace(obs=episodes.obs[1, t], prev_action=episodes.prev_action[1, t], tag=(3, t)))
          for t in range(T)]
    np.testing.assert_allclose(on, sal.score_batch(f0)[1], rtol=1e-9, atol=1e-9)
    # a detector that reads the Kreiss feature is refused by the monitor (no Kreiss constant per step)
    sk = next(d for d in _fitted_detectors(f0, T) if d.name == "stability_kreiss")
    with pytest.raises(ValueError, match="log_kreiss.*offline benchmark only"):
        D.make_detector("stability_kreiss", None, model=small_model,
                        calibration={"stability_kreiss": json.loads(json.dumps(sk.params()))})
    # the monitor's RiskConfig sets a persistence detector's thresholds
    mp = D.make_detector("rho_persistence", RiskConfig(raise_threshold=0.5, clear_threshold=0.4, raise_steps=2),
                         model=small_model, calibration={})
    assert mp.detector.threshold == 0.5 and mp.detector.k == 2


# --- benchmark smoke run ---------------------------------------------------------------------------------------------
def test_benchmark_smoke_run(tmp_path, small_model_path):
    from salsa_ros.tools.ew_benchmark import main
    t0 = time.time()
    rc = main(["--model", str(small_model_path), "--n-cal", "6", "--n-test", "6", "--kreiss-every", "0",
               "--scenarios", "pendulum_nominal,pendulum_heavy", "--out", str(tmp_path),
               "--config-out", str(tmp_path / "ew.yaml"), "--no-plots"])
    assert rc == 0
    assert time.time() - t0 < 60
    out = json.loads((tmp_path / "early_warning.json").read_text())
    assert set(out["results"]) == {"pendulum_nominal", "pendulum_heavy"}
    assert set(out["results"]["pendulum_heavy"]) == set(D.DETECTORS)
    assert "| pendulum_heavy |" in (tmp_path / "early_warning.md").read_text()
    assert (tmp_path / "ew.yaml").read_text().startswith("# Early-warning detector defaults")
    cal = D.load_calibration(tmp_path / "ew.yaml")
    assert set(cal) == set(D.DETECTORS)
    from salsa_ros import load_model
    md = D.make_detector("salsa", None, model=load_model(small_model_path), calibration=cal)
    assert md.detector.threshold == cal["salsa"]["threshold"] or math.isinf(md.detector.threshold)


def test_benchmark_cli_rejects_unknown_scenario(capsys):
    from salsa_ros.tools.benchmark import main
    with pytest.raises(SystemExit):
        main(["early-warning", "--scenarios", "nope", "--model", "x.npz"])
    assert main([]) == 2


@pytest.fixture(scope="module")
def lander_model(tmp_path_factory):
    from conftest import _small_net
    from salsa_ros import load_model, save_model
    net, _ = _small_net(obs_dim=8, action_dim=2, low=(-1.0, -1.0), high=(1.0, 1.0), ae_steps=200)
    p = tmp_path_factory.mktemp("lander") / "lander.npz"
    save_model(p, net, "salsa/LunarLanderHover-v0", provenance={"command": "tests", "seed": 0, "steps": 0})
    return load_model(p)


def test_lander_scenarios_apply_faults_and_label_failures(lander_model):
    pytest.importorskip("Box2D")
    ep = S.simulate_lander("lander_main_engine_cut", lander_model, np.arange(3))
    for i in range(3):
        on, tf = ep.t_onset[i], ep.t_fail[i]
        assert S.LANDER_ONSET[0] <= on <= S.LANDER_ONSET[1]
        end = tf if tf >= 0 else S.LANDER_STEPS
        assert np.all(ep.action[i, on:end, 0] == -1.0)
        if ep.valid[i] and tf >= 0:
            assert ep.window_start[i] == S.LANDER_WINDOW_START and ep.window_end[i] == tf
    again = S.simulate_lander("lander_main_engine_cut", lander_model, np.arange(1, 2))
    np.testing.assert_array_equal(again.obs[0], ep.obs[1])
    f = D.FeatureExtractor(lander_model, env="lander", kreiss_every=0).batch(ep.obs, ep.prev_action)
    assert "state_descent" in f and f["state_state_score"].shape == ep.theta.shape
    assert {d.name for d in D.default_detectors(env="lander")} == set(D.DETECTORS)


def test_sensor_delay_scenario_feeds_observations_d_steps_old_and_executes_the_command():
    from salsa_ros import load_model
    from salsa_ros.tools import ew_scenarios as S
    model = load_model(Path(__file__).resolve().parents[1] / "salsa_ros" / "models" / "pendulum_h3.npz")
    ep = S.simulate("pendulum_sensor_delay", model, np.arange(12))
    checked = 0
    for i in np.flatnonzero(ep.t_onset >= 0):
        t0, d = int(ep.t_onset[i]), int(ep.fault_param[i])
        assert 2 <= d <= 8
        for t in range(t0, min(t0 + d, ep.obs.shape[1])):  # still from before the onset: the recorded ones
            np.testing.assert_array_equal(ep.obs[i, t], ep.obs[i, t - d])
            checked += 1
        want = model.fast.step(ep.obs[i], ep.prev_action[i]).action  # no command/execution mismatch
        np.testing.assert_allclose(ep.action[i], np.clip(want, -2.0, 2.0), atol=1e-12)
    assert checked >= 10


def test_residual_detector_at_threshold_zero_alarms_on_a_residual_not_on_its_absence(small_model, episodes):
    """The residual detector ships with threshold 0.0, where exact ties are the rule: every step with no
    residual (the first, and any below RESIDUAL_FLOOR) scores exactly 0.0 and must not alarm, offline
    (``run``) or online (``update``); a step with a residual does (issue 25: ``score >= threshold`` survived)."""
    fx = D.FeatureExtractor(small_model, kreiss_every=0)
    T = 40
    prev = episodes.prev_action[:, :T].copy()
    prev[:, 25:] += 0.5  # an actuator bias from step 25: executed != predicted there, equal before
    feats = fx.batch(episodes.obs[:, :T], prev)
    res = feats["residual"]
    assert (res[:, 0] == 0.0).all() and (res > 0).any()  # exact zeros (the ties) and real residuals both occur
    det = D.FeatureThreshold("residual", "residual", threshold=0.0)
    scores, alarms = det.run(feats)
    assert not alarms[res == 0.0].any()
    assert alarms[res > 0].all()
    det.reset()
    online = [det.update({"residual": float(r)}).alarm for r in res[0]]
    assert online == [bool(r > 0) for r in res[0]]
