# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The report schema table (salsa_ros.runtime.report_schema) against the .msg file it mirrors, and the forms
derived from it: the node's message, the recorder's fields, the demo's columns, the core's Report."""
import math
import re

import numpy as np
import pytest

from ros_utils import REPO
from salsa_ros.runtime import report_schema as S


def _msg_fields():
    out = []
    for line in (REPO / "msg_defs" / "msg" / "StabilityReport.msg").read_text().splitlines():
        m = re.match(r"^([\w/\[\]]+)\s+([a-z_]\w*)\s*(?:#\s*(.*))?$", line.strip())
        if m and "=" not in line.split("#")[0]:
            out.append((m.group(2), m.group(1), (m.group(3) or "").strip()))
    return out


def test_table_equals_the_msg_file():
    fields = _msg_fields()
    assert fields[0][:2] == ("header", "std_msgs/Header")
    assert [(f.name, f.msg_type, f.doc) for f in S.FIELDS] == fields[1:]


def test_recording_fields_and_demo_columns_are_derived():
    from salsa_ros.ros import demo
    from salsa_ros.runtime import recordings as recording
    assert list(recording._REPORT_FIELDS) == [f.name for f in S.FIELDS]
    assert recording._REPORT_FIELDS["kreiss"] == ("f", S.BY_NAME["kreiss"].default)
    assert demo.REP == ("t", *S.SCALAR_COLUMNS)
    assert "predicted_action" not in S.SCALAR_COLUMNS and "at_risk" in S.SCALAR_COLUMNS


def test_core_report_has_every_field_and_the_ros_message_takes_them(tmp_path):
    from salsa_msgs.msg import StabilityReport

    from ros_utils import make_small_model
    from salsa_ros import load_model
    from salsa_ros.ros.nodes import as_array
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    mon = StabilityMonitor(load_model(make_small_model(tmp_path / "m.npz")), kreiss_every=1)
    r = mon.on_observation([0.2, -0.4, 1.1], 0.0, tag=(3, 0))
    mon.on_action([0.7], 0.01, tag=(3, 0))
    r = mon.on_observation([0.1, 0.5, -0.3], 0.02, tag=(3, 1))
    m = StabilityReport()
    for f in S.FIELDS:  # what monitor_node._report_msg does
        v = getattr(r, f.name)
        setattr(m, f.name, as_array(v) if f.kind == "a" else v)
    assert (m.episode, m.step, m.seq) == (3, 1, 2)
    np.testing.assert_array_equal(np.asarray(m.eig_imag), r.eigenvalues.imag)
    assert np.asarray(m.action_residual).size == 1 and math.isfinite(m.kreiss)
    row = S.scalar_row(m)
    assert row[S.SCALAR_COLUMNS.index("spectral_radius")] == pytest.approx(r.spectral_radius)
