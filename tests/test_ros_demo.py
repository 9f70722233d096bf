# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""`python -m salsa_ros.ros.demo` (what `make demo` runs) with its defaults, fixed in advance: the shipped nodes
exchange stamped messages, every observation is evaluated (the lockstep sim paces on the monitor's report), the
shipped alarm warns before the harmful change's fall and stays quiet on the nominal episode and the harmless change,
and the summary says so."""
import re
import subprocess

import pytest

from ros_utils import PY, REPO, child_env, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros


def test_demo_shows_the_alarm_on_the_harmful_change_and_not_on_the_harmless_one(ros_domain, tmp_path):
    out = subprocess.run([PY, "-m", "salsa_ros.ros.demo", "--no-figures", "--domain", str(ros_domain),
                          "--out", str(tmp_path)], env=child_env(ros_domain), cwd=REPO,
                         capture_output=True, text=True, timeout=240)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    assert "the monitor evaluated 600 of the 600 observations (100.0%" in text, text[-3000:]
    m = re.search(r"episode 1 \(harmful, mass 1 -> 3 at step 100 .*\): fell at step (\d+) .*; ALARM at step (\d+), "
                  r"([\d.]+) s before the fall \((\w+) channel", text)
    assert m, text[-3000:]
    fall, warn = int(m.group(1)), int(m.group(2))
    assert 100 <= warn < fall and float(m.group(3)) == pytest.approx((fall - warn) * 0.05)
    assert m.group(4) == "forecast"  # a mass change: no command/execution mismatch, the forecast sees it
    assert "episode 2 (harmless, mass 1 -> 1.6 at step 100 (t = 5.0 s)): did not fall; no alarm after the change" \
        in text
    assert "demo: 0 false alarm(s) in 20.0 s of nominal operation" in text
    assert "FALSE ALARM" not in text
    assert (tmp_path / "demo_side_by_side.png").stat().st_size > 10_000
    from salsa_ros.ros.recording import read_run
    run = read_run(tmp_path / "monitor_bag")  # the monitor's own recording: no subscriber in between
    keys = set(zip(run.episode.tolist(), run.step.tolist()))
    assert len(keys) == len(run.obs) == 600  # each step once, paired by episode and step
