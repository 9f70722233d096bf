# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The multi monitor (one process, many robots): three robots, each a real sim + controller under its own
namespace, watched by one multi_monitor node; each robot's reports equal a single StabilityMonitor's on that
robot's own observations and executed actions (recorded from the topics, replayed here in step order)."""
import math

import numpy as np
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros

PARAMS = str(REPO / "config" / "pendulum.yaml")
MODEL = REPO / "salsa_ros" / "models" / "pendulum_h3.npz"
ROBOTS = ("r1", "r2", "r3")
# the calibrated 'salsa' detector of config/early_warning.yaml, without the danger forecast (3 forecasts per
# step would only slow the test down; the forecast is per robot in Python, as in the single monitor)
MON = {"detector": "salsa", "raise_threshold": 0.7148, "clear_threshold": 0.7148, "raise_steps": 1,
       "clear_steps": 5, "kreiss_every": 20, "action_diagnostics": True}


def _reference(obs, act):
    """A single monitor fed one robot's messages in step order: {(episode, step): Report}."""
    from salsa_ros import load_model
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.risk import RiskConfig
    mon = StabilityMonitor(load_model(MODEL), RiskConfig(MON["raise_threshold"], MON["clear_threshold"],
                                                         MON["raise_steps"], MON["clear_steps"]),
                           kreiss_every=MON["kreiss_every"], detector=MON["detector"], chatter_window=40,
                           chatter_deadband=0.1, chatter_warn=0.75)
    return _replay(mon, obs, act)


def _replay(mon, obs, act):
    """Feed a single monitor one robot's recorded messages in step order: {(episode, step): Report}."""
    out = {}
    for tag in sorted(obs):
        out[tag] = mon.on_observation(obs[tag], 0.0, tag)
        if tag in act:
            mon.on_action(act[tag], 0.0, tag)
    return out


def _collect_robots(h, robots):
    """Record each robot's observations, executed actions and reports: three dicts {ns: list of messages}."""
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    obs, act, reps = {}, {}, {}
    for ns in robots:
        obs[ns] = h.collect(Float64MultiArray, f"/{ns}/salsa/observation", key=f"{ns}/obs")
        act[ns] = h.collect(Float64MultiArray, f"/{ns}/salsa/executed_action", key=f"{ns}/act")
        reps[ns] = h.collect(StabilityReport, f"/{ns}/salsa/report", key=f"{ns}/rep")
    return obs, act, reps


def _by_tag(msgs) -> dict:
    """{(episode, step): data} of step-tagged Float64MultiArray messages."""
    from salsa_ros.runtime.monitor_core import parse_tag
    return {parse_tag(m.layout.dim[0].label): np.array(m.data) for m in msgs if m.layout.dim}


def test_three_robots_in_one_multi_monitor_each_equal_a_single_monitor(ros_domain, procs, harness_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    h = harness_factory(ros_domain)
    obs, act, reps = _collect_robots(h, ROBOTS)
    diags = h.collect(DiagnosticArray, "/diagnostics")
    sets = [x for k, v in MON.items() for x in ("-p", f"{k}:={v}")]
    mon = procs(node_cmd("multi_monitor_node", "-p", f"model_file:={MODEL}", "-p", f"robots:=[{', '.join(ROBOTS)}]",
                         "-p", "action_topic:=salsa/executed_action", "-p", "qos_reliability:=reliable",
                         "-p", "qos_depth:=1000", "-p", "chatter_warn:=0.75", "-p", "min_batch:=1",
                         # the reference pairs every s_t with its a_(t-1); on a loaded machine a reliable message can
                         # come seconds late (a retransmission), and after the node's default 0.5 s the monitor
                         # rightly evaluates with the latest action (CI, r3 step 100: exactly the a_98 result)
                         "-p", "pair_timeout:=30.0", *sets),
                ros_domain, "multi")
    started = {}
    for ns in ROBOTS:
        started[ns] = procs(node_cmd("controller_node", "--params-file", PARAMS, "-r", f"__ns:=/{ns}"), ros_domain,
                            f"ctl_{ns}")
    node = h.node
    assert h.spin_until(lambda: all(node.count_subscribers(f"/{ns}/salsa/observation") >= 2
                                    and node.count_publishers(f"/{ns}/salsa/report") >= 1 for ns in ROBOTS), 90), \
        mon.output()
    h.spin_for(1.0)
    sims = {ns: procs(node_cmd("sim_node", "--params-file", PARAMS, "-r", f"__ns:=/{ns}", "-p", "max_episodes:=1",
                               "-p", f"seed:={20 + i}", "-p", "wait_for_subscribers:=3"), ros_domain, f"sim_{ns}")
            for i, ns in enumerate(ROBOTS)}
    assert h.spin_until(lambda: not any(p.alive() for p in sims.values()), 180), mon.output()
    h.spin_until(lambda: all(len(reps[ns]) >= len(obs[ns]) and len(act[ns]) >= len(obs[ns]) for ns in ROBOTS), 20)
    h.spin_for(1.5)  # a diagnostics tick after the last report
    checked = {}
    for ns in ROBOTS:
        o, a = _by_tag(obs[ns]), _by_tag(act[ns])
        # the replay pairs s_t with the recorded a_(e, t-1): an action the recorder lost (a loaded harness, the sim
        # gone before acknowledging it) would make the reference, not the monitor, wrong
        assert set(a) == set(o), (ns, sorted(set(o) - set(a))[:5])
        ref = _reference(o, a)
        assert len(reps[ns]) == len(o) >= 150, (ns, len(reps[ns]), len(o))  # every observation evaluated
        n = 0
        for r in reps[ns]:
            want = ref[(r.episode, r.step)]
            assert r.spectral_radius == pytest.approx(want.spectral_radius, rel=1e-9), (ns, r.step)
            assert r.risk_score == pytest.approx(want.risk_score, rel=1e-9, abs=1e-12), (ns, r.step)
            assert r.at_risk == want.at_risk and r.regime == want.regime, (ns, r.step)
            np.testing.assert_allclose(r.predicted_action, want.predicted_action, rtol=1e-9)
            assert math.isnan(r.chatter) == math.isnan(want.chatter)
            if not math.isnan(want.kreiss) and not math.isnan(r.kreiss):
                assert r.kreiss == pytest.approx(want.kreiss, rel=1e-9)
            n += 1
        checked[ns] = (n, ref)
    # the robots' runs differ (seeds 20, 21, 22): a report of another robot would not have matched
    firsts = [checked[ns][1][min(checked[ns][1])].spectral_radius for ns in ROBOTS]
    assert len({round(x, 9) for x in firsts}) == 3
    # diagnostics: one status per robot with its own counters, and the fleet's batching figures
    last = {s.name: {kv.key: kv.value for kv in s.values} for d in diags[-3:] for s in d.status}
    for ns in ROBOTS:
        name = next(k for k in last if k.endswith(f"/{ns}: SALSA stability"))
        assert int(last[name]["observations_accepted"]) == len(reps[ns])
        assert int(last[name]["prev_action_mismatch"]) == 0  # every s_t waited for its own a_(t-1)
        # taken in the callback = evaluated + re-published copies (the sim repeats s_t while it waits for a_t)
        assert int(last[name]["observations_taken"]) == len(reps[ns]) + int(last[name]["duplicates"])
        assert last[name]["robot"] == ns
    fleet = next(v for k, v in last.items() if k.endswith(": SALSA fleet"))
    # min_batch 1: every evaluation that did not wait for its a_{t-1} (those are evaluated when it comes) went
    # through the shared pass; most did
    assert sum(len(reps[ns]) for ns in ROBOTS) >= int(fleet["rows"]) >= 0.5 * sum(len(reps[ns]) for ns in ROBOTS)
    assert int(fleet["rows_one_by_one"]) == 0
    assert int(fleet["batches"]) <= int(fleet["rows"])
    assert int(fleet["robots"]) == 3
    for p in (mon, *started.values()):
        assert p.sigint(20) == 0, p.output()


def _shipped_reference(obs, act):
    """A single monitor built from config/pendulum.yaml's monitor section as the monitor node builds it
    (its detector, calibration, danger forecast with its hold window), fed one robot's messages in step order."""
    from salsa_ros import load_model
    from salsa_ros.runtime.forecast import load_forecaster
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.params_file import node_params
    from salsa_ros.runtime.risk import RiskConfig
    mp = node_params(PARAMS, "monitor")
    model = load_model(REPO / mp["model_file"])
    fc = load_forecaster(model, REPO / mp["forecast_plant"], mp["forecast_safe_set"], mp["forecast_horizon"],
                         mp["forecast_members"], greybox_window=mp.get("forecast_greybox_window", 0),
                         hold_window=mp.get("forecast_hold_window", 0))
    mon = StabilityMonitor(model, RiskConfig(mp["raise_threshold"], mp["clear_threshold"], mp["raise_steps"],
                                             mp["clear_steps"]),
                           kreiss_every=mp["kreiss_every"], detector=mp["detector"],
                           calibration_file=str(REPO / mp["calibration_file"]), forecaster=fc,
                           forecast_every=mp["forecast_every"], chatter_window=mp["chatter_window"],
                           chatter_deadband=mp["chatter_deadband"], chatter_warn=mp["chatter_warn"])
    return _replay(mon, obs, act)


def _same(x, y) -> bool:
    return (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-9, abs=1e-12)


def test_multi_monitor_runs_the_shipped_parameter_file_with_its_danger_forecast(ros_domain, procs, harness_factory):
    """`multi_monitor --params-file config/pendulum.yaml` takes the file's monitor section, its danger forecast
    included (until 2026-12-21 it stopped at start on the undeclared forecast_greybox_window), and each robot's
    forecast and alarm equal a single monitor's built from the same file."""
    robots = ("r1", "r2")
    h = harness_factory(ros_domain)
    obs, act, reps = _collect_robots(h, robots)
    mon = procs(node_cmd("multi_monitor_node", "--params-file", PARAMS, "-p", f"robots:=[{', '.join(robots)}]",
                         "-p", "min_batch:=1", "-p", "pair_timeout:=30.0"), ros_domain, "multi_shipped")
    ctl = [procs(node_cmd("controller_node", "--params-file", PARAMS, "-r", f"__ns:=/{ns}"), ros_domain, f"ctl_{ns}")
           for ns in robots]
    node = h.node
    assert h.spin_until(lambda: all(node.count_subscribers(f"/{ns}/salsa/observation") >= 2
                                    and node.count_publishers(f"/{ns}/salsa/report") >= 1 for ns in robots), 90), \
        mon.output()
    h.spin_for(1.0)
    sims = [procs(node_cmd("sim_node", "--params-file", PARAMS, "-r", f"__ns:=/{ns}", "-p", "max_episodes:=1",
                           "-p", f"seed:={40 + i}", "-p", "wait_for_subscribers:=3"), ros_domain, f"sim_{ns}")
            for i, ns in enumerate(robots)]
    assert h.spin_until(lambda: not any(p.alive() for p in sims), 240), mon.output()
    h.spin_until(lambda: all(len(reps[ns]) >= len(obs[ns]) and len(act[ns]) >= len(obs[ns]) for ns in robots), 30)
    for ns in robots:
        o, a = _by_tag(obs[ns]), _by_tag(act[ns])
        assert set(a) == set(o), (ns, sorted(set(o) - set(a))[:5])
        ref = _shipped_reference(o, a)
        assert len(reps[ns]) == len(o) >= 150, (ns, len(reps[ns]), len(o))
        forecasts = 0
        for r in reps[ns]:
            want = ref[(r.episode, r.step)]
            assert _same(r.forecast_exit_probability, want.forecast_exit_probability), (ns, r.step)
            assert _same(r.forecast_time_to_exit, want.forecast_time_to_exit), (ns, r.step)
            assert _same(r.risk_score, want.risk_score), (ns, r.step)
            assert r.at_risk == want.at_risk, (ns, r.step)
            forecasts += not math.isnan(r.forecast_exit_probability)
        # the swing-up starts outside the safe set (no forecast there: NaN); upright, every step is forecast
        assert 50 <= forecasts < len(reps[ns]), (ns, forecasts, len(reps[ns]))
    for p in (mon, *ctl):
        assert p.sigint(20) == 0, p.output()
