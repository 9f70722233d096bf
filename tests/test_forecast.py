# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The danger forecast (salsa_ros.runtime.forecast), its detector and its place in the monitor core."""
import math
from pathlib import Path

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime import detectors as D
from salsa_ros.runtime import forecast as F
from salsa_ros.runtime.kernel import Kernel
from salsa_ros.runtime.monitor_core import StabilityMonitor
from salsa_ros.runtime.risk import RiskConfig
from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools.sim_plants import PendulumSimPlant

MODEL = "salsa_ros/models/pendulum_h3.npz"


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL)


def _obs(theta, thdot=0.0):
    return np.array([math.cos(theta), math.sin(theta), thdot])


def _kernel_with_prev(n=3, m=2, h=4, seed=3):
    """A kernel whose dynamics network sees u_{t-1}, from random float64 arrays."""
    r = np.random.default_rng(seed)
    lay = lambda dims: [(r.normal(size=(a, b)) / math.sqrt(a), r.normal(size=b) * 0.1)  # noqa: E731
                        for a, b in zip(dims[:-1], dims[1:])]
    return Kernel(lay([m, 16, h]), lay([h, 16, m]), lay([n + m, 16, h * h]), h, m, n, True,
                  np.array([-2.0, 0.0]), np.array([2.0, 3.0]), r.normal(size=n) * 0.1, 1.0 + r.uniform(size=n))


# --- the policy --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["shipped", "uses_prev"])
def test_rollout_policy_is_the_kernels_action(model, which):
    k = model.fast if which == "shipped" else _kernel_with_prev()
    r = np.random.default_rng(0)
    obs = r.normal(size=(40, k.n)) * 2.0
    prev = k.low + (k.high - k.low) * r.uniform(size=(40, k.m))
    want = k.step(obs, prev).action
    assert np.abs(F.policy_action(k, obs, prev) - want).max() < 1e-12
    pol = F.RolloutPolicy(k)
    u = pol.step_unit(obs, k.to_unit(prev))
    assert np.abs(pol.from_unit(u) - want).max() < 1e-12
    assert (np.abs(u) <= 1.0).all()


# --- the safe set ------------------------------------------------------------------------------------------
def test_safe_set_constraints_and_presets():
    ss = F.parse_safe_set("pendulum")
    assert ss.inside(np.stack([_obs(0.99), _obs(-0.99), _obs(1.01), _obs(-1.01), _obs(3.0)])).tolist() == \
        [True, True, False, False, False]
    box = F.parse_safe_set("obs[0] in [-2.4, 2.4]; obs[2] in [-inf, 0.5]")
    assert box.inside(np.array([[2.3, 9, 0.4], [2.5, 0, 0], [0, 0, 0.6], [-2.4, 0, -1e9]])).tolist() == \
        [True, False, False, True]
    lin = F.parse_safe_set(["linear(1, -1, 0) in [0, 1]"])
    assert lin.inside(np.array([[1.0, 0.5, 7.0], [0.0, 0.5, 0.0]])).tolist() == [True, False]
    assert lin.values(np.array([[1.0, 0.5, 7.0]]))[0, 0] == 0.5
    assert F.parse_safe_set("cartpole").check_dim(4).inside(np.array([0.0, 0.0, 0.2, 0.0])) and \
        not F.parse_safe_set("cartpole").inside(np.array([0.0, 0.0, 0.21, 0.0]))
    assert ss.inside(np.array([np.nan, 0.0, 0.0])) == np.False_


@pytest.mark.parametrize("text,msg", [("theta in [0, 1]", "cannot read"), ("obs[0] in [1, 0]", "low must be"),
                                      ("", "empty safe set"), ("linear(a, b) in [0, 1]", "takes numbers")])
def test_safe_set_refuses_bad_text_in_one_line(text, msg):
    with pytest.raises(ValueError, match=msg) as e:
        F.parse_safe_set(text)
    assert "\n" not in str(e.value)


def test_safe_set_refuses_an_index_past_the_observation():
    with pytest.raises(ValueError, match="does not fit a 3-component"):
        F.parse_safe_set("angle(0, 3) in [-1, 1]").check_dim(3)
    with pytest.raises(ValueError, match="does not fit a 3-component"):
        F.parse_safe_set("linear(1, 1) in [-1, 1]").check_dim(3)


# --- the plant model ---------------------------------------------------------------------------------------
def test_polynomial_plant_recovers_a_polynomial_system_and_its_noise():
    """s' = s + [0.1 s1 u, -0.05 s0^2, 0.2 u] + noise lies in the degree-3 family: fit and noise std found."""
    r = np.random.default_rng(1)
    N = 6000
    s = r.normal(size=(N, 3))
    u = r.uniform(-2, 2, size=(N, 1))
    clean = s + np.stack([0.1 * s[:, 1] * u[:, 0], -0.05 * s[:, 0] ** 2, 0.2 * u[:, 0]], axis=1)
    sigma = np.array([0.01, 0.02, 0.05])
    nxt = clean + r.normal(size=(N, 3)) * sigma
    hold = np.arange(N) >= N - 1500
    pl = F.fit_polynomial_plant(s, u, nxt, dt=0.1, degree=3, ridge=1e-8, holdout=hold)
    test = r.normal(size=(200, 3)), r.uniform(-2, 2, size=(200, 1))
    truth = test[0] + np.stack([0.1 * test[0][:, 1] * test[1][:, 0], -0.05 * test[0][:, 0] ** 2,
                                0.2 * test[1][:, 0]], axis=1)
    # the estimation error of 35 coefficients from 4500 rows is about sigma * sqrt(35 / 4500) = 0.09 sigma (rms)
    rms = np.sqrt(((pl.step(test[0].copy(), test[1]) - truth) ** 2).mean(0))
    assert (rms < 0.25 * sigma).all(), rms / sigma
    assert np.allclose(pl.noise_std, sigma, rtol=0.1)


def test_polynomial_plant_keeps_cos_sin_on_the_unit_circle_and_round_trips_its_file(tmp_path):
    r = np.random.default_rng(2)
    th = r.uniform(-3, 3, 3000)
    thd = r.uniform(-4, 4, 3000)
    u = r.uniform(-2, 2, (3000, 1))
    th1, thd1 = S.pendulum_step(th, thd, u[:, 0])
    pl = F.fit_polynomial_plant(S.pendulum_obs(th, thd), u, S.pendulum_obs(th1, thd1), dt=0.05, degree=3,
                                unit_pairs=[(0, 1)], info={"note": "test"})
    out = pl.step(S.pendulum_obs(th[:50], thd[:50]), u[:50])
    assert np.allclose(out[:, 0] ** 2 + out[:, 1] ** 2, 1.0)
    back = F.PolynomialPlant.load(pl.save(tmp_path / "p.npz"))
    assert np.array_equal(back.step(S.pendulum_obs(th[:50], thd[:50]), u[:50]), out)
    assert back.info["note"] == "test" and back.dt == 0.05 and back.unit_pairs.tolist() == [[0, 1]]


def test_plant_file_errors_are_one_line(tmp_path):
    with pytest.raises(F.PlantFileError, match="not found"):
        F.PolynomialPlant.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(F.PlantFileError, match="not a salsa_ros plant model file"):
        F.PolynomialPlant.load(tmp_path / "other.npz")
    np.savez(tmp_path / "pickled.npz", __metadata__=np.array([{"a": 1}], dtype=object), in_mean=np.zeros(4),
             in_scale=np.ones(4), W=np.zeros((35, 3)), noise_std=np.zeros(3), unit_pairs=np.zeros((0, 2)))
    with pytest.raises(F.PlantFileError) as e:
        F.PolynomialPlant.load(tmp_path / "pickled.npz")
    assert "\n" not in str(e.value)


# --- the forecast ------------------------------------------------------------------------------------------
def _fall_steps(theta0, thdot0=0.0, limit=1.0, H=100):
    """Steps until |theta| > limit with no torque, by hand from Pendulum-v1's step."""
    th, thd = theta0, thdot0
    for k in range(1, H + 1):
        th, thd = S.pendulum_step(np.array(th), np.array(thd), np.array(0.0))
        if abs(S.angle_normalize(th)) > limit:
            return k
    return H + 1


def test_forecast_with_a_dead_actuator_gives_the_falls_exit_step(model):
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=40, members=1, actuator_gain=0.0)
    want = _fall_steps(0.3)
    assert 5 < want < 40
    f = fc.forecast(_obs(0.3), [0.0])
    assert f.inside and f.exit_steps.tolist() == [want]
    assert f.time_to_exit == pytest.approx(want * 0.05) and f.exit_probability == 1.0
    short = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=want - 1, members=1, actuator_gain=0.0)
    g = short.forecast(_obs(0.3), [0.0])
    assert g.time_to_exit == math.inf and g.exit_probability == 0.0


def test_forecast_of_the_shipped_policy_upright_stays_inside_and_outside_is_nan(model):
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=40, members=1)
    f = fc.forecast(np.stack([_obs(0.05), _obs(2.5)]), np.zeros((2, 1)))
    assert f.time_to_exit[0] == math.inf and f.exit_probability[0] == 0.0 and f.inside.tolist() == [True, False]
    assert math.isnan(f.time_to_exit[1]) and math.isnan(f.exit_probability[1]) and f.exit_steps[1].tolist() == [0]


def test_forecast_members_batching_quantile_and_seed(model):
    noisy = PendulumSimPlant(noise_std=(0.0, 0.0, 0.6))
    fc = F.Forecaster(model.fast, noisy, "pendulum", horizon=30, members=12, exit_quantile=0.25, seed=5,
                      actuator_gain=0.4)
    obs = np.stack([_obs(a, v) for a, v in [(0.2, 0.5), (-0.4, -1.0), (0.6, 1.5), (0.0, 0.0)]])
    prev = np.array([[0.5], [-1.0], [1.0], [0.0]])
    many = fc.forecast(obs, prev)
    for i in range(4):
        one = fc.forecast(obs[i], prev[i])
        assert np.array_equal(one.exit_steps, many.exit_steps[i])
    steps = many.exit_steps
    assert len(set(map(tuple, steps.tolist()))) > 1  # the noise makes members differ
    for i in range(4):
        srt = np.sort(steps[i])
        k = srt[math.ceil(0.25 * 12) - 1]
        assert many.time_to_exit[i] == (k * 0.05 if k <= 30 else math.inf)
        assert many.exit_probability[i] == np.mean(steps[i] <= 30)
    again = F.Forecaster(model.fast, noisy, "pendulum", horizon=30, members=12, exit_quantile=0.25, seed=5,
                         actuator_gain=0.4).forecast(obs, prev)
    assert np.array_equal(again.exit_steps, steps)
    other = F.Forecaster(model.fast, noisy, "pendulum", horizon=30, members=12, exit_quantile=0.25, seed=6,
                         actuator_gain=0.4).forecast(obs, prev)
    assert not np.array_equal(other.exit_steps, steps)


@pytest.mark.parametrize("kw,msg", [({"horizon": 0}, "horizon"), ({"members": 0}, "members"),
                                    ({"exit_quantile": 0.0}, "exit_quantile"), ({"safe_set": "obs[5] in [0, 1]"},
                                                                                "does not fit")])
def test_forecaster_refuses_bad_settings(model, kw, msg):
    args = {"safe_set": "pendulum", **kw}
    with pytest.raises(ValueError, match=msg):
        F.Forecaster(model.fast, PendulumSimPlant(), **args)


# --- the detector ------------------------------------------------------------------------------------------
def test_danger_detector_arms_after_consecutive_steps_inside_online_equals_batch():
    nan = math.nan
    p = np.array([0.9, nan, 0.9, 0.9, 0.9, 0.2, 0.8, nan, 0.7, 0.7, 0.7, 0.7])
    det = D.DangerDetector(threshold=0.5, arm_steps=3)
    want = [0, 0, 0, 0, 0.9, 0.2, 0.8, 0, 0, 0, 0.7, 0.7]
    assert det.score_batch({"forecast_exit_probability": p}).tolist() == want
    online = [det.update({"forecast_exit_probability": float(x)}) for x in p]
    assert [s.score for s in online] == want
    assert [s.alarm for s in online] == [w > 0.5 for w in want]
    assert D.inside_run(np.array([[True, True, False, True]])).tolist() == [[1, 2, 0, 1]]


def test_the_held_rule_arms_only_once_the_forecast_has_said_safe_and_stays_armed_within_the_stay():
    nan = math.nan
    # a swing-up the forecast sees leaving (p > 0 throughout its stay), out, then caught: 0, 0, 0, later danger
    p = np.array([0.6, 0.9, 0.9, 0.7, 0.9, nan, 0.0, 0.0, 0.0, 0.9, 0.0, 0.8, nan, 0.0, 0.7])
    held = D.DangerDetector(threshold=0.5, arm_steps=3, arm="held")
    want = [0, 0, 0, 0, 0, 0, 0, 0, 0, 0.9, 0, 0.8, 0, 0, 0]  # armed from the 3rd zero, until the stay ends
    assert held.score_batch({"forecast_exit_probability": p}).tolist() == want
    online = [held.update({"forecast_exit_probability": float(x)}) for x in p]
    assert [s.score for s in online] == want and [s.alarm for s in online] == [w > 0.5 for w in want]
    inside = D.DangerDetector(threshold=0.5, arm_steps=3)  # time inside alone alarms on the swing-up
    assert inside.score_batch({"forecast_exit_probability": p})[:5].tolist() == [0, 0, 0.9, 0.7, 0.9]
    with pytest.raises(ValueError, match="arm rule"):
        D.DangerDetector(arm="latched")


def test_held_online_equals_batch_on_random_sequences():
    r = np.random.default_rng(5)
    for k in range(20):
        p = r.choice([0.0, 0.0, 0.0, 0.125, 0.5, 0.625, 1.0, math.nan], size=60)
        for rule in D.ARM_RULES:
            det = D.DangerDetector(threshold=0.5, arm_steps=int(r.integers(1, 5)), arm=rule)
            batch = det.score_batch({"forecast_exit_probability": p})
            online = [det.update({"forecast_exit_probability": float(x)}).score for x in p]
            assert np.array_equal(batch, online), (rule, k)


def test_held_arm_steps_from_nominal_is_one_more_than_the_longest_safe_run_in_a_stay_that_left():
    nan = math.nan
    p = np.full((3, 20), nan)
    p[0, 1:7] = [0, 0, 0, 0.5, 1, 1]          # left after a run of 3 zeros
    p[0, 9:20] = 0.0                           # 11 zeros to the end: never left, does not count
    p[1, 0:8] = [0, 0, 0.2, 0, 0, 0, 0, 0.9]   # left after a run of 4 zeros (with a break before)
    assert D.held_arm_steps_from_nominal(p) == 5
    assert D.held_arm_steps_from_nominal(p[2:]) == 1    # never inside
    p[1, 0:8] = 0.7                            # a stay that left with no zero: nothing to exceed there
    assert D.held_arm_steps_from_nominal(p) == 4


# --- the monitor core ---------------------------------------------------------------------------------------
def test_monitor_fills_the_forecast_fields_and_decimates(model):
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=40, members=1, actuator_gain=0.0)
    mon = StabilityMonitor(model, kreiss_every=0, forecaster=fc, forecast_every=3)
    thetas = [0.3, 0.25, 0.2, 0.15, 2.5, 0.1, 0.05]
    reports = []
    for t, th in enumerate(thetas):
        reports.append(mon.on_observation(_obs(th), 0.05 * t))
        mon.on_action([0.0], 0.05 * t)
    direct = [fc.forecast(_obs(th), [0.0]) for th in thetas]
    for i, r in enumerate(reports):
        src = direct[i - i % 3]  # computed at 0, 3, 6; held in between
        same = r.forecast_time_to_exit == src.time_to_exit
        assert same or (math.isnan(r.forecast_time_to_exit) and math.isnan(src.time_to_exit))
    assert reports[0].forecast_time_to_exit == pytest.approx(_fall_steps(0.3) * 0.05)
    assert mon.counts["forecasts"] == 3
    vals = dict(mon.status(0.4).values)
    assert float(vals["forecast_time_to_exit"]) == reports[-1].forecast_time_to_exit


def test_monitor_danger_detector_raises_on_a_forecast_fall_and_needs_a_plant(model):
    with pytest.raises(ValueError, match="needs a plant model"):
        StabilityMonitor(model, kreiss_every=0, detector="danger")
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=40, members=1, actuator_gain=0.0)
    mon = StabilityMonitor(model, RiskConfig(0.5, 0.5, 1, 5), kreiss_every=0, detector="danger", forecaster=fc)
    at_risk = []
    for t in range(D.DANGER_ARM_STEPS + 2):
        r = mon.on_observation(_obs(0.2), 0.05 * t)
        mon.on_action([0.0], 0.05 * t)
        at_risk.append(r.at_risk)
    # the dead-actuator forecast leaves the set every step; the detector is armed after DANGER_ARM_STEPS inside
    assert at_risk == [False] * (D.DANGER_ARM_STEPS - 1) + [True] * 3
    healthy = StabilityMonitor(model, RiskConfig(0.5, 0.5, 1, 5), kreiss_every=0, detector="danger",
                               forecaster=F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", 40, 1))
    prev = [0.0]
    for t in range(30):
        r = healthy.on_observation(_obs(0.05), 0.05 * t)
        assert not r.at_risk and r.forecast_exit_probability == 0.0
        healthy.on_action(r.predicted_action, 0.05 * t)
        prev = r.predicted_action
    assert prev is not None


def test_process_noise_estimate_takes_the_sensor_noise_out():
    """x' = x + 0.1 u + w (sd 0.02) seen as y = x + v (sd 0.05): the residual sd is about sqrt(0.02^2 + 2 0.05^2)
    = 0.073, the process noise alone 0.02 (errors in variables)."""
    r = np.random.default_rng(4)
    T = 20000
    u = r.uniform(-2, 2, size=(T, 1))
    x = np.cumsum(np.concatenate([[0.0], 0.1 * u[:-1, 0] + r.normal(0, 0.02, T - 1)]))
    y = (x + r.normal(0, 0.05, T))[:, None]
    follows = np.ones(T - 1, bool)
    follows[-1] = False
    pl = F.fit_polynomial_plant(y[:-1], u[:-1], y[1:], dt=1.0, degree=1, follows=follows)
    assert pl.info["residual_rms"][0] == pytest.approx(math.sqrt(0.02 ** 2 + 2 * 0.05 ** 2), rel=0.05)
    assert pl.noise_std[0] == pytest.approx(0.02, rel=0.15)
    assert pl.info["sensor_noise_std_estimate"][0] == pytest.approx(0.05, rel=0.1)
    plain = F.fit_polynomial_plant(y[:-1], u[:-1], y[1:], dt=1.0, degree=1)
    assert plain.noise_std[0] == pytest.approx(0.073, rel=0.05) and plain.info["noise"] == "residual"


def test_arm_steps_from_nominal_is_one_more_than_the_longest_stay_that_left():
    ins = np.zeros((3, 30), bool)
    ins[0, 2:9] = True      # 7 steps inside, then out: a swing-up passing through
    ins[0, 15:30] = True    # 15 steps inside to the end: settled, never left
    ins[1, 5:17] = True     # 12 inside, then out
    ins[1, 20:30] = True
    assert D.arm_steps_from_nominal(ins) == 13
    assert D.arm_steps_from_nominal(ins[2:]) == 1  # never inside (or never left): no arming needed
    assert D.arm_steps_from_nominal(np.ones((2, 10), bool)) == 1


def test_the_monitor_takes_the_arm_rule_of_the_plant_file(model, tmp_path):
    r = np.random.default_rng(2)
    th, thd, u = r.uniform(-3, 3, 3000), r.uniform(-4, 4, 3000), r.uniform(-2, 2, (3000, 1))
    th1, thd1 = S.pendulum_step(th, thd, u[:, 0])
    pl = F.fit_polynomial_plant(S.pendulum_obs(th, thd), u, S.pendulum_obs(th1, thd1), dt=0.05,
                                unit_pairs=[(0, 1)], info={"arm_steps": 4})
    fc = F.load_forecaster(model, pl.save(tmp_path / "p.npz"), "pendulum", horizon=40, members=1)
    assert fc.arm_steps == 4
    fc.set_actuator(0.0)  # a dead actuator: every forecast from upright leaves
    mon = StabilityMonitor(model, RiskConfig(0.5, 0.5, 1, 5), kreiss_every=0, detector="danger", forecaster=fc)
    flags = []
    for t in range(6):
        flags.append(mon.on_observation(_obs(0.2), 0.05 * t).at_risk)
        mon.on_action([0.0], 0.05 * t)
    assert flags == [False, False, False, True, True, True]


def test_the_monitor_takes_the_held_arm_rule_of_the_plant_file(model, tmp_path):
    r = np.random.default_rng(2)
    th, thd, u = r.uniform(-3, 3, 3000), r.uniform(-4, 4, 3000), r.uniform(-2, 2, (3000, 1))
    th1, thd1 = S.pendulum_step(th, thd, u[:, 0])
    pl = F.fit_polynomial_plant(S.pendulum_obs(th, thd), u, S.pendulum_obs(th1, thd1), dt=0.05,
                                unit_pairs=[(0, 1)], info={"arm_steps": 4, "arm_rule": "held"})
    fc = F.load_forecaster(model, pl.save(tmp_path / "p.npz"), "pendulum", horizon=40, members=1)
    assert (fc.arm_steps, fc.arm_rule) == (4, "held")
    fc.set_actuator(0.0)  # a dead actuator from the start: the forecast never says safe, so it never arms
    mon = StabilityMonitor(model, RiskConfig(0.5, 0.5, 1, 5), kreiss_every=0, detector="danger", forecaster=fc)
    flags = []
    for t in range(8):
        rep = mon.on_observation(_obs(0.2), 0.05 * t)
        flags.append(rep.at_risk)
        assert rep.forecast_exit_probability == 1.0
        mon.on_action([0.0], 0.05 * t)
    assert flags == [False] * 8


def test_danger_residual_alarms_on_either_channel_online_equals_batch():
    nan = math.nan
    p = np.array([0.9, 0.9, 0.9, 0.9, 0.2, 0.2, nan, 0.2, 0.6])
    res = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3e-6, 0.0, 0.0, 0.0])
    det = D.DangerResidualDetector(p_threshold=0.5, r_threshold=1e-6, arm_steps=3)
    want = [0, 0, 1.8, 1.8, 0.4, 3.0, 0, 0, 0]  # armed from the third step inside; residual 3x its threshold
    assert np.allclose(det.score_batch({"forecast_exit_probability": p, "residual": res}), want)
    online = [det.update({"forecast_exit_probability": float(a), "residual": float(b)}) for a, b in zip(p, res)]
    assert np.allclose([s.score for s in online], want)
    assert [s.alarm for s in online] == [w > 1.0 for w in want]
    det.reset()
    assert det.update({"forecast_exit_probability": 0.9, "residual": 0.0}).score == 0.0  # the arm count restarts


def test_a_stand_in_previous_action_does_not_raise_the_residual_channel(model):
    """A lost a_{t-1} (prev_action_mismatch) makes the residual compare the wrong actions: not an actuator fault."""
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=25, members=1)

    def run(drop=None, gain=1.0):
        mon = StabilityMonitor(model, RiskConfig(1.0, 1.0, 1, 5), kreiss_every=0, detector="danger_residual",
                               forecaster=fc)
        th, thd, flags = 0.05, 0.0, []
        for t in range(30):
            r = mon.on_observation(_obs(th, thd), 0.05 * t, (0, t))
            flags.append(r.at_risk)
            a = np.clip(gain * r.predicted_action, -2, 2)
            if t != drop:
                mon.on_action(a, 0.05 * t, (0, t))
            th, thd = S.pendulum_step(np.array(th), np.array(thd), np.array(a[0]))
        return mon, flags
    mon, flags = run()
    assert not any(flags) and mon.counts["prev_action_mismatch"] == 0
    mon, flags = run(drop=10)
    assert mon.counts["prev_action_mismatch"] == 1 and not any(flags)
    assert mon.detector.unpaired_residuals == 2  # the step evaluated with the stand-in and the one after
    mon, flags = run(gain=0.5)  # an actuator fault: the residual channel raises at once
    assert flags[1] and mon.counts["prev_action_mismatch"] == 0


def test_a_step_never_evaluated_does_not_raise_the_residual_channel(model):
    """s_t lost (never evaluated): at t + 1 the residual would compare a_t with the prediction of step t - 1."""
    fc = F.Forecaster(model.fast, PendulumSimPlant(), "pendulum", horizon=25, members=1)
    mon = StabilityMonitor(model, RiskConfig(1.0, 1.0, 1, 5), kreiss_every=0, detector="danger_residual",
                           forecaster=fc)
    th, thd, flags = 0.6, 1.0, []  # still moving: consecutive actions differ
    for t in range(30):
        prev = np.asarray(mon._prev if t else model.reset_action, dtype=float)
        a = model.fast.step(_obs(th, thd)[None], prev[None]).action[0]
        if t != 12:  # observation 12 is lost on the way; its action is executed (and arrives) all the same
            flags.append(mon.on_observation(_obs(th, thd), 0.05 * t, (0, t)).at_risk)
        mon.on_action(a, 0.05 * t, (0, t))
        th, thd = S.pendulum_step(np.array(th), np.array(thd), np.array(a[0]))
    assert not any(flags) and mon.detector.unpaired_residuals == 1


def test_a_shipped_plant_resolves_from_any_working_directory(tmp_path, monkeypatch):
    """config/pendulum.yaml names salsa_ros/models/plants/pendulum_h3_sim.npz; from a colcon install's working
    directory that relative path does not exist and the shipped file is used, as for model_file."""
    from salsa_ros.runtime.forecast import PolynomialPlant, resolve_plant_path
    from salsa_ros.runtime.model_file import SHIPPED_MODELS_DIR
    monkeypatch.chdir(tmp_path)
    want = SHIPPED_MODELS_DIR / "plants" / "pendulum_h3_sim.npz"
    assert resolve_plant_path("salsa_ros/models/plants/pendulum_h3_sim.npz") == want
    assert resolve_plant_path("pendulum_h3_sim.npz") == want
    assert resolve_plant_path("elsewhere/pendulum_h3_sim.npz") == Path("elsewhere/pendulum_h3_sim.npz")  # no switch
    assert PolynomialPlant.load("salsa_ros/models/plants/pendulum_h3_sim.npz").W.shape[0] > 0


# --- the plant fit under sensor noise and the grey-box correction (issue 27, plant b) ------------------------
@pytest.fixture(scope="module")
def nominal_fit(model):
    """LS and IV plants fitted on 60 nominal Pendulum episodes of the harm benchmark's protocol (sensor noise)."""
    from salsa_ros.tools import harm_scenarios as HS
    ep = HS.simulate_family("nominal", model, 8_800_000 + np.arange(60))
    N, T = ep.obs.shape[:2]
    follows = np.ones((N, T - 1), bool)
    follows[:, -1] = False
    args = (ep.obs[:, :-1].reshape(-1, 3), ep.action[:, :-1].reshape(-1, 1), ep.obs[:, 1:].reshape(-1, 3), S.DT, 3)
    ls = F.fit_polynomial_plant(*args, 1e-4, [(0, 1)], follows=follows.ravel())
    iv = F.fit_polynomial_plant(*args, 1e-3, [(0, 1)], follows=follows.ravel(), fit="iv")
    return ls, iv


def test_the_iv_fit_learns_the_actuator_that_least_squares_gets_wrong(nominal_fit):
    from salsa_ros.tools import harm_scenarios as HS
    ls, iv = nominal_fit
    r = np.random.default_rng(1)  # states and torques of balancing and of a fall in progress
    th, thd, a = r.uniform(-0.8, 0.8, 400), r.uniform(-2.0, 2.0, 400), r.uniform(-2.0, 2.0, 400)
    o = S.pendulum_obs(th, thd)
    true = HS.plant_step(th, thd, a)[1]
    err = {k: np.sqrt(((p.step(o, a[:, None])[:, 2] - true) ** 2).mean()) for k, p in (("ls", ls), ("iv", iv))}
    assert err["iv"] < 0.5 * err["ls"], err
    assert iv.info["fit"] == "iv" and ls.info["fit"] == "ls"
    with pytest.raises(ValueError, match="needs follows"):
        F.fit_polynomial_plant(o, a[:, None], o, S.DT, 1, fit="iv")


def test_usable_transitions_leave_out_repeated_readings():
    o = np.array([[0.0, 1, 0], [1, 1, 0], [1, 1, 0], [2, 1, 0], [3, 1, 0], [np.nan, 1, 0], [5, 1, 0], [6, 1, 0]])
    # 0->1 ok; 1->2 repeats; 2->3 starts from a repeat; 3->4 ok; 4->5, 5->6 non-finite; 6->7 ok
    assert F.usable_transitions(o).tolist() == [True, False, False, True, False, False, True]


def test_greybox_plant_is_the_base_without_params_and_the_input_correction_with_them():
    r = np.random.default_rng(4)
    W = r.normal(size=(len(F._monomials(4, 1)), 3)) * 0.1  # degree 1: linear in the action, so exact
    base = F.PolynomialPlant(1, np.zeros(4), np.ones(4), W, np.zeros(3), 3, 1, 0.05)
    gp = F.GreyBoxPlant(base)
    o, a = r.normal(size=(30, 3)), r.normal(size=(30, 1))
    prm = np.stack([r.uniform(-0.6, 0.3, 30), r.uniform(-1, 1, 30)], axis=1)
    assert np.array_equal(gp.step(o, a), base.step(o, a))
    assert np.abs(gp.step(o, a, prm) - base.step(o, (1 + prm[:, :1]) * a + prm[:, 1:])).max() < 1e-9
    r_, X = gp.regressors(o, a, base.step(o, (1 + prm[:, :1]) * a + prm[:, 1:]))
    assert np.abs((X @ prm[:, :, None])[:, :, 0] - r_).max() < 1e-9  # the residual is linear in (g, c)


def test_greybox_identifies_a_heavier_pendulum_and_stays_near_nominal_without_change(model, nominal_fit):
    from salsa_ros.tools import harm_scenarios as HS
    gp = F.GreyBoxPlant(nominal_fit[1])
    ident = F.GreyBoxIdentifier(gp, 40, 2.0)
    T = np.arange(S.N_STEPS)
    for fam, seeds in (("nominal", 8_900_000 + np.arange(8)), ("mass_2_5", 8_910_000 + np.arange(8))):
        ep = HS.simulate_family(fam, model, seeds)
        theta, L = F.identify_batch(ident, ep.obs, ep.prev_action)
        t0 = np.where(ep.t_onset >= 0, ep.t_onset, np.maximum(ep.t_arm, 0))[:, None] + 40
        end = np.where(ep.failed, ep.t_fail, S.N_STEPS)[:, None]
        rows = (T[None] >= t0) & (T[None] < end - 1)
        assert rows.sum() > 200
        # one-step prediction of the next observation's theta_dot with the estimate at t (from steps <= t)
        o, a, o1 = ep.obs[:, :-1][rows[:, :-1]], ep.action[:, :-1][rows[:, :-1]], ep.obs[:, 1:][rows[:, :-1]]
        e_nom = np.sqrt(((gp.step(o, a)[:, 2] - o1[:, 2]) ** 2).mean())
        e_gb = np.sqrt(((gp.step(o, a, theta[:, :-1][rows[:, :-1]])[:, 2] - o1[:, 2]) ** 2).mean())
        if fam == "nominal":
            # nothing to correct: the correction costs nothing, and the uncertainty fed to the members is the
            # size of the estimate's own scatter over nominal steps (within a factor 2 per parameter)
            assert e_gb < 1.05 * e_nom, (e_gb, e_nom)
            ratio = np.median(np.sqrt((L[rows] ** 2).sum(-1)), axis=0) / theta[rows].std(axis=0)
            assert ((ratio > 0.5) & (ratio < 2.0)).all(), ratio
        else:  # g -> 1/2.5 - 1: the corrected plant predicts the heavier pendulum's steps better
            assert e_gb < 0.9 * e_nom, (e_gb, e_nom)


def test_the_monitor_runs_the_greybox_forecast_as_the_batch_path(model, nominal_fit, tmp_path):
    from salsa_ros.tools import harm_benchmark as HB
    from salsa_ros.tools import harm_scenarios as HS
    path = nominal_fit[1].save(tmp_path / "iv.npz")
    gb = F.load_forecaster(model, path, "pendulum", 25, 8, greybox_window=40)
    assert isinstance(gb, F.GreyBoxForecaster)
    ep = HS.simulate_family("freeze_3of5", model, [11, 12])
    want = HB.forecast_scores(gb, ep, np.zeros(2, int))
    theta, L = gb.batch_inputs(ep.obs, ep.prev_action)  # the estimates the forecast uses (the rules applied)
    mon = StabilityMonitor(model, kreiss_every=0, detector="danger", forecaster=gb)
    for i in range(2):
        mon.on_episode_reset()  # the identification is the episode's: a second episode starts from the prior
        for t in range(S.N_STEPS):
            r = mon.on_observation(ep.obs[i, t], 0.05 * t)
            mon.on_action(ep.action[i, t], 0.05 * t)
            got = r.forecast_exit_probability
            assert got == want[i, t] or (math.isnan(got) and math.isnan(want[i, t])), (i, t)
            assert np.abs(gb.last_estimate[0] - theta[i, t]).max() < 1e-9
    vals = dict(mon.status(1.0).values)
    assert [float(v) for v in vals["forecast_greybox_estimate"].split()] == pytest.approx(theta[1, -1], abs=1e-3)
    assert int(vals["forecast_greybox_skipped"]) == gb.identifier.skipped > 100  # frozen readings left out
    # a transition the monitor cannot vouch for (a stand-in previous action) is left out and counted
    ident = F.GreyBoxIdentifier(F.GreyBoxPlant(nominal_fit[1]), 40, 2.0)
    for t in range(5):
        ident.observe(ep.obs[0, t], ep.prev_action[0, t], follows=t != 3)
    assert ident.skipped == 1 and len(ident._G) == 3
    with pytest.raises(ValueError, match="forecast_greybox_window"):
        F.load_forecaster(model, path, "pendulum", greybox_window=-1)


def test_greybox_rules_settled_window_and_explained_error():
    """The forecast uses the grey-box estimate only once its window lies in the safe set and the estimate explains
    half of the window's one-step error; a sensing delay (which it cannot model) keeps it off, a heavier pendulum
    (which it models) on; online and batch agree on which steps use it."""
    from salsa_ros.tools import harm_scenarios as HS
    model = load_model("salsa_ros/models/pendulum_prev_h3.npz")
    gb = F.load_forecaster(model, "salsa_ros/models/plants/pendulum_prev_h3_iv.npz", "pendulum", 25, 8,
                           greybox_window=40)
    used = {}
    for fam in ("nominal", "delay_2", "mass_2_5"):
        ep = HS.simulate_family(fam, model, 8_950_000 + np.arange(6))
        theta, L = gb.batch_inputs(ep.obs, ep.prev_action)
        raw, _, share = F.identify_batch(gb.identifier, ep.obs, ep.prev_action, explained=True)
        on = (L != 0).any(axis=(-1, -2))
        run = D.inside_run(gb.safe_set.inside(ep.obs))
        assert not on[run < 41].any()                               # never before 41 steps inside
        assert (on == ((run >= 41) & (share >= F.GREYBOX_MIN_EXPLAINED))).all()
        assert np.array_equal(theta[on], raw[on]) and not theta[~on].any()
        T = np.arange(S.N_STEPS)[None]
        after = (T >= np.where(ep.t_onset >= 0, ep.t_onset, 150)[:, None] + 41) \
            & (T < np.where(ep.failed, ep.t_fail, S.N_STEPS)[:, None]) & (run >= 41)
        used[fam] = on[after].mean()
        if fam == "mass_2_5":  # online, step by step, the same steps
            gb.reset()
            for t in range(S.N_STEPS):
                gb.observe(ep.obs[0, t], ep.prev_action[0, t])
                th, _ = gb.current()
                assert bool(th.any()) == bool(on[0, t]), t
                if on[0, t]:
                    assert np.abs(th - theta[0, t]).max() < 1e-9
    assert used["delay_2"] <= 0.05 and used["nominal"] <= 0.05, used
    assert used["mass_2_5"] >= 0.5, used
