# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""`python -m salsa_ros.ros.demo` (what `make demo` runs), in lockstep with its default episodes and fault:
the shipped nodes exchange stamped messages, the fault episode raises the alarm before the pendulum falls,
and the summary names what happened. The episodes, seed and fault are the demo's defaults, fixed in advance."""
import re
import subprocess

import numpy as np
import pytest

from ros_utils import PY, REPO, child_env, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros


def test_demo_lockstep_alarms_before_the_fall(ros_domain, tmp_path):
    out = subprocess.run([PY, "-m", "salsa_ros.ros.demo", "--mode", "lockstep", "--no-figures", "--domain",
                          str(ros_domain), "--out", str(tmp_path)], env=child_env(ros_domain), cwd=REPO,
                         capture_output=True, text=True, timeout=180)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    m = re.search(r"ALARM in episode 1 at step (\d+), (\d+) steps after the fault began, (\d+) steps", text)
    assert m, text[-3000:]
    assert int(m.group(2)) >= 0 and int(m.group(3)) > 0  # raised during the fault, before the fall
    from salsa_ros.ros.recording import read_run
    run = read_run(tmp_path / "monitor_bag")  # the monitor's own recording: no subscriber in between
    # lockstep: every observation evaluated (3 episodes of 200 steps), each once, paired by episode and step
    keys = set(zip(run.episode.tolist(), run.step.tolist()))
    assert len(keys) == len(run.obs) == 600
    demo = np.load(tmp_path / "run.npz")
    assert list(demo["report_columns"][:3]) == ["t", "seq", "episode"]
    assert "FALSE ALARM" not in text or "calibrated to alarm" in text
