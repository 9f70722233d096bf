# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ReportPacker's CDR bytes equal rclpy's serialization of the same StabilityReport, byte for byte.

Byte for byte except the alignment padding, which rclpy's serializer leaves uninitialised (whatever
was in its buffer; receivers never read it): those positions, from the packer's own layout, are
compared as zero on our side only.

Reports from a real monitor (h = 3 and h = 6, action residual empty and filled, every regime string,
NaN / Inf values, a non-empty frame_id), filled into the typed message the way the node did before.
"""
import math
import re
import struct

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime.monitor_core import StabilityMonitor
from salsa_ros.runtime.report_cdr import ReportPacker
from salsa_ros.runtime.report_schema import FIELDS

from ros_utils import REPO

serialization = pytest.importorskip("rclpy.serialization")
msgs = pytest.importorskip("salsa_msgs.msg")


def _typed(r, stamp_ns, frame_id=""):
    """The typed message, field by field (what the node's _report_msg does), for the reference bytes."""
    from builtin_interfaces.msg import Time
    m = msgs.StabilityReport()
    m.header.stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    m.header.frame_id = frame_id
    for f in FIELDS:
        v = getattr(r, f.name)
        setattr(m, f.name, [float(x) for x in v] if f.kind == "a" else v)
    return m


def _same_but_padding(packer, r, got, ref):
    """got == ref outside the padding bytes of the packer's layout for r; got's padding is zero."""
    lengths = tuple(len(v.encode()) + 1 if f.kind == "s" else len(v)
                    for f, v in zip(FIELDS, (getattr(r, f.name) for f in FIELDS)) if f.kind in "sa")
    fmt = packer._struct(lengths).format
    pads, off = [], 4  # after the encapsulation header
    for count, code in re.findall(r"(\d*)([a-zA-Z?])", fmt):
        size = struct.calcsize("<" + (count or "1") + code)
        if code == "x":
            pads += range(off, off + size)
        off += size
    assert off == len(got) == len(ref)
    keep = np.ones(len(got), bool)
    keep[pads] = False
    g, f = np.frombuffer(got, np.uint8), np.frombuffer(ref, np.uint8)
    return np.array_equal(g[keep], f[keep]) and not g[~keep].any()


def _reports(model_file, n):
    model = load_model(REPO / "salsa_ros" / "models" / model_file)
    mon = StabilityMonitor(model, kreiss_every=3)
    rng = np.random.default_rng(4)
    out = []
    for t in range(n):
        obs = model.fast.obs_offset + rng.normal(size=model.obs_dim) * 3.0 / model.fast.inv_obs_scale
        r = mon.on_observation(obs, 0.05 * t, tag=(2, t))
        out.append(r)
        mon.on_action(np.clip(r.predicted_action + 0.1, model.action_low, model.action_high), 0.05 * t + 0.01,
                      tag=(2, t))
    return out


@pytest.mark.parametrize("model_file", ["pendulum_h3.npz", "bipedalwalker_h6.npz"])
def test_packed_bytes_equal_rclpy_serialization(model_file):
    reports = _reports(model_file, 12)
    assert not math.isnan(reports[0].kreiss) and math.isnan(reports[1].kreiss)  # every third has a Kreiss value
    assert reports[0].action_residual.size == 0 and reports[-1].action_residual.size > 0
    reports[1].risk_score, reports[2].kreiss, reports[3].chatter = math.inf, math.nan, -0.0
    for frame in ("", "salsa_eigenplane"):
        packer = ReportPacker(frame)
        for i, r in enumerate(reports):
            stamp = 1_700_000_000 * 10**9 + 123_456_789 * i
            ref = serialization.serialize_message(_typed(r, stamp, frame))
            got = packer.pack(r, stamp)
            assert _same_but_padding(packer, r, got, ref), f"report {i} ({r.regime}), frame {frame!r}"
            back = serialization.deserialize_message(got, msgs.StabilityReport)
            assert back.seq == r.seq and back.step == r.step and list(back.eig_real) == r.eigenvalues.real.tolist()


def test_every_regime_string_and_a_long_model_id():
    """Strings of each length (their padding differs) and the cached layouts do not mix."""
    r = _reports("pendulum_h3.npz", 2)[1]
    packer = ReportPacker()
    for regime, model_id in [("stable", "abc"), ("oscillatory", "x" * 37), ("unstable", ""), ("", "é")]:
        r.regime, r.model_id = regime, model_id
        got, ref = packer.pack(r, 5), serialization.serialize_message(_typed(r, 5))
        assert _same_but_padding(packer, r, got, ref), (regime, model_id)
