# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Every source file carries the copyright and SPDX lines package.xml's Apache-2.0 promises (ament_copyright
is not installable here; this checks the same two facts: who holds it, under which licence)."""
import subprocess

from ros_utils import REPO

FILES = subprocess.run(["git", "ls-files", "*.py", "*.sh", "*.c"], cwd=REPO, capture_output=True, text=True,
                       check=True).stdout.split()


def test_every_source_file_has_the_copyright_and_spdx_header():
    assert len(FILES) > 100 and "salsa_ros/ros/nodes/monitor_node.py" in FILES  # the listing found the code
    missing = []
    for path in FILES:
        head = "\n".join((REPO / path).read_text().splitlines()[:4])
        if "Copyright 2026 salsa_ros developers" not in head or "SPDX-License-Identifier: Apache-2.0" not in head:
            missing.append(path)
    assert not missing, f"{len(missing)} file(s) without the header: {missing[:20]}"
