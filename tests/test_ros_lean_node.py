# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The running monitor node (shipped configuration) has no torch in any of its processes, and reports."""
import os
from pathlib import Path

import pytest

from ros_utils import Harness, child_env, node_cmd, procs, ros_domain, wait_until  # noqa: F401

pytestmark = pytest.mark.ros


def _maps(pid):
    with open(f"/proc/{pid}/maps") as fh:
        return fh.read()


def _children(pid):
    import subprocess
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def test_shipped_monitor_runs_without_torch(procs, ros_domain):
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    from salsa_ros.runtime.kernel import compiled_available
    from std_msgs.msg import Float64MultiArray
    mon = procs(node_cmd("monitor_node", "--params-file", "config/pendulum.yaml"), ros_domain, "monitor")
    h = Harness(ros_domain)
    try:
        reports = h.collect(StabilityReport, "/salsa/report")
        diag = h.collect(DiagnosticArray, "/diagnostics")
        pub = h.publisher(Float64MultiArray, "/salsa/observation")
        assert h.wait_for_subscribers(pub, 1, timeout=60), mon.output()
        ok = h.spin_until(lambda: (pub.publish(Float64MultiArray(data=[1.0, 0.0, 0.0])) or bool(reports)), 30)
        assert ok, mon.output()
        n = len(diag)
        assert h.spin_until(lambda: len(diag) > n, 10)
        values = {kv.key: kv.value for kv in diag[-1].status[0].values}
        on = compiled_available() and os.environ.get("SALSA_ROS_KERNEL", "c") != "numpy"
        # the compiled step takes networks that see s_t alone; the shipped pendulum_prev_h3.npz's also sees a_{t-1}
        from salsa_ros import load_model
        from salsa_ros.ros.nodes import node_params
        shipped = load_model(Path(__file__).resolve().parents[1] / node_params(
            Path(__file__).resolve().parents[1] / "config" / "pendulum.yaml", "monitor")["model_file"])
        assert values["kernel_backend"] == ("c" if on and not shipped.fast.uses_prev else "numpy")
        assert values["kreiss_executor"] == "thread"  # auto: the first Kreiss constant went to a thread
        kids = _children(mon.pid)
        assert kids == [], kids  # and no second process at this rate
        with open(f"/proc/{mon.pid}/status") as f:  # issue 29's target for the shipped configuration
            rss_mb = next(int(x.split()[1]) for x in f if x.startswith("VmRSS:")) / 1024
        assert rss_mb <= 100.0, f"monitor RSS {rss_mb:.1f} MB"
        for pid in [mon.pid] + kids:
            maps = _maps(pid)
            assert "torch" not in maps, f"process {pid} maps torch"
            assert "numpy" in maps  # the check reads the right thing
        assert reports[0].model_id and reports[0].spectral_radius > 0
    finally:
        h.close()


def test_kreiss_thread_mode_is_one_process_with_kreiss_values(procs, ros_domain):
    """kreiss_executor:=thread: no child process, and the reports still carry Kreiss constants of I + A_t."""
    import numpy as np

    from salsa_msgs.msg import StabilityReport
    from salsa_ros import load_model
    from salsa_ros.runtime.stability import kreiss_constant
    from std_msgs.msg import Float64MultiArray
    model = load_model(Path(__file__).resolve().parents[1] / "salsa_ros" / "models" / "pendulum_h3.npz")
    mon = procs(node_cmd("monitor_node", "--params-file", "config/pendulum_h3.yaml", "-p", "kreiss_executor:=thread",
                         "-p", "kreiss_every:=2"), ros_domain, "monitor")  # pendulum_h3's: A_t from s_t alone
    h = Harness(ros_domain)
    try:
        reports = h.collect(StabilityReport, "/salsa/report")
        pub = h.publisher(Float64MultiArray, "/salsa/observation")
        assert h.wait_for_subscribers(pub, 1, timeout=60), mon.output()
        obs = [[np.cos(t), np.sin(t), 0.5 * t] for t in (0.1, 0.4, 0.9, 1.6)]
        for o in obs:
            n = len(reports)
            pub.publish(Float64MultiArray(data=o))
            assert h.spin_until(lambda: len(reports) > n, 30), mon.output()
        assert _children(mon.pid) == []
        assert "scipy" in _maps(mon.pid)  # the thread computes in this process
        for i, r in enumerate(reports):
            if i % 2 == 0:  # kreiss_every 2: evaluations 1, 3 carry one
                M = np.eye(3) + model.fast.dynamics(np.asarray(obs[i]))
                assert r.kreiss == pytest.approx(kreiss_constant(M), rel=1e-9), i
            else:
                assert np.isnan(r.kreiss), i
    finally:
        h.close()


def test_sigterm_under_load_exits_cleanly(procs, ros_domain):
    """SIGTERM while observations stream in at about 1 kHz: exit code 0, no traceback, worker gone."""
    import signal
    import time

    from std_msgs.msg import Float64MultiArray
    mon = procs(node_cmd("monitor_node", "--params-file", "config/pendulum.yaml"), ros_domain, "monitor")
    h = Harness(ros_domain)
    try:
        pub = h.publisher(Float64MultiArray, "/salsa/observation", depth=100)
        assert h.wait_for_subscribers(pub, 1, timeout=60), mon.output()
        kids = []
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            pub.publish(Float64MultiArray(data=[1.0, 0.0, 0.1]))
            time.sleep(0.001)
            kids = kids or _children(mon.pid)
        mon.proc.send_signal(signal.SIGTERM)
        code = mon.wait(15)
        assert code == 0, mon.output()
        assert "Traceback" not in mon.output()
        for k in kids:  # the Kreiss worker went with it
            assert wait_until(lambda: not _alive(k), 5), f"worker {k} still running"
    finally:
        h.close()


def _alive(pid):
    import os
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False
