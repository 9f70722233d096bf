# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The committed CartPole prev-action verdict (MODELS.md, issue 27 item 4) follows from the committed result files."""
import subprocess
import sys
from pathlib import Path

R = Path(__file__).resolve().parents[1] / "results" / "cartpole_prev_action"


def _verdict() -> str:
    return subprocess.run([sys.executable, str(R / "verdict.py")], capture_output=True, text=True, check=True).stdout


def test_verdict_md_is_what_the_rule_gives_on_the_committed_files():
    out = _verdict()
    assert out.strip() == (R / "verdict.md").read_text().strip()
    # what MODELS.md states: arm A has no eligible seed, arm B selects seed 1, neither arm wins
    assert "seed 1 return 568.0, |Δa| 0.856, not eligible" in out
    assert "Selected: seed 1 (highest return; not eligible)." in out
    assert "seed 3 return 1000.0, |Δa| 0.115, eligible. Selected: seed 1." in out
    assert "N (not worse): not met: sensor_delay_8 recall 0.88 < 1.00 - 0.05" in out
    assert out.count("no win") == 2 and "WINS" not in out
