# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""docs/own_system.md, run as written: every ``sh`` block of the page, in order, as one script in a fresh folder.

The blocks are taken from the page itself, so page and test cannot drift. The console scripts the page calls
(``salsa-train``, ``monitor``, ...) are the entry points of setup.py, run from this checkout. The checks are
the page's claims: the calibrated monitor's false-alarm rate on held-out nominal operation (per episode live,
per hour on logged episodes) is consistent with the rate asked, and the fault is detected before the failure.
"""
import json
import os
import re
import resource
import signal
import stat
import subprocess
import sys
import time

import pytest
import yaml

from ros_utils import REPO, ros_domain  # noqa: F401

pytestmark = pytest.mark.ros

DOC = REPO / "docs" / "own_system.md"
TIMEOUT_S = 2400
"""Bounds a hung node, not the speed: the page takes minutes on two idle cores, far longer on a shared machine."""
BLOCK_TIMEOUT_S = 900
"""One block (a step of the page) past this fails the test with that block's text and output (not after 2400 s)."""
WAIT_TIMEOUT_S = 60
"""The page's ``wait $MON $CTL`` after ``kill -INT``: a node still running this long after SIGINT fails its step."""
PRELUDE = f"""
wait() {{  # the page's `wait PID...`, bounded: a node that outlives its SIGINT fails here, with ps of it
  local end=$((SECONDS + {WAIT_TIMEOUT_S})) p
  for p in "$@"; do
    while kill -0 "$p" 2>/dev/null; do
      if (( SECONDS >= end )); then
        echo "@@ hang: process $p still running {WAIT_TIMEOUT_S} s after the page's kill"
        ps -o pid,stat,nlwp,args -p "$p"
        return 124
      fi
      sleep 0.2
    done
  done
  builtin wait "$@"
}}
"""


def doc_blocks() -> list[str]:
    """The ``sh`` code blocks of the page, in order."""
    return re.findall(r"^```sh\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)


def console_scripts(bin_dir):
    """One executable per console_scripts entry of setup.py, running this checkout's code with this Python."""
    entries = re.findall(r'"([\w-]+) = ([\w.]+):(\w+)"', (REPO / "setup.py").read_text())
    assert {"salsa-train", "salsa-calibrate", "monitor", "sim", "controller"} <= {e[0] for e in entries}
    bin_dir.mkdir()
    for name, module, func in entries:
        path = bin_dir / name
        path.write_text(f'#!/bin/sh\nexec "{sys.executable}" -c "import sys; from {module} import {func}; '
                        f'sys.exit({func}())" "$@"\n')
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return bin_dir


def test_blocks_are_extracted():
    blocks = doc_blocks()
    assert len(blocks) >= 8 and "salsa-calibrate" in "".join(blocks) and "--rate-per-hour 1" in "".join(blocks)


def test_the_tutorial_runs_end_to_end_and_its_figures_hold(tmp_path, ros_domain):
    blocks = doc_blocks()
    script = ["set -euo pipefail", PRELUDE]
    for i, b in enumerate(blocks):
        script += [f'echo "@@ block {i} start $(date +%s.%N)"', b, f'echo "@@ block {i} end $(date +%s.%N)"']
    bin_dir = console_scripts(tmp_path / "bin")
    env = dict(os.environ, PATH=f"{bin_dir}:{os.path.dirname(sys.executable)}:{os.environ['PATH']}",
               PYTHONPATH=str(REPO), SALSA_ROS=str(REPO), ROS_DOMAIN_ID=str(ros_domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1",
               RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    work = tmp_path / "work"
    work.mkdir()
    log = tmp_path / "tutorial.log"
    t0 = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(log, "wb") as out:
        proc = subprocess.Popen(["bash", "-c", "\n".join(script)], cwd=work, env=env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc, stuck = _wait_blocks(proc, log, blocks, t0)
        finally:  # the page's nodes run in the background: none may outlive the test
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    wall = time.monotonic() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the page's processes, waited for (nodes via bash)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    text = log.read_text(errors="replace")
    assert stuck is None, stuck
    assert rc == 0, f"the page's script ended with {rc} after {wall:.0f} s:\n{text[-6000:]}"
    assert "Traceback" not in text, text[-6000:]
    marks = dict(re.findall(r"@@ block (\d+ (?:start|end)) ([\d.]+)", text))
    took = {i: float(marks[f"{i} end"]) - float(marks[f"{i} start"]) for i in range(len(blocks))}
    print(f"tutorial: {wall:.0f} s wall, {cpu:.0f} s CPU in all; per block (wall) "
          + ", ".join(f"{i}: {t:.0f} s" for i, t in took.items()))
    figures = check_figures(work / "my_system")
    (tmp_path / "figures.json").write_text(json.dumps({"wall_s": wall, "cpu_s": cpu, "blocks_s": took, **figures},
                                                      indent=1))
    print((tmp_path / "figures.json").read_text())


def _wait_blocks(proc, log, blocks, t0):
    """Wait for the script; (exit code or None, a message naming the block that ran past BLOCK_TIMEOUT_S or None)."""
    while time.monotonic() - t0 < TIMEOUT_S:
        try:
            return proc.wait(5.0), None
        except subprocess.TimeoutExpired:
            pass
        text = log.read_text(errors="replace")
        started = re.findall(r"@@ block (\d+) start ([\d.]+)", text)
        if started and f"@@ block {started[-1][0]} end" not in text:
            i, since = int(started[-1][0]), float(started[-1][1])
            if time.time() - since > BLOCK_TIMEOUT_S:
                out = text[text.rindex(f"@@ block {i} start"):]
                return None, (f"block {i} still running after {BLOCK_TIMEOUT_S} s:\n{blocks[i]}\n--- its output "
                              f"(last 6000 characters):\n{out[-6000:]}")
    return None, f"the page's script still running after {TIMEOUT_S} s"


def check_figures(home) -> dict:
    """The page's claims on the files one run of it wrote in ``home``; returns the figures for BENCHMARKS.md."""
    # step 6: the calibration's own hold-out is consistent with the 10% of episodes asked
    cal = yaml.safe_load((home / "calibration.yaml").read_text())
    held = cal["detectors"]["nominal_density"]["achieved"]["holdout"]
    assert cal["rate"] == {"unit": "per_episode", "requested": 0.1}
    lo, hi = held["per_episode_ci95"]
    assert lo <= 0.1 <= hi, held
    # step 7, live: 40 new nominal episodes alarm at a share a calibration at 10% gives 95% of the time (the
    # band salsa-calibrate computes for a hold-out of this size: its own sampling and the calibration's), and
    # the fault is detected before the failure
    live = json.loads((home / "live.json").read_text())
    assert live["nominal_episodes"] == 40 and live["dt"] == 0.1
    band_lo, band_hi = held["expected95_if_calibrated"]
    assert held["episodes"] == 40 and band_lo <= live["nominal_alarm_share"] <= band_hi, (live, held)
    fault = live["faults"][0]
    assert fault["episode"] == 40 and fault["failure_step"] is not None, fault  # the wind made it fail
    assert fault["detected"] and fault["lead_steps"] >= 0, fault
    # the figure of the fault episode: seconds on its axis (the monitor recorded dt) and the alarm drawn
    s = json.loads((home / "figures/fault/summary.json").read_text())
    assert s["dt"] == 0.1 and s["dt_known"] is True and s["alarm_onsets"] >= 1
    assert (home / "figures/td3/timeseries.png").stat().st_size > 0
    # step 8: at 1 per hour on 8.2 h of logged episodes: the combined score's held-out interval covers the rate
    # asked, and every detector's held-out rate lies in the band a calibration at the request gives 95% of the
    # time (the exact interval alone covers less often, docs/calibration.md)
    cal1 = yaml.safe_load((home / "calibration_1h.yaml").read_text())
    assert cal1["rate"] == {"unit": "per_hour", "requested": 1.0}
    lo, hi = cal1["detectors"]["nominal_density"]["achieved"]["holdout"]["per_hour_ci95"]
    assert lo <= 1.0 <= hi
    faults = {}
    for det in ("nominal_density", "rho_persistence", "obs_novelty"):
        h = cal1["detectors"][det]["achieved"]["holdout"]
        assert h["hours"] >= 3.0 and h["consistent_with_request"], (det, h)
        f = json.loads((home / f"faults_{det}.json").read_text())
        assert f["fault_episodes"] == 20 and f["nominal_episodes"] == 0
        faults[det] = {k: v for k, v in f.items() if k != "faults"}
        faults[det]["alarm_before_fault"] = sum(x["alarm_before_fault"] for x in f["faults"])
        faults[det]["leads_s"] = [x["lead_s"] for x in f["faults"]]
    return {"calibration": held, "live": live,
            "per_hour": {d: cal1["detectors"][d]["achieved"] for d in cal1["detectors"]}, "faults": faults}
