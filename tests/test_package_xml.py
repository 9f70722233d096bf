# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""package.xml declares what the nodes and the runtime they load import (issue 25.7)."""
import ast
import sys
import xml.etree.ElementTree as ET

from ros_utils import REPO

#: Python module -> the rosdep key that provides it (ROS packages: their own name)
PIP_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
            "mcap": "python3-mcap-pip", "mcap_ros2": "python3-mcap-ros2-support-pip",
            "rosbags": "python3-rosbags-pip", "gymnasium": "python3-gymnasium-pip",
            "matplotlib": "python3-matplotlib"}
UNDECLARED = {"torch"}  # runtime/model_file.py reads legacy .pt files through it, only when asked to


def _third_party_imports(paths) -> set:
    mods = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                mods |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods.add(node.module.split(".")[0])
    return {m for m in mods if m not in sys.stdlib_module_names and m not in ("salsa_ros", "__future__")}


def test_every_import_of_the_nodes_and_the_runtime_is_declared():
    deps = {e.text for e in ET.parse(REPO / "package.xml").getroot() if e.tag in ("exec_depend", "depend")}
    code = [*(REPO / "salsa_ros" / "ros").rglob("*.py"), *(REPO / "salsa_ros" / "runtime").rglob("*.py"),
            REPO / "salsa_ros" / "tools" / "faults.py", REPO / "salsa_ros" / "tools" / "envs.py"]
    imports = _third_party_imports(code) - UNDECLARED
    assert {"rclpy", "mcap", "gymnasium", "rosbags", "matplotlib"} <= imports  # the scan sees them
    missing = sorted(m for m in imports if PIP_KEYS.get(m, m) not in deps)
    assert not missing, f"imported but not declared in package.xml: {missing}"


def test_the_license_file_is_the_one_package_xml_names():
    assert ET.parse(REPO / "package.xml").getroot().find("license").text == "Apache-2.0"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
