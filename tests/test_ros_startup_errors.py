# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Start-up problems answered in one line (issue 25.7): bad topic names, record_path without the recording
packages, a broken params file; and ``-r __node:=NAME`` keeping the params file's ``/**/monitor`` settings."""
import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = pytest.mark.ros


def _one_line_failure(p) -> str:
    assert p.wait(60) == 1, p.output()
    lines = [x for x in p.output().splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in p.output(), p.output()
    return lines[0]


@pytest.mark.parametrize("param,value,expect", [
    ("output_prefix", "bad topic!", "output_prefix 'bad topic!' is not a valid topic name: topic name must not "
                                    "contain characters other than"),
    ("observation_topic", "1bad", "observation_topic '1bad' is not a valid topic name: topic name token must not "
                                  "start with a number"),
    ("action_topic", "salsa//action", "action_topic 'salsa//action' is not a valid topic name: topic name must "
                                      "not contain repeated '/'"),
])
def test_bad_topic_names_fail_in_one_line_naming_the_parameter(ros_domain, procs, ros_model_path, param, value, expect):
    p = procs(node_cmd("monitor_node", "-p", f"model_file:={ros_model_path}", "-p", f"{param}:={value}"),
              ros_domain, "monitor")
    line = _one_line_failure(p)
    assert "cannot start" in line and expect in line, line


@pytest.mark.parametrize("module", ["monitor_node", "sim_node"])
def test_record_path_without_mcap_fails_in_one_line(ros_domain, procs, ros_model_path, tmp_path, module):
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "mcap.py").write_text("raise ImportError(\"No module named 'mcap' (hidden by the test)\")\n")
    args = ["--params-file", str(REPO / "config" / "pendulum.yaml")] if module == "sim_node" else \
        ["-p", f"model_file:={ros_model_path}"]
    p = procs(node_cmd(module, *args, "-p", f"record_path:={tmp_path / 'run.mcap'}"), ros_domain, module,
              extra_env={"PYTHONPATH": str(hide)})
    line = _one_line_failure(p)
    assert "record_path needs the mcap and mcap-ros2-support packages" in line and "hidden by the test" in line


def test_a_broken_params_file_gets_a_yaml_hint_not_the_bracket_one(ros_domain, procs, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/monitor:\n  ros__parameters:\n    kreiss_every: [1, 2\n")
    p = procs(node_cmd("monitor_node", "--params-file", str(bad)), ros_domain, "monitor")
    assert p.wait(60) == 1, p.output()
    ours = [x for x in p.output().splitlines() if "[FATAL]" in x]  # rcl logs its own "Failed to parse" line first
    assert len(ours) == 1 and "Traceback" not in p.output(), p.output()
    line = ours[0]
    assert "bad.yaml" in line and "check the file's YAML" in line and "brackets" not in line, line


def test_a_renamed_monitor_keeps_the_params_file_settings(ros_domain, procs, harness_factory):
    """``-r __node:=NAME``, which the duplicate-name error recommends, with the shipped file keyed /**/monitor."""
    p = procs(node_cmd("monitor_node", "--params-file", str(REPO / "config" / "pendulum.yaml"),
                       "-r", "__node:=pendulum_monitor", "-p", "kreiss_every:=7"), ros_domain, "monitor")
    from salsa_ros import load_model
    from salsa_ros.ros.nodes import node_params
    mid = load_model(REPO / node_params(REPO / "config" / "pendulum.yaml", "monitor")["model_file"]).model_id
    assert p.wait_for_output(f"monitoring model {mid}", 60), p.output()
    h = harness_factory(ros_domain)
    names = ["detector", "raise_threshold", "qos_reliability", "model_file"]
    want = {k: node_params(REPO / "config" / "pendulum.yaml", "monitor")[k] for k in names}
    assert want["qos_reliability"] == "reliable"  # not the built-in default: the file's value is what arrives
    # the file's values for /**/monitor; a -p for the new name wins over them
    assert h.get_parameters("pendulum_monitor", names + ["kreiss_every"]) == {**want, "kreiss_every": 7}
    assert p.sigint(20) == 0, p.output()
