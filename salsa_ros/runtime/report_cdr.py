# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""A StabilityReport as the CDR bytes a ROS 2 middleware sends, packed in one ``struct`` call.

rclpy's typed ``publish`` converts a message field by field: each property setter checks its value's
type and range, then the C conversion walks the fields again (about 45 us for a StabilityReport on
the development machine, more than the whole compiled kernel step). ``Publisher.publish`` also takes
the serialized message as ``bytes``; ``ReportPacker`` writes those from a ``monitor_core.Report``
with one attribute fetch (``operator.attrgetter``) and one ``struct.pack``, its layout derived from the
schema table (``report_schema.FIELDS``) and cached per string/array length combination.

The encoding is XCDR1 little-endian with the 4-byte encapsulation header, as rmw_fastrtps and
rmw_cyclonedds write it: primitives aligned to their size from the start of the payload, strings
as uint32 length (with the terminating NUL) then bytes, sequences as uint32 count then elements.
tests/test_report_cdr.py holds it byte for byte to ``rclpy.serialization.serialize_message``; the
monitor node checks one report the same way at start and publishes typed messages if they differ.

Plain Python (struct, no ROS), so it lives in the runtime beside the schema.
"""
from __future__ import annotations

import operator
import struct

from salsa_ros.runtime.report_schema import FIELDS

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE: the representation identifier and two option bytes

# field kind -> (struct code, size = alignment) of the scalar kinds
_SCALAR = {"float64": ("d", 8), "uint64": ("Q", 8), "int64": ("q", 8), "uint8": ("B", 1), "bool": ("?", 1)}


class ReportPacker:
    """Pack reports (anything with the schema's attribute names, e.g. ``monitor_core.Report``) to CDR bytes.

    ``frame_id`` goes into every header. ``pack(report, stamp_ns)`` returns the serialized message
    (``stamp_ns``: the header stamp, nanoseconds).
    """

    def __init__(self, frame_id: str = "", fields=FIELDS):
        self._fields = tuple(fields)
        self._kinds = tuple(f.msg_type for f in self._fields)
        self._get = operator.attrgetter(*[f.name for f in self._fields])
        self._frame = frame_id.encode() + b"\0"
        self._structs: dict = {}

    def _struct(self, lengths: tuple) -> struct.Struct:
        """Return the layout for one combination of string (bytes with NUL) and array lengths, in field order."""
        fmt, off, it = ["<"], 0, iter(lengths)

        def align(n: int) -> None:
            nonlocal off
            pad = -off % n
            if pad:
                fmt.append(f"{pad}x")
                off += pad

        def add(code: str, size: int, count: int = 1) -> None:
            nonlocal off
            align(size)
            fmt.append(f"{count}{code}" if count != 1 else code)
            off += size * count

        add("i", 4)             # header.stamp.sec
        add("I", 4)             # header.stamp.nanosec
        add("I", 4)             # header.frame_id: length with the NUL, then the bytes
        add("s", 1, len(self._frame))
        for kind in self._kinds:
            if kind == "string":
                n = next(it)
                add("I", 4)
                fmt.append(f"{n}s")
                off += n
            elif kind == "float64[]":
                n = next(it)
                add("I", 4)
                if n:
                    add("d", 8, n)
            else:
                add(*_SCALAR[kind])
        align(4)  # the middleware pads a payload to a multiple of 4 bytes
        return struct.Struct("".join(fmt))

    def pack(self, report, stamp_ns: int) -> bytes:
        """Return the CDR bytes of the StabilityReport of ``report`` stamped ``stamp_ns``."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        args = [sec, nsec, len(self._frame), self._frame]
        lengths = []
        for kind, v in zip(self._kinds, self._get(report)):
            if kind == "string":
                b = v.encode() + b"\0"
                lengths.append(len(b))
                args += (len(b), b)
            elif kind == "float64[]":
                v = v.tolist() if hasattr(v, "tolist") else list(v)
                lengths.append(len(v))
                args.append(len(v))
                args += v
            else:
                args.append(v)
        key = tuple(lengths)
        st = self._structs.get(key)
        if st is None:
            st = self._structs[key] = self._struct(key)
        return ENCAPSULATION + st.pack(*args)


def same_message(a, b, fields=FIELDS) -> bool:
    """Whether two StabilityReport messages hold the same header and fields (NaN equal to NaN).

    The monitor node packs one report both ways at start (``ReportPacker`` and the typed message) and
    publishes bytes only if the bytes read back as the typed message does.
    """
    if (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id) != (
            b.header.stamp.sec, b.header.stamp.nanosec, b.header.frame_id):
        return False
    for f in fields:
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.msg_type == "float64[]":
            x, y = list(x), list(y)
            if len(x) != len(y) or any(not (u == v or (u != u and v != v)) for u, v in zip(x, y)):
                return False
        elif not (x == y or (f.msg_type == "float64" and x != x and y != y)):
            return False
    return True
