# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The chatter readout (issue 26): share of sign reversals of Δa, report.chatter and its diagnostics WARN."""
import math

import numpy as np
import pytest
import yaml

from salsa_ros import load_model
from salsa_ros.runtime.chatter import ChatterWindow, sign_reversal_share
from salsa_ros.runtime.monitor_core import WARN, StabilityMonitor


def test_share_is_one_for_alternation_and_zero_for_constant_ramp_and_jitter():
    t = np.arange(12, dtype=float)[:, None]
    assert sign_reversal_share((-1.0) ** t) == 1.0
    assert sign_reversal_share(np.ones((12, 1))) == 0.0
    assert sign_reversal_share(0.3 * t) == 0.0
    jitter = 1e-3 * (-1.0) ** t
    assert sign_reversal_share(jitter, deadband=0.01) == 0.0 and sign_reversal_share(jitter) == 1.0
    # up then down: one reversal in 9 opportunities (11 actions); a step without change between breaks a pair
    assert sign_reversal_share(np.r_[0:6, 4:-1:-1][:, None].astype(float)) == pytest.approx(1 / 9)
    assert sign_reversal_share(np.r_[0:6, 5:-1:-1][:, None].astype(float)) == 0.0


def test_share_is_batched_and_takes_the_worst_dimension():
    t = np.arange(6, dtype=float)
    a = np.stack([np.stack([t, (-1.0) ** t], -1), np.stack([t, t], -1)])  # (2 runs, 6 steps, 2 dims)
    np.testing.assert_array_equal(sign_reversal_share(a), [1.0, 0.0])
    with pytest.raises(ValueError, match="W \\+ 2"):
        sign_reversal_share(np.zeros((2, 1)))


def test_window_matches_the_batch_formula_step_by_step():
    rng = np.random.default_rng(0)
    t = np.arange(200)[:, None]
    a = np.cumsum(rng.normal(size=(200, 2)), 0) * 0.1 + 0.2 * (-1.0) ** t * (t > 100)
    w = ChatterWindow(2, window=15, deadband=[0.05, 0.1])
    got = [w.push(x) for x in a]
    assert all(math.isnan(v) for v in got[:16]) and not math.isnan(got[16])
    for t in range(16, 200):
        assert got[t] == pytest.approx(sign_reversal_share(a[t - 16:t + 1], deadband=np.array([0.05, 0.1])))
    w.reset()
    assert math.isnan(w.push(a[0])) and math.isnan(w.value)
    with pytest.raises(ValueError, match="chatter_window"):
        ChatterWindow(1, window=0)


def _feed(mon, ep, episode):
    """Pass one recorded episode through the monitor as the node would (s_t, then a_t); return the reports."""
    reports = []
    for t in range(ep["length"]):
        reports.append(mon.on_observation(ep["observations"][t], float(t) * 0.05, tag=(episode, t)))
        mon.on_action(ep["actions"][t], float(t) * 0.05, tag=(episode, t))
    return reports


def _alternating_episode(n=60, amp=1.0):
    obs = np.tile([1.0, 0.0, 0.0], (n + 1, 1))
    acts = (amp * (-1.0) ** np.arange(n))[:, None]
    return {"length": n, "observations": obs, "actions": acts}


def test_report_chatter_fills_warns_and_restarts_with_each_episode():
    model = load_model("salsa_ros/models/pendulum_h3.npz")
    mon = StabilityMonitor(model, kreiss_every=0, chatter_window=10, chatter_warn=0.75, chatter_deadband=0.1)
    reps = _feed(mon, _alternating_episode(), episode=1)
    ch = np.array([r.chatter for r in reps])
    # report t pairs s_t with a_{t-1} (a_{-1}: the reset action, 0 N·m): the first change a_0 - a_{-1} is seen at
    # t = 1, the first pair at t = 2, the tenth (a full window) at t = 11
    assert np.isnan(ch[:11]).all() and (ch[11:] == 1.0).all()
    h = mon.status(3.0)
    assert h.level == WARN and "chatter" in h.message and dict(h.values)["chatter"] == "1.0"
    assert mon.counts["chatter_raised"] == 1
    # a new episode starts the window afresh: NaN again, no WARN from it
    r = mon.on_observation([1.0, 0.0, 0.0], 3.05, tag=(2, 0))
    assert math.isnan(r.chatter) and "chatter" not in mon.status(3.1).message
    # same stream, warn off (the default): the figure is there, the WARN is not
    off = StabilityMonitor(model, kreiss_every=0, chatter_window=10)
    reps = _feed(off, _alternating_episode(), episode=1)
    assert reps[-1].chatter == 1.0 and "chatter" not in off.status(3.0).message and off.counts["chatter_raised"] == 0
    # an alternation inside the deadband (0.1 of the 2 N·m half-range) is not chatter
    small = StabilityMonitor(model, kreiss_every=0, chatter_window=10, chatter_warn=0.75, chatter_deadband=0.1)
    reps = _feed(small, _alternating_episode(amp=0.09), episode=1)
    assert reps[-1].chatter == 0.0 and "chatter" not in small.status(3.0).message


@pytest.mark.parametrize("kw, match", [({"chatter_warn": 1.5}, "chatter_warn"), ({"chatter_deadband": -1}, "deadband"),
                                       ({"chatter_window": 0}, "chatter_window")])
def test_bad_chatter_settings_are_one_line_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        StabilityMonitor(load_model("salsa_ros/models/pendulum_h3.npz"), **kw)


def _monitor_params():
    return yaml.safe_load(open("config/pendulum.yaml"))["/**/monitor"]["ros__parameters"]


def test_shipped_setting_flags_todays_model_and_not_the_smooth_one_on_held_out_seeds():
    # Criteria fixed before this ran (results/pendulum_smooth/selection_rule.txt): held-out seeds 3000-3019,
    # whole nominal episodes; today's TD3 model warns in >= 18 of 20, the SALSA-SAC model in 0 of 20.
    from salsa_ros.tools.envs import make_env
    from salsa_ros.tools.evaluate import run_episode
    p = _monitor_params()
    flagged = {}
    for name in ("pendulum_h3.npz", "pendulum_sac_h3.npz"):
        model = load_model(f"salsa_ros/models/{name}")
        env = make_env("salsa/Pendulum-v0")
        mon = StabilityMonitor(model, kreiss_every=0, action_diagnostics=False, chatter_window=p["chatter_window"],
                               chatter_warn=p["chatter_warn"], chatter_deadband=p["chatter_deadband"])
        n = 0
        for seed in range(3000, 3020):
            reps = _feed(mon, run_episode(model, env, seed), episode=seed)
            n += any(r.chatter > mon.chatter_warn for r in reps)
        flagged[name] = n
    assert flagged["pendulum_h3.npz"] >= 18, flagged
    assert flagged["pendulum_sac_h3.npz"] == 0, flagged


def test_analyze_chatter_figure_is_the_monitors_readout(tmp_path, capsys):
    from salsa_ros.tools.analyze import analyze_run, main
    from salsa_ros.tools.envs import make_env
    from salsa_ros.tools.evaluate import run_episode
    model = load_model("salsa_ros/models/pendulum_h3.npz")
    env = make_env("salsa/Pendulum-v0")
    eps = [run_episode(model, env, s) for s in (3100, 3101)]  # two episodes in one run: the window restarts
    mon = StabilityMonitor(model, kreiss_every=0, action_diagnostics=False, chatter_window=40, chatter_warn=0.75,
                           chatter_deadband=0.1)
    expect = np.array([r.chatter for i, ep in enumerate(eps) for r in _feed(mon, ep, episode=i)])
    run = {"obs": np.concatenate([ep["observations"][:-1] for ep in eps]),
           "action": np.concatenate([ep["actions"] for ep in eps]),
           "episode": np.repeat([0, 1], [ep["length"] for ep in eps]), "dt": np.float64(0.05)}
    np.savez(tmp_path / "run.npz", **run)
    analyze_run("salsa_ros/models/pendulum_h3.npz", tmp_path / "run.npz", tmp_path, figures=["chatter"],
                chatter_warn=0.75)
    got = np.load(tmp_path / "chatter.npz")["chatter"]
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expect))
    np.testing.assert_allclose(got[~np.isnan(got)], expect[~np.isnan(expect)], rtol=0, atol=0)
    s = yaml.safe_load((tmp_path / "summary.json").read_text())
    assert s["chatter_max"] == 1.0 and s["chatter_fraction_over_warn"] == pytest.approx(np.mean(expect > 0.75))
    assert main(["salsa_ros/models/pendulum_h3.npz", str(tmp_path / "run.npz"), "-o", str(tmp_path / "x"),
                 "--figures", "chatter", "--chatter-window", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chatter_window" in err[0]
