# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The package's layout by lifecycle: runtime/ imports neither tools/ nor ros/ (nor torch, gymnasium, rclpy),
and every entry point of setup.py resolves to a function."""
import ast
import importlib
import re
import subprocess
import sys

import pytest

from ros_utils import REPO

RUNTIME = sorted((REPO / "salsa_ros" / "runtime").rglob("*.py"))
FORBIDDEN = ("salsa_ros.tools", "salsa_ros.ros", "torch", "gymnasium", "stable_baselines3", "rclpy")


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import (the layout uses absolute ones)"
            yield node.lineno, node.module or ""


@pytest.mark.parametrize("path", RUNTIME, ids=lambda p: str(p.relative_to(REPO)))
def test_runtime_module_imports_no_tools_ros_or_torch(path):
    third = ("torch", "gymnasium", "stable_baselines3", "rclpy")
    bad = [(ln, m) for ln, m in _imports(path) if m.split(".")[0] in third or m.startswith(FORBIDDEN[:2])]
    # model_file reads legacy .pt files through torch, imported lazily, only when asked to
    allowed = {("model_file.py", "torch")}
    bad = [(ln, m) for ln, m in bad if (path.name, m) not in allowed]
    assert not bad, f"{path.relative_to(REPO)} imports {bad}"


def test_importing_the_whole_runtime_loads_no_torch_gym_or_ros():
    mods = [".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__") for p in RUNTIME]
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'gymnasium', 'stable_baselines3', "
            "'rclpy') or m.startswith(('salsa_ros.tools', 'salsa_ros.ros'))]\nprint(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_the_monitor_path_loads_no_scipy():
    """Model loading and per-step evaluation with the shipped detector use numpy alone (lean-runtime issue).

    scipy (26 MB, 0.24 s to import here) is for the Kreiss constant, Floquet and fitting: a worker
    process or thread imports it, the monitor's own path must not.
    """
    code = ("import sys\nfrom salsa_ros import load_model\n"
            "from salsa_ros.runtime.monitor_core import StabilityMonitor\n"
            "m = load_model('salsa_ros/models/pendulum_h3.npz')\n"
            "mon = StabilityMonitor(m, kreiss_every=0, detector='salsa')\n"
            "r = mon.on_observation([1.0, 0.0, 0.0], 0.0)\nassert r.spectral_radius > 0, r\n"
            "mon.on_action([0.1], 0.0)\nmon.on_observation([0.9, 0.1, 0.2], 0.05)\n"
            "print(sorted({k.split('.')[0] for k in sys.modules} & {'scipy', 'torch'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_every_entry_point_resolves():
    text = (REPO / "setup.py").read_text()
    points = re.findall(r'"([\w-]+) = ([\w.]+):(\w+)"', text)
    assert {n for n, _, _ in points} >= {"monitor", "managed_monitor", "sim", "controller", "salsa-train",
                                         "salsa-eval", "salsa-distill", "salsa-benchmark", "salsa-analyze",
                                         "salsa-convert-model"}
    for name, mod, fn in points:
        assert callable(getattr(importlib.import_module(mod), fn)), name


def _module_graph():
    """Every salsa_ros module and the salsa_ros modules it imports, function-level imports included."""
    mods = {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted((REPO / "salsa_ros").rglob("*.py"))}
    graph = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                cands = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                cands = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            # the top-level package only re-exports public names (model_file reads its __version__)
            deps |= {c for c in cands if c in mods and c not in (name, "salsa_ros")}
        graph[name] = deps
    return graph


def _cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles_between_modules():
    """tools/evaluate.py and tools/train.py imported each other (inside functions); none may."""
    graph = _module_graph()
    assert "salsa_ros.tools.checkpoints" in graph["salsa_ros.tools.evaluate"]
    assert _cycles(graph) == []
