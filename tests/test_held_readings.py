# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Held sensor readings in the danger forecast (salsa_ros.runtime.held_readings, forecast.HeldReadingForecaster)."""
import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime import forecast as F
from salsa_ros.runtime import held_readings as HR
from salsa_ros.tools import harm_scenarios as HS
from salsa_ros.tools.sim_plants import PendulumSimPlant

MODEL = "salsa_ros/models/pendulum_prev_h3.npz"
PLANT = "salsa_ros/models/plants/pendulum_prev_h3_sim.npz"


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL)


def test_fresh_flags_mark_repeats_and_non_finite_readings():
    o = np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.5], [np.nan, 0.0], [1.0, 2.5], [1.0, 2.5]])
    assert HR.fresh_flags(o).tolist() == [True, False, True, False, True, False]
    assert HR.last_fresh_index(HR.fresh_flags(o)).tolist() == [0, 0, 2, 2, 4, 4]


def test_replay_continues_a_pattern_whose_period_divides_the_window():
    f = np.array([(t % 5) == 0 for t in range(60)])     # refreshed 1 of 5 (held 4 of 5)
    hist = HR.pattern_history(f, 20)
    assert hist.shape == (60, 20)
    assert all(hist[t, :19 - t].all() and hist[t, 19 - t:].tolist() == f[:t + 1].tolist() for t in range(19))
    for t in range(20, 35):
        assert HR.replay(hist[t], 25).tolist() == [((t + k) % 5) == 0 for k in range(1, 26)]
    assert HR.replay(np.ones(20, bool), 25).all()
    # a period that does not divide the window continues in phase (held 2 of 3, held 4 of 7)
    for period, held in ((3, 2), (7, 4)):
        g = np.array([(t % period) < period - held for t in range(80)])
        hg = HR.pattern_history(g, 20)
        for t in range(30, 50):
            assert HR.pattern_period(hg[t]) == period
            assert HR.replay(hg[t], 25).tolist() == g[t + 1:t + 26].tolist(), (period, t)
    r = np.random.default_rng(5).random(20) < 0.5                 # no period: the window, cyclically
    assert HR.pattern_period(r) == 20 and HR.replay(r, 25).tolist() == r[np.arange(25) % 20].tolist()


def test_dead_reckoning_rolls_the_last_fresh_reading_with_the_executed_actions():
    sim = PendulumSimPlant()
    r = np.random.default_rng(3)
    T = 12
    s = [np.array([np.cos(0.2), np.sin(0.2), 0.5])]
    acts = r.uniform(-2, 2, (T, 1))
    for t in range(T - 1):
        s.append(sim.step(s[-1][None], acts[t][None])[0])
    s = np.array(s)
    seen = s.copy()
    seen[4:9] = s[3]                                     # held from step 4 to 8, fresh again at 9
    prev = np.concatenate([np.zeros((1, 1)), acts[:-1]])  # row t: the action applied after reading t - 1
    est = HR.dead_reckon(seen[None], prev[None], sim.step)[0]
    assert np.array_equal(est[:4], seen[:4]) and np.array_equal(est[9:], seen[9:])
    assert np.allclose(est[4:9], s[4:9], atol=1e-12)     # the true plant: the true states, exactly
    tr = HR.HoldTracker(20)
    for t in range(T):
        tr.observe(seen[t], prev[t])
        ctx = tr.context(sim.step)
        assert np.allclose(ctx.start, est[t], atol=1e-12)
        assert ctx.history[-1] == (t < 4 or t >= 9)
    assert tr.held == 5
    with pytest.raises(ValueError, match="hold window"):
        HR.HoldTracker(0)


def test_a_long_freeze_costs_one_plant_step_per_context_and_the_same_numbers():
    """A sensor frozen for 300 steps: the dead reckoning goes on from the last context, equal to the batch roll."""
    sim = PendulumSimPlant()
    calls = []

    def step(s, a):
        calls.append(len(s))
        return sim.step(s, a)

    r = np.random.default_rng(4)
    T = 305
    seen = np.tile(np.array([np.cos(0.1), np.sin(0.1), 0.2]), (T, 1))
    seen[:5] += r.normal(0, 0.01, (5, 3))                      # fresh, then the reading of step 4 held
    seen[5:] = seen[4]
    prev = r.uniform(-0.2, 0.2, (T, 1))
    want = HR.dead_reckon(seen[None], prev[None], sim.step)[0]
    tr = HR.HoldTracker(20)
    for t in range(T):
        tr.observe(seen[t], prev[t])
        assert tr.clear == (t < 5)
        assert np.array_equal(tr.context(step).start, want[t]), t
    assert len(calls) == T - 5                                 # one step per held reading, not one per (t, lag)
    n = len(calls)
    assert np.array_equal(tr.context(step, None).start, want[-1]) and len(calls) == n  # again: nothing to roll


def test_a_sensor_frozen_for_good_keeps_bounded_memory_and_the_same_numbers():
    """Past HOLD_MEMORY held readings the tracker keeps the state reached, not every action: same numbers."""
    sim = PendulumSimPlant()
    r = np.random.default_rng(6)
    T = 2 * HR.HOLD_MEMORY + 300
    seen = np.tile(np.array([np.cos(0.05), np.sin(0.05), 0.0]), (T, 1))
    seen[:3] += r.normal(0, 0.01, (3, 3))
    seen[3:] = seen[2]                                          # frozen from step 3 on, for good
    prev = r.uniform(-0.05, 0.05, (T, 1))
    want = HR.dead_reckon(seen[None], prev[None], sim.step)[0]
    tr = HR.HoldTracker(20)
    most = 0
    for t in range(T):
        tr.observe(seen[t], prev[t])
        assert np.array_equal(tr.context(sim.step).start, want[t]), t
        most = max(most, tr.kept)
    assert tr.held == T - 3
    assert most == HR.HOLD_MEMORY                               # rebased each time it passed the bound
    tr.observe(seen[-1] + 0.01, prev[-1])                       # a fresh reading: nothing held to roll
    assert tr.kept == 0 and np.array_equal(tr.context(sim.step).start, seen[-1] + 0.01)


@pytest.mark.parametrize("grey", [0, 40])
def test_held_reading_forecast_is_the_plain_one_without_holds_and_online_equals_batch(model, grey):
    plant = F.PolynomialPlant.load(PLANT)
    base = F.Forecaster(model.fast, F.GreyBoxPlant(plant) if grey else plant, "pendulum", 25, 8)
    inner = F.GreyBoxForecaster(base, grey) if grey else base
    fc = F.HeldReadingForecaster(inner, 20)
    nom = HS.simulate_family("nominal", model, [21])
    rows = fc.batch_inputs(nom.obs, nom.prev_action)
    got = fc.forecast_batch(nom.obs[0], nom.prev_action[0], *[x[0] for x in rows]).exit_steps
    plain = (inner.forecast_batch(nom.obs[0], nom.prev_action[0], *[x[0] for x in rows[:-2]]) if grey
             else inner.forecast(nom.obs[0], nom.prev_action[0])).exit_steps
    assert np.array_equal(got, plain)                    # no held reading: the plain forecast, to the bit
    frz = HS.simulate_family("freeze_4of5", model, [22])
    rows = fc.batch_inputs(frz.obs, frz.prev_action)
    batch = fc.forecast_batch(frz.obs[0], frz.prev_action[0], *[x[0] for x in rows]).exit_steps
    fc.reset()
    online = []
    for t in range(frz.obs.shape[1]):
        fc.observe(frz.obs[0, t], frz.prev_action[0, t])
        online.append(fc.forecast(frz.obs[0, t], frz.prev_action[0, t]).exit_steps)
    assert np.array_equal(np.array(online), batch)
    assert fc.tracker.held > 100 and fc.safe_set is base.safe_set and fc.horizon == 25


def test_the_forecast_policy_reads_held_values_on_the_replayed_pattern(model):
    """One member, the simulator as plant: the forecast equals a hand roll whose policy reads a held value."""
    sim = PendulumSimPlant()
    fc = F.Forecaster(model.fast, sim, "angle(0, 1) in [-0.6, 0.6]", 25, 1)
    o = np.array([np.cos(0.25), np.sin(0.25), 0.8])              # the held reading the controller acts on
    start = sim.step(o[None], np.array([[0.3]]))[0]              # the state one step on
    prev = np.array([0.3])
    hist = np.array([(k % 4) == 3 for k in range(20)])           # refreshed 1 of 4, at the current step
    got = fc.forecast(o, prev, hold=HR.HoldContext(start, hist)).exit_steps[0]
    # by hand: the policy reads o until a step the pattern refreshes, then the state of that step
    fresh = HR.replay(hist, 25)
    s, seen, a_prev, first = start.copy(), o.copy(), prev.copy(), 26
    for k in range(1, 26):
        a = F.policy_action(model.fast, seen[None], a_prev[None])[0]
        s = sim.step(s[None], a[None])[0]
        if abs(np.arctan2(s[1], s[0])) > 0.6:
            first = k
            break
        if fresh[k - 1]:
            seen = s.copy()
        a_prev = a
    assert got == first
    plain = fc.forecast(o, prev).exit_steps[0]                   # the fresh-reading roll differs here
    assert first <= 25 and plain != first
    outside = fc.forecast(o, prev, hold=HR.HoldContext(np.array([np.cos(0.9), np.sin(0.9), 0.0]), hist))
    assert outside.exit_probability[()] == 1.0 and outside.exit_steps[0] == 0 and outside.inside[()]


@pytest.mark.parametrize("grey", [0, 40])
def test_the_monitor_runs_the_held_reading_forecast_as_the_batch_path(model, grey):
    """load_forecaster(hold_window=20) in the monitor core, observation by observation: the benchmark's numbers."""
    import math

    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.tools import ew_scenarios as S
    from salsa_ros.tools import harm_benchmark as HB
    fc = F.load_forecaster(model, PLANT, "pendulum", 25, 8, greybox_window=grey, hold_window=20)
    assert isinstance(fc, F.HeldReadingForecaster) and fc.grey == bool(grey)
    ep = HS.simulate_family("freeze_2of3", model, [31, 32])
    want = HB.forecast_scores(fc, ep, np.zeros(2, int))
    mon = StabilityMonitor(model, kreiss_every=0, detector="danger", forecaster=fc)
    for i in range(2):
        mon.on_episode_reset()  # the held-reading state is the episode's, as the identification is
        for t in range(S.N_STEPS):
            r = mon.on_observation(ep.obs[i, t], 0.05 * t)
            mon.on_action(ep.action[i, t], 0.05 * t)
            got = r.forecast_exit_probability
            assert got == want[i, t] or (math.isnan(got) and math.isnan(want[i, t])), (i, t)
    assert fc.tracker.held > 100 and np.nanmax(want) > 0  # held readings, and members that leave
    vals = dict(mon.status(1.0).values)
    assert int(vals["forecast_held_readings"]) == fc.tracker.held == int((~HR.fresh_flags(ep.obs[1])).sum())
    assert ("forecast_greybox_estimate" in vals) == bool(grey)
    with pytest.raises(ValueError, match="forecast_hold_window"):
        F.load_forecaster(model, PLANT, "pendulum", hold_window=-1)
