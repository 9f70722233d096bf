# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

from salsa_ros.tools.faults import (FaultInjector, FaultSchedule, parse_intervals, parse_obs_hold,
                                    parse_param_changes)


def test_parse_forms():
    assert parse_intervals("120:160, 300:310") == [(120, 160), (300, 310)]
    assert parse_intervals("") == []
    assert parse_param_changes("g=15.0@100; m=1.5@150") == [(100, {"g": 15.0}), (150, {"m": 1.5})]
    s = FaultSchedule.from_strings(zero_action="5:7", episodes="1,3")
    assert s.zero_action == [(5, 7)] and s.episodes == [1, 3]


@pytest.mark.parametrize("bad", ["5", "a:b", "7:5", "-1:3"])
def test_bad_intervals_rejected(bad):
    with pytest.raises(ValueError, match="zero_action"):
        FaultSchedule.from_strings(zero_action=bad)


@pytest.mark.parametrize("bad", ["g=1", "g@3", "1x=2@3", "g=nan@3"])
def test_bad_param_changes_rejected(bad):
    with pytest.raises(ValueError, match="param_changes"):
        FaultSchedule.from_strings(param_changes=bad)


def test_bad_scalars_rejected():
    with pytest.raises(ValueError, match="obs_noise_std"):
        FaultSchedule(obs_noise_std=-1)
    with pytest.raises(ValueError, match="action_gain"):
        FaultSchedule(action_gain=[float("inf")])
    with pytest.raises(ValueError, match="episodes"):
        FaultSchedule.from_strings(episodes="x")


def test_zero_action_interval_is_half_open():
    inj = FaultInjector(FaultSchedule(zero_action=[(3, 5)]))
    inj.start_episode(0)
    out = [float(inj.action([1.5], k)[0]) for k in range(7)]
    assert out == [1.5, 1.5, 1.5, 0.0, 0.0, 1.5, 1.5]
    assert [inj.zeroed(k) for k in (2, 3, 4, 5)] == [False, True, True, False]


def test_gain_bias_and_episode_filter():
    inj = FaultInjector(FaultSchedule(action_gain=[0.5, 2.0], action_bias=[0.1], episodes=[1]))
    inj.start_episode(0)
    np.testing.assert_array_equal(inj.action([1.0, 1.0], 0), [1.0, 1.0])
    inj.start_episode(1)
    np.testing.assert_allclose(inj.action([1.0, 1.0], 0), [0.6, 2.1])
    with pytest.raises(ValueError, match="action_gain"):
        inj.action([1.0, 1.0, 1.0], 0)


def test_param_changes_at_their_step_only():
    inj = FaultInjector(FaultSchedule(param_changes=[(10, {"g": 15.0}), (10, {"m": 2.0}), (20, {"g": 5.0})]))
    inj.start_episode(0)
    assert inj.changes(9) == {}
    assert inj.changes(10) == {"g": 15.0, "m": 2.0}
    assert inj.changes(20) == {"g": 5.0}


def test_observation_noise_is_seeded_per_episode():
    sched = FaultSchedule(obs_noise_std=0.1)
    a, b = FaultInjector(sched, seed=7), FaultInjector(sched, seed=7)
    a.start_episode(2)
    b.start_episode(2)
    xa = [a.observation(np.zeros(3), k) for k in range(5)]
    xb = [b.observation(np.zeros(3), k) for k in range(5)]
    np.testing.assert_array_equal(xa, xb)
    assert np.std(np.concatenate(xa)) > 0.0
    b.start_episode(3)
    assert not np.array_equal(b.observation(np.zeros(3), 0), xa[0])


def test_empty_schedule_is_identity():
    s = FaultSchedule()
    assert s.empty and s.describe() == "no faults"
    inj = FaultInjector(s)
    np.testing.assert_array_equal(inj.action([0.3], 0), [0.3])
    np.testing.assert_array_equal(inj.observation([1.0, 2.0], 0), [1.0, 2.0])
    assert "zero action [1,2)" in FaultSchedule(zero_action=[(1, 2)], episodes=[4]).describe()


def test_obs_hold_string_form():
    assert parse_obs_hold("4/5@100") == (4, 5, 100)
    assert parse_obs_hold(" ") is None
    s = FaultSchedule.from_strings(obs_hold="3/5@100", episodes="2")
    assert s.obs_hold == (3, 5, 100) and s.episodes == [2] and not s.empty
    assert "obs held 3 of every 5 steps from step 100" in s.describe()
    assert FaultSchedule(obs_hold=(0, 5, 0)).empty  # held 0 of 5: every reading fresh


@pytest.mark.parametrize("bad", ["4/5", "4@100", "a/5@1", "5/5@0", "6/5@0", "-1/5@0", "1/5@-3", "1/0@0"])
def test_bad_obs_hold_rejected(bad):
    with pytest.raises(ValueError, match="obs_hold"):
        FaultSchedule.from_strings(obs_hold=bad)


def test_obs_hold_pattern_is_the_freeze_families():
    # harm_scenarios' freeze: fresh iff (step - start) % period < period - held
    four = FaultSchedule(obs_hold=(4, 5, 100))
    assert [four.held_at(k) for k in range(98, 112)] == [False, False, False, True, True, True, True,
                                                         False, True, True, True, True, False, True]
    three = FaultSchedule(obs_hold=(3, 5, 100))
    assert [three.held_at(k) for k in range(100, 107)] == [False, False, True, True, True, False, False]


def test_held_reading_repeats_the_published_one_bit_for_bit_after_the_noise():
    plain = FaultInjector(FaultSchedule(obs_noise_std=0.1), seed=3)
    hold = FaultInjector(FaultSchedule(obs_noise_std=0.1, obs_hold=(2, 3, 2)), seed=3)
    plain.start_episode(1)
    hold.start_episode(1)
    p = [plain.observation(np.full(2, float(k)), k) for k in range(7)]
    h = [hold.observation(np.full(2, float(k)), k) for k in range(7)]
    for k in (0, 1, 2, 5):  # fresh: the noisy reading of the run without holds (noise drawn at held steps too)
        np.testing.assert_array_equal(h[k], p[k])
    for k in (3, 4):  # held: step 2's published reading, noise included
        assert h[k].tobytes() == p[2].tobytes()
    assert h[6].tobytes() == p[5].tobytes()
    assert not np.array_equal(p[3], p[2])


def test_held_value_is_reset_per_episode_and_episode_filter_applies():
    inj = FaultInjector(FaultSchedule(obs_hold=(1, 2, 0), episodes=[0, 1]))
    inj.start_episode(0)
    assert [float(inj.observation([float(k)], k)[0]) for k in range(4)] == [0.0, 0.0, 2.0, 2.0]
    inj.start_episode(1)  # a held step before any reading of this episode: fresh, never episode 0's value
    np.testing.assert_array_equal(inj.observation([7.0], 1), [7.0])
    inj.start_episode(2)  # not in episodes: no holds
    assert [float(inj.observation([float(k)], k)[0]) for k in range(4)] == [0.0, 1.0, 2.0, 3.0]
