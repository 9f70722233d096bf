# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""package.xml declares what the nodes, the runtime they load and the tools docs/own_system.md runs import.

(issue 25.7; issue 24: the tutorial's tools, onnxruntime among them.)
"""
import ast
import re
import sys
import xml.etree.ElementTree as ET

from ros_utils import REPO

#: Python module -> the rosdep key that provides it (ROS packages: their own name), as in ros/rosdistro
#: rosdep/python.yaml (662921b): mcap comes with the key mcap-ros2-support
PIP_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
            "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
            "rosbags": "python3-rosbags-pip", "gymnasium": "python3-gymnasium-pip",
            "matplotlib": "python3-matplotlib", "PIL": "python3-pil", "torch": "python3-torch",
            "stable_baselines3": "python3-stable-baselines3-pip", "onnxruntime": "python3-onnxruntime-pip",
            "tqdm": "python3-tqdm"}


def _imports(source: str) -> set:
    """Every module named by an import statement anywhere in ``source`` (also inside functions)."""
    mods = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            mods |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return mods


def _third_party(mods) -> set:
    tops = {m.split(".")[0] for m in mods}
    return {m for m in tops if m not in sys.stdlib_module_names and m not in ("salsa_ros", "__future__")}


def _third_party_imports(paths) -> set:
    return _third_party(set().union(*(_imports(p.read_text()) for p in paths)))


def _declared() -> set:
    return {e.text for e in ET.parse(REPO / "package.xml").getroot() if e.tag in ("exec_depend", "depend")}


def _module_file(name: str):
    p = REPO.joinpath(*name.split("."))
    return next((f for f in (p.with_suffix(".py"), p / "__init__.py") if f.is_file()), None)


def test_every_import_of_the_nodes_and_the_runtime_is_declared():
    code = [*(REPO / "salsa_ros" / "ros").rglob("*.py"), *(REPO / "salsa_ros" / "runtime").rglob("*.py"),
            REPO / "salsa_ros" / "tools" / "faults.py", REPO / "salsa_ros" / "tools" / "envs.py"]
    imports = _third_party_imports(code)
    assert {"rclpy", "mcap", "gymnasium", "rosbags", "matplotlib", "torch"} <= imports  # the scan sees them
    missing = sorted(m for m in imports if PIP_KEYS.get(m, m) not in _declared())
    assert not missing, f"imported but not declared in package.xml: {missing}"


def test_every_import_of_the_tools_the_tutorial_runs_is_declared():
    """The console scripts docs/own_system.md calls, every salsa_ros module they reach, its example files and
    its inline Python: each third-party module they import has its rosdep key in package.xml."""
    doc = (REPO / "docs" / "own_system.md").read_text()
    blocks = re.findall(r"^```sh\n(.*?)^```$", doc, flags=re.S | re.M)
    entries = dict(re.findall(r'"([\w-]+) = ([\w.]+):\w+"', (REPO / "setup.py").read_text()))
    words = {w for b in blocks for w in re.findall(r"(?m)(?:^|[;&|(]|\bdo\b|\bthen\b)\s*([\w-]+)", b)}
    scripts = sorted(words & set(entries))
    assert {"salsa-train", "salsa-eval", "salsa-distill", "salsa-calibrate", "salsa-analyze", "monitor",
            "controller", "sim"} <= set(scripts), scripts
    seen, todo, mods = set(), [entries[s] for s in scripts], set()
    while todo:  # every salsa_ros module reachable by import (lazy imports inside functions included)
        name = todo.pop()
        path = _module_file(name)
        if name in seen or path is None:
            continue
        seen.add(name)
        for m in _imports(path.read_text()):
            (todo.append(m) if m.startswith("salsa_ros") else mods.add(m))
    for f in (REPO / "docs" / "examples").glob("*.py"):
        mods |= _imports(f.read_text())
    for b in blocks:  # python - <<'PY' ... PY
        for src in re.findall(r"<<'PY'\n(.*?)^PY$", b, flags=re.S | re.M):
            mods |= _imports(src)
    imports = _third_party(mods)
    assert {"torch", "stable_baselines3", "onnxruntime", "tqdm", "gymnasium", "mcap"} <= imports, imports
    missing = sorted(m for m in imports if PIP_KEYS.get(m, m) not in _declared())
    assert not missing, f"imported by the tutorial's tools but not declared in package.xml: {missing}"


def test_the_license_file_is_the_one_package_xml_names():
    assert ET.parse(REPO / "package.xml").getroot().find("license").text == "Apache-2.0"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
