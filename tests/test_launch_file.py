# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""launch/salsa_monitor.launch.py without the ``launch`` packages (they do not install here): its node plan
as plain Python, a static check of what it must not do, and the demo plan with use_sim_time and a realtime sim
run as real processes (the sim's timers on the steady clock: before, nothing moved)."""
import ast
import importlib.util

import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain  # noqa: F401

LAUNCH = REPO / "launch" / "salsa_monitor.launch.py"
MODULES = {"monitor": "monitor_node", "managed_monitor": "managed_monitor_node", "sim": "sim_node",
           "controller": "controller_node"}


@pytest.fixture(scope="module")
def launch_mod():
    spec = importlib.util.spec_from_file_location("salsa_monitor_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # must not need `launch`: it is imported inside generate_launch_description
    return mod


def test_default_is_the_monitor_alone_and_managed_is_an_option(launch_mod):
    plan = launch_mod.node_plan(params_file="/p/pendulum.yaml")
    assert [(n["executable"], n["name"]) for n in plan] == [("monitor", "monitor")]
    assert plan[0]["parameters"] == ["/p/pendulum.yaml", {"use_sim_time": False}]
    managed = launch_mod.node_plan(managed="true", params_file="/p/x.yaml")
    assert [(n["executable"], n["name"]) for n in managed] == [("managed_monitor", "monitor")]  # /**/monitor keys


def test_demo_starts_sim_monitor_controller_with_sim_time_everywhere(launch_mod):
    plan = launch_mod.node_plan(mode="demo", use_sim_time="true", sim_mode="realtime", namespace="robot1")
    assert [n["executable"] for n in plan] == ["sim", "monitor", "controller"]  # the monitor before the controller
    assert all(n["namespace"] == "robot1" and {"use_sim_time": True} in n["parameters"] for n in plan)
    assert {"publish_clock": True, "mode": "realtime"} in plan[0]["parameters"]
    assert {"publish_clock": False} in launch_mod.node_plan(mode="demo")[0]["parameters"]


def test_arguments_reach_the_nodes_verbatim(launch_mod):
    path = """/data/it's "my" model; rm -rf x.npz"""
    plan = launch_mod.node_plan(mode="demo", model_file=path)
    assert [p for n in plan for p in n["parameters"] if isinstance(p, dict) and "model_file" in p] == \
        [{"model_file": path}] * 2  # monitor and controller, as given


@pytest.mark.parametrize("kw", [dict(mode="full"), dict(managed="maybe"), dict(use_sim_time="ja"),
                                dict(mode="demo", sim_mode="fast")])
def test_bad_arguments_are_one_line_errors(launch_mod, kw):
    with pytest.raises(ValueError, match=r"launch argument \w+ must") as e:
        launch_mod.node_plan(**kw)
    assert "\n" not in str(e.value)


def test_the_launch_file_leaves_discovery_alone_and_evaluates_no_expressions():
    tree = ast.parse(LAUNCH.read_text())
    doc = tree.body[0].value.value  # the module docstring may name them: it says they are left alone
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
               and n.value != doc]
    assert not {"SetEnvironmentVariable", "PythonExpression"} & names
    assert not [s for s in strings if "DISCOVERY" in s or "ROS_DOMAIN" in s]


def test_generate_launch_description_builds_where_launch_is_installed(launch_mod):
    pytest.importorskip("launch_ros")
    ld = launch_mod.generate_launch_description()
    assert {a.name for a in ld.entities if hasattr(a, "default_value")} >= {"mode", "managed", "use_sim_time"}


def _cmd(spec):
    args = []
    for p in spec["parameters"]:
        if isinstance(p, str):
            args += ["--params-file", p]
        else:
            args += [x for k, v in p.items() for x in ("-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}")]
    return node_cmd(MODULES[spec["executable"]], *args, "-r", f"__node:={spec['name']}")


@pytest.mark.ros
def test_demo_plan_with_sim_time_and_a_realtime_sim_runs(launch_mod, ros_domain, procs, harness_factory):
    from rosgraph_msgs.msg import Clock
    from salsa_msgs.msg import StabilityReport
    plan = launch_mod.node_plan(mode="demo", use_sim_time="true", sim_mode="realtime",
                                params_file=str(REPO / "config" / "pendulum.yaml"))
    h = harness_factory(ros_domain)
    clock, reps = h.collect(Clock, "/clock"), h.collect(StabilityReport, "/salsa/report")
    started = [procs(_cmd(spec), ros_domain, spec["executable"]) for spec in plan]
    # both: the params file's sim waits for the monitor and the controller (wait_for_subscribers: 2), so the
    # reports can come before this harness has matched /clock
    assert h.spin_until(lambda: len(reps) >= 20 and len(clock) >= 10, 60), [p.output()[-600:] for p in started]
    assert all(p.alive() for p in started)
    t = [r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in reps]
    assert t[-1] > t[0] and t[-1] < 1e6  # sim time (steps x dt), not the wall clock
    for p in reversed(started):
        assert p.sigint(20) == 0, p.output()
