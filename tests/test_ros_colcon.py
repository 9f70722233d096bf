# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The README's colcon build in a fresh workspace builds salsa_msgs and salsa_ros.

The installed executables run as `ros2 run` would.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ros_utils import REPO, child_env, harness_factory, procs, ros_domain, ros_model_path  # noqa: F401

pytestmark = [pytest.mark.ros, pytest.mark.slow]

VENV = Path(sys.prefix)
COLCON = VENV / "bin" / "colcon"


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip("colcon is not installed in this venv")
    ws = tmp_path_factory.mktemp("colcon_ws")
    # The README's lines: a clone of the repository in src/salsa_ros, then its `colcon build` line verbatim
    # (committed files only, as a user's clone would have).
    r = subprocess.run(["git", "clone", "-q", str(REPO), str(ws / "src" / "salsa_ros")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    line = next(x.strip() for x in (REPO / "README.md").read_text().splitlines()
                if x.strip().startswith("colcon build"))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               PATH=f"{VENV / 'bin'}:{os.environ['PATH']}", VIRTUAL_ENV=str(VENV))
    cmd = [str(COLCON), *line.split()[1:], "--event-handlers", "console_direct-",
           "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"]
    r = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=900)  # 400 s: too short at load 26
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return ws / "install"


def _ros_env(install: Path, domain_id: int) -> dict:
    """What `source install/setup.bash` gives, for the two packages built here."""
    site = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    pkgs = [install / "salsa_ros", install / "salsa_msgs"]
    extra = {
        "AMENT_PREFIX_PATH": ":".join([str(p) for p in pkgs] + [str(VENV)]),
        "PYTHONPATH": ":".join(str(p / site) for p in pkgs),
        "LD_LIBRARY_PATH": ":".join([str(install / "salsa_msgs" / "lib")] +
                                    [p for p in os.environ.get("LD_LIBRARY_PATH", "").split(":") if p]),
    }
    return child_env(domain_id, extra)


def test_ros2_run_equivalent_starts_installed_nodes(install, ros_domain, procs, harness_factory, ros_model_path,
                                                    tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64
    env = _ros_env(install, ros_domain)
    # what `ros2 run salsa_ros <exe>` resolves, in a process that sees the install like a sourced shell
    probe = ("from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
             "print(get_package_prefix('salsa_ros')); print(get_package_share_directory('salsa_ros'))")
    r = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    prefix, share = (Path(x) for x in r.stdout.split())
    assert prefix == install / "salsa_ros"
    assert (share / "package.xml").exists() and (share / "config" / "pendulum.yaml").exists()
    exes = {name: prefix / "lib" / "salsa_ros" / name for name in ("monitor", "managed_monitor", "sim", "controller")}
    for name, exe in exes.items():
        assert exe.exists() and os.access(exe, os.X_OK), f"{name}: {exe} missing"
    # the installed package is what runs, not the source tree
    r = subprocess.run([sys.executable, "-c", "import salsa_ros; print(salsa_ros.__file__)"], env=env,
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert str(install) in r.stdout, r.stdout + r.stderr
    # colcon built the compiled kernel step into the install (setup.py's optional extension) where a compiler is
    import shutil
    r = subprocess.run([sys.executable, "-c", "from salsa_ros.runtime import kernel; print(kernel.compiled_available(),"
                        " kernel.__file__)"], env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0 and str(install) in r.stdout, r.stdout + r.stderr
    if shutil.which("cc") or shutil.which("gcc"):
        assert r.stdout.split()[0] == "True", r.stdout

    h = harness_factory(ros_domain)
    rho = h.collect(Float64, "/salsa/spectral_radius")
    diag = h.collect(DiagnosticArray, "/diagnostics")
    from std_msgs.msg import Float64MultiArray
    h.collect(Float64MultiArray, "/salsa/observation")  # the sim waits for this match too (below)
    params = str(share / "config" / "pendulum.yaml")
    # No model_file override: the parameter file's repo-relative salsa_ros/models/pendulum_prev_h3.npz does
    # not exist in cwd, so it must resolve to the installed shipped model, and the monitor's calibrated
    # detector must find its calibration_file and forecast_plant in the install.
    started = []

    def start(name, *extra):
        cmd = [str(exes[name]), "--ros-args", "--params-file", params, *extra]
        started.append(procs(cmd, ros_domain, name, extra_env={k: env[k] for k in
                                                               ("AMENT_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH")},
                             cwd=tmp_path))
        return started[-1]
    mon, ctl = start("monitor"), start("controller")
    assert h.spin_until(lambda: len(diag) > 0, 60), mon.output()
    # the sim last, once the others are in the graph: its lockstep episode is shorter than discovery can be
    node = h.node
    assert h.spin_until(lambda: node.count_subscribers("/salsa/observation") >= 3
                        and node.count_publishers("/salsa/action") >= 1
                        and node.count_publishers("/salsa/spectral_radius") >= 1, 60), mon.output() + ctl.output()
    h.spin_for(0.5)
    sim = start("sim", "-p", "max_episodes:=2", "-p", "wait_for_subscribers:=3")
    assert h.spin_until(lambda: not sim.alive(), 120), sim.output() + ctl.output()
    assert sim.wait(5) == 0, sim.output()
    h.spin_for(0.3)
    assert len(rho) >= 30, (len(rho), mon.output())  # it publishes (a loaded test process may miss some)
    from salsa_ros import load_model
    from salsa_ros.ros.nodes import node_params
    mon_params = node_params(params, "monitor")
    shipped = load_model(REPO / mon_params["model_file"]).model_id  # the file's model, found in the install
    want = mon_params["detector"]  # the file's, as shipped
    assert f"monitoring model {shipped}" in mon.output() and f"detector {want}" in mon.output(), mon.output()
    for p in (mon, ctl):
        assert p.sigint(20) == 0, p.output()
        assert "Traceback" not in p.output()
