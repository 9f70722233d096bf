# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The demo's and the benchmarks' default ROS_DOMAIN_IDs lie outside the range the tests lease.

A benchmark or `make demo` on a fixed domain inside DomainLease's range shares DDS with whichever test
leased that id at the same time: the test then hears a foreign sim's observations (a wrong value, not a
count, in a test that compares reports against a replay) and the benchmark a foreign node's messages.
"""
import re
from pathlib import Path

from ros_utils import DomainLease

REPO = Path(__file__).resolve().parents[1]
DEFAULT = re.compile(r'os\.environ\.get\("(\w*DOMAIN_ID)",\s*(\d+)\)')


def test_fixed_default_domains_are_outside_the_tests_lease_range():
    import inspect
    sig = inspect.signature(DomainLease.__init__).parameters
    lo, hi = sig["lo"].default, sig["hi"].default
    found = {}
    for path in [*REPO.glob("bench/*.py"), *REPO.glob("salsa_ros/**/*.py")]:
        for name, value in DEFAULT.findall(path.read_text()):
            found[f"{path.relative_to(REPO)}:{name}"] = int(value)
    assert "salsa_ros/ros/demo.py:SALSA_DEMO_DOMAIN_ID" in found and len(found) >= 5, found
    inside = {k: v for k, v in found.items() if lo <= v <= hi or not 0 <= v <= 101}
    assert not inside, f"default domain ids inside the tests' lease range [{lo}, {hi}] (or not 0-101): {inside}"
    assert len(set(found.values())) == len(found), f"two tools share a default domain: {found}"
