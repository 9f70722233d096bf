# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Observation and action vectors from common ROS message types, through configured field paths.

A field path names a number or a numeric array in the message: ``data`` (all of a
Float64MultiArray), ``position[0]``, ``effort[elbow]`` (a JointState entry by joint name),
``pose.pose.position.x``, ``twist.twist.angular.z``. The vector is the concatenation of the paths
in order. Paths are checked against the message type when the node starts (a path that does not
exist is a one-line StartupError naming the fields that do); an index missing from a particular
message (a JointState without that joint) rejects that message as ``wrong_length``.

    >>> from sensor_msgs.msg import JointState
    >>> get = make_extractor("sensor_msgs/msg/JointState", ["position[hip]", "velocity[0]"])[1]
    >>> get(JointState(name=["knee", "hip"], position=[0.1, 0.2], velocity=[3.0, 4.0]))
    [0.2, 3.0]
"""
from __future__ import annotations

import importlib
import re

from salsa_ros.ros.nodes import StartupError

#: the message types offered by default (any importable type with numeric fields works)
KNOWN_TYPES = ("std_msgs/msg/Float64MultiArray", "salsa_msgs/msg/Observation", "salsa_msgs/msg/Action",
               "sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry",
               "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseStamped",
               "geometry_msgs/msg/Wrench", "geometry_msgs/msg/WrenchStamped")

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\]]+)\])?$")


class InputPathError(ValueError):
    """A message lacks the configured index (e.g. a JointState without the named joint)."""


def message_class(type_name: str):
    """Return the Python class of ``pkg/msg/Type`` (or ``pkg/Type``); StartupError if it cannot be imported."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg":
        raise StartupError(f"message type must look like pkg/msg/Type, got {type_name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise StartupError(f"message type {type_name} is not installed (known: {', '.join(KNOWN_TYPES)})") from None


def _fields(obj) -> list[str]:
    return list(obj.get_fields_and_field_types()) if hasattr(obj, "get_fields_and_field_types") else []


def _compile(cls, path: str):
    """Build a function msg -> list of floats for one path, checked against a default instance of ``cls``."""
    steps = []
    obj = cls()
    names = []
    for part in path.split("."):
        m = _PART.match(part)
        if m is None:
            raise StartupError(f"field path {path!r}: cannot parse {part!r} (use a.b.c or name[index])")
        name, index = m.group(1), m.group(2)
        if name not in _fields(obj):
            raise StartupError(f"field path {path!r}: {type(obj).__name__} has no field {name!r} "
                               f"(fields: {', '.join(_fields(obj))})")
        names.append(name)
        ftype = obj.get_fields_and_field_types()[name]
        if "string" in ftype:
            raise StartupError(f"field path {path!r}: {name!r} is a string field ({ftype}), not a number")
        obj = getattr(obj, name)
        if index is not None:
            if not hasattr(obj, "__len__") or isinstance(obj, str):
                raise StartupError(f"field path {path!r}: {name!r} is not an array, it cannot take [{index}]")
            steps.append((name, int(index) if index.lstrip("-").isdigit() else index))
            obj = 0.0  # an element: a number (arrays of messages are not supported)
        else:
            steps.append((name, None))
    if hasattr(obj, "get_fields_and_field_types"):
        raise StartupError(f"field path {path!r} ends at a message ({type(obj).__name__}); name one of its "
                           f"numeric fields: {', '.join(_fields(obj))}")
    if isinstance(obj, str):
        raise StartupError(f"field path {path!r} is a string field, not a number")
    scalar = not hasattr(obj, "__len__") or steps[-1][1] is not None

    def get(msg):
        cur = msg
        for name, index in steps:
            cur = getattr(cur, name)
            if index is None:
                continue
            if isinstance(index, str):  # a JointState-style name lookup in msg.name
                try:
                    index = list(msg.name).index(index)
                except (AttributeError, ValueError):
                    raise InputPathError(f"{path}: no entry named {index!r}") from None
            try:
                cur = cur[index]
            except IndexError:
                raise InputPathError(f"{path}: index {index} out of range ({len(cur)} entries)") from None
        return [float(cur)] if scalar else [float(x) for x in cur]
    return get


def make_extractor(type_name: str, paths):
    """(message class, fn(msg) -> list[float]) for ``paths`` in messages of ``type_name``."""
    cls = message_class(type_name)
    paths = [p for p in (paths or []) if p]
    if not paths:
        raise StartupError(f"no field paths given for {type_name}")
    if type_name.endswith(("Float64MultiArray", "salsa_msgs/msg/Observation", "salsa_msgs/msg/Action")) \
            and paths == ["data"]:
        return cls, lambda msg: msg.data  # the common case: no copy here, the core validates the array
    getters = [_compile(cls, p) for p in paths]

    def extract(msg):
        out = []
        for g in getters:
            out += g(msg)
        return out
    return cls, extract
