# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Record a run (observations, actions, stability reports, episode events) to MCAP, and read it back.

Pure Python: no rclpy. Messages are CDR-serialised with ``mcap_ros2`` from the
ros2msg schema text embedded below, in the layout ``ros2 bag record -s mcap``
writes, so ``ros2 bag``, Foxglove, ``mcap`` and ``rosbags`` all read the files.

Topics (defaults; see ``TOPICS``)::

    /salsa/observation      std_msgs/msg/Float64MultiArray   s_t
    /salsa/action           std_msgs/msg/Float64MultiArray   a_t
    /salsa/spectral_radius  std_msgs/msg/Float64             rho(I + A_t)
    /salsa/report           salsa_msgs/msg/StabilityReport   the monitor's full report
    /salsa/episode          salsa_msgs/msg/EpisodeEvent      reset / terminated / truncated

Two layouts:

* ``RunRecorder("run.mcap")`` writes one MCAP file;
* ``RunRecorder("run_bag")`` (no ``.mcap`` suffix) writes a rosbag2 bag
  directory ``run_bag/run_bag_0.mcap`` plus ``run_bag/metadata.yaml``, which
  is what ``ros2 bag record -s mcap -o run_bag`` leaves behind and what
  ``ros2 bag info/play`` and ``rosbags.highlevel.AnyReader`` open.

``read_run(path, ...)`` reads either layout, or any bag ``ros2 bag record``
made with Float64MultiArray observation/action topics, into aligned arrays.
"""
from __future__ import annotations

import bisect
import copy
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from salsa_ros.runtime.report_schema import FIELDS as REPORT_SCHEMA

__all__ = ["RunRecorder", "RunData", "RecordingError", "read_run", "list_topics", "MSG_DEFS",
           "TOPICS", "EPISODE_EVENTS", "typestore_with_salsa_msgs", "parse_index"]

SEP = "=" * 80

# --- message definitions, verbatim from the Jazzy .msg files (what ros2 bag embeds) -----------
_TIME = """\
# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9), to be added to the seconds component. 
# e.g.
# The time -1.7 seconds is represented as {sec: -2, nanosec: 3e8}
# The time 1.7 seconds is represented as {sec: 1, nanosec: 7e8}
uint32 nanosec
"""

_HEADER = """\
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
"""

_DEPRECATED = """\
# This was originally provided as an example message.
# It is deprecated as of Foxy
# It is recommended to create your own semantically meaningful message.
# However if you would like to continue using this please use the equivalent in example_msgs.
"""

_FLOAT64 = _DEPRECATED + "\nfloat64 data\n"

_FLOAT64_MULTIARRAY = _DEPRECATED + """
# Please look at the MultiArrayLayout message definition for
# documentation on all multiarrays.

MultiArrayLayout  layout        # specification of data layout
float64[]         data          # array of data
"""

_MULTIARRAY_LAYOUT = _DEPRECATED + """
# The multiarray declares a generic multi-dimensional array of a
# particular data type.  Dimensions are ordered from outer most
# to inner most.
#
# Accessors should ALWAYS be written in terms of dimension stride
# and specified outer-most dimension first.
#
# multiarray(i,j,k) = data[data_offset + dim_stride[1]*i + dim_stride[2]*j + k]
#
# A standard, 3-channel 640x480 image with interleaved color channels
# would be specified as:
#
# dim[0].label  = "height"
# dim[0].size   = 480
# dim[0].stride = 3*640*480 = 921600  (note dim[0] stride is just size of image)
# dim[1].label  = "width"
# dim[1].size   = 640
# dim[1].stride = 3*640 = 1920
# dim[2].label  = "channel"
# dim[2].size   = 3
# dim[2].stride = 3
#
# multiarray(i,j,k) refers to the ith row, jth column, and kth channel.

MultiArrayDimension[] dim # Array of dimension properties
uint32 data_offset        # padding bytes at front of data
"""

_MULTIARRAY_DIMENSION = _DEPRECATED + """
string label   # label of given dimension
uint32 size    # size of given dimension (in type units)
uint32 stride  # stride of given dimension
"""

#: salsa_msgs/msg/StabilityReport, verbatim from msg_defs/msg/StabilityReport.msg (a test checks it).
STABILITY_REPORT_MSG = """\
# One stability evaluation of the SALSA latent propagator M_t = I + A_t,
# made when observation s_t arrived, before the controller acted on it.
std_msgs/Header header          # stamp: when s_t was received
uint64 seq                      # evaluations since the monitor started
int64 episode                   # episode of s_t from its step tag (salsa:<episode>:<step>); -1 if untagged
int64 step                      # step of s_t within that episode; -1 if untagged

# Local stability
float64 spectral_radius         # rho(I + A_t): > 1 means the latent update is locally unstable
float64 spectral_radius_a       # rho(A_t): what the paper's Algorithm 2 computes
float64[] eig_real              # Re of the eigenvalues of I + A_t (descending modulus)
float64[] eig_imag              # Im of the eigenvalues of I + A_t
float64 max_imag                # max |Im lambda(I + A_t)|
string regime                   # stable | oscillatory | unstable (paper Section 3.4)
float64 kreiss                  # discrete Kreiss constant of I + A_t; NaN: not computed at this step; Inf: rho > 1

# Risk
uint8 RISK_OK=0
uint8 RISK_WARN=1
uint8 RISK_ALARM=2
uint8 risk_level
bool at_risk
string detector                 # which detector drives at_risk / risk_level
float64 risk_score              # that detector's score at this step

# Action-space diagnostics
float64 action_spectral_radius  # rho(d a_t / d a_{t-1}) at fixed s_t (basis-free counterpart of rho)
float64 manifold_gap            # ||Enc(Dec(z')) - z'||: how far the update leaves the autoencoder's image
float64[] predicted_action      # a_t the model predicts for s_t and a_{t-1}, environment units
float64[] action_residual       # observed a_t minus predicted a_t (of the previous step; empty until one is seen)
float64 action_residual_norm    # ||action_residual||, NaN until one is seen
float64 chatter                 # share of sign reversals of the action change over the chatter window (1: alternates every step); NaN until the window fills

# Danger: a forecast of the closed loop (policy and plant model) against the safe set
float64 forecast_time_to_exit   # seconds until the forecast leaves the safe set; Inf: inside over the whole horizon; NaN: no forecast at this step
float64 forecast_exit_probability # share of forecast members that leave the safe set within the horizon; NaN: no forecast at this step

# Bookkeeping
float64 compute_time_us         # time spent in the monitor's callback on this report (not the Kreiss worker's)
string model_id                 # id of the loaded model file
uint64 bad_input_count          # rejected messages so far (NaN/Inf, wrong size, ...)
"""

#: salsa_msgs/msg/EpisodeEvent, verbatim from msg_defs/msg/EpisodeEvent.msg (a test checks it).
EPISODE_EVENT_MSG = """\
# Published by the sim node on episode boundaries.
std_msgs/Header header
uint8 RESET=0
uint8 TERMINATED=1
uint8 TRUNCATED=2
uint8 event
uint64 episode                  # episode index since the sim started
uint64 step                     # steps taken in this episode when the event happened
float64 episode_return          # sum of rewards so far in this episode
int64 seed                      # reset seed of this episode (-1 if none)
"""


def _with_deps(top: str, deps: Sequence[tuple[str, str]]) -> str:
    """ros2 bag's concatenated schema: the top-level text, then one ``MSG:`` block per dependency."""
    out = top
    for name, text in deps:
        out += f"{SEP}\nMSG: {name}\n{text}"
    return out


_HEADER_DEPS = [("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME)]

#: Full ros2msg schema text per type, as embedded in the MCAP Schema records.
MSG_DEFS: dict[str, str] = {
    "std_msgs/msg/Float64": _FLOAT64,
    "std_msgs/msg/Float64MultiArray": _with_deps(_FLOAT64_MULTIARRAY, [
        ("std_msgs/MultiArrayLayout", _MULTIARRAY_LAYOUT),
        ("std_msgs/MultiArrayDimension", _MULTIARRAY_DIMENSION)]),
    "salsa_msgs/msg/StabilityReport": _with_deps(STABILITY_REPORT_MSG, _HEADER_DEPS),
    "salsa_msgs/msg/EpisodeEvent": _with_deps(EPISODE_EVENT_MSG, _HEADER_DEPS),
}

#: The bare .msg text of every type involved (for registering them with rosbags' typestore).
MSG_TEXTS: dict[str, str] = {
    "std_msgs/msg/Float64": _FLOAT64,
    "std_msgs/msg/Float64MultiArray": _FLOAT64_MULTIARRAY,
    "std_msgs/msg/MultiArrayLayout": _MULTIARRAY_LAYOUT,
    "std_msgs/msg/MultiArrayDimension": _MULTIARRAY_DIMENSION,
    "std_msgs/msg/Header": _HEADER,
    "builtin_interfaces/msg/Time": _TIME,
    "salsa_msgs/msg/StabilityReport": STABILITY_REPORT_MSG,
    "salsa_msgs/msg/EpisodeEvent": EPISODE_EVENT_MSG,
}

#: Default topic -> message type.
TOPICS: dict[str, str] = {
    "/salsa/observation": "std_msgs/msg/Float64MultiArray",
    "/salsa/action": "std_msgs/msg/Float64MultiArray",
    "/salsa/spectral_radius": "std_msgs/msg/Float64",
    "/salsa/report": "salsa_msgs/msg/StabilityReport",
    "/salsa/episode": "salsa_msgs/msg/EpisodeEvent",
}

#: EpisodeEvent.event constants.
EPISODE_EVENTS = {"reset": 0, "terminated": 1, "truncated": 2}

# The QoS the nodes use (sensor data for streams, reliable for events), in metadata.yaml v9 form.
# What the shipped nodes publish (salsa_ros.ros.nodes): every topic reliable, KEEP_LAST qos_depth; the sim's
# episode events transient-local. Written as each channel's offered QoS, so `ros2 bag play` offers the same
# (a reliable publisher reaches reliable and best-effort subscribers alike).
_QOS_RELIABLE = {"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile"}
_QOS_TAIL = {"deadline": {"sec": 9223372036, "nsec": 854775807},
             "lifespan": {"sec": 9223372036, "nsec": 854775807},
             "liveliness": "automatic",
             "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
             "avoid_ros_namespace_conventions": False}

# Report fields: name -> (kind, default), from the one schema table (salsa_ros.runtime.report_schema).
_REPORT_FIELDS: dict[str, tuple[str, Any]] = {f.name: (f.kind, f.default) for f in REPORT_SCHEMA}
_REPORT_ALIASES = {"spectral_radius_A": "spectral_radius_a"}


def free_path(path) -> Path:
    """Return ``path`` if nothing is there yet, else the first of ``<stem>_1``, ``<stem>_2``, ... that is free.

    A second monitor must not clobber the first one's bag.
    """
    p = Path(path)
    if not p.exists():
        return p
    for i in range(1, 10000):
        cand = p.with_name(f"{p.stem}_{i}{p.suffix}")
        if not cand.exists():
            return cand
    raise RecordingError(f"no free name next to {p}")


class RecordingError(ValueError):
    """A run file cannot be written or read as asked (bad path, missing topic, bad message)."""


def _stamp(stamp_ns) -> int:
    try:
        s = int(stamp_ns)
    except (TypeError, ValueError):
        raise RecordingError(f"stamp_ns must be an integer number of nanoseconds, got {stamp_ns!r}") from None
    if s < 0 or s != stamp_ns:
        raise RecordingError(f"stamp_ns must be a non-negative integer, got {stamp_ns!r}")
    return s


def _header(stamp_ns: int, frame_id: str = "") -> dict:
    return {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
            "frame_id": str(frame_id)}


def _vector(vec, name: str) -> list[float]:
    a = np.asarray(vec, dtype=np.float64)
    if a.ndim != 1:
        raise RecordingError(f"{name} must be a 1-D vector, got shape {a.shape}")
    return a.tolist()


def _multiarray(vec, name: str, label: str = "") -> dict:
    data = _vector(vec, name)
    dims = [{"label": str(label), "size": len(data), "stride": len(data)}] if label else []
    return {"layout": {"dim": dims, "data_offset": 0}, "data": data}


def _report_msg(stamp_ns: int, fields, frame_id: str = "") -> dict:
    """Build a StabilityReport dict from a dict of fields or an object with those attributes.

    E.g. ``salsa_ros.runtime.monitor_core.Report``: its ``eigenvalues`` fill eig_real/eig_imag.
    """
    if isinstance(fields, Mapping):
        src = {_REPORT_ALIASES.get(k, k): v for k, v in fields.items()}
        unknown = sorted(set(src) - set(_REPORT_FIELDS) - {"eigenvalues", "header", "stamp"})
        if unknown:
            raise RecordingError(f"unknown StabilityReport field(s) {unknown}; known: {sorted(_REPORT_FIELDS)}")
        get = src.get
    else:
        def get(k, default=None):
            for name in (k, *[a for a, b in _REPORT_ALIASES.items() if b == k]):
                if hasattr(fields, name):
                    return getattr(fields, name)
            return default
    msg: dict[str, Any] = {"header": _header(stamp_ns, frame_id)}
    eig = get("eigenvalues")
    for name, (kind, default) in _REPORT_FIELDS.items():
        v = get(name)
        if v is None and eig is not None and name in ("eig_real", "eig_imag"):
            e = np.asarray(eig, dtype=np.complex128).reshape(-1)
            v = e.real if name == "eig_real" else e.imag
        if v is None:
            v = default
        try:
            if kind == "f":
                v = float(v)
            elif kind == "u":
                v = int(v)
                if v < 0:
                    raise ValueError("negative")
            elif kind == "i":
                v = int(v)
            elif kind == "b":
                v = bool(v)
            elif kind == "s":
                v = str(v)
            else:
                v = _vector(np.asarray(v, dtype=np.float64).reshape(-1), name)
        except (TypeError, ValueError) as e:
            raise RecordingError(f"StabilityReport field {name!r}: cannot use {v!r} ({e})") from None
        msg[name] = v
    return msg


class RunRecorder:
    """Write a run to MCAP (thread-safe; a context manager).

    Parameters
    ----------
    path : str or Path
        ``*.mcap``: one MCAP file. Anything else: a rosbag2 bag directory
        ``path/<name>_0.mcap`` + ``path/metadata.yaml`` (written on close).
    topics : mapping, optional
        Override topic names: keys ``observation``, ``action``,
        ``spectral_radius``, ``report``, ``episode``.
    overwrite : bool
        Replace an existing file/bag (default: refuse, as ``ros2 bag record`` does).
    metadata : mapping of str to str, optional
        Written as an MCAP metadata record ``salsa_run`` (e.g. model_id, env_id).
    compression : "zstd", "lz4" or "none"
    flush_period : float
        Seconds between chunk flushes (default 1.0): the chunk in memory is written out by the first
        write after that long, or by ``flush_if_due()`` (the nodes call it from a timer), so a crash
        (SIGKILL, power loss before the OS writes back aside) loses about a second. ``read_run`` recovers
        a file whose footer was never written.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> with RunRecorder(os.path.join(d, "run.mcap")) as rec:
    ...     rec.observation(1_000, [1.0, 0.0, 0.0])
    ...     rec.action(2_000, [0.5])
    >>> r = read_run(os.path.join(d, "run.mcap"))
    >>> r.obs.tolist(), r.action.tolist()
    ([[1.0, 0.0, 0.0]], [[0.5]])

    """

    def __init__(self, path, topics: Optional[Mapping[str, str]] = None, overwrite: bool = False,
                 metadata: Optional[Mapping[str, str]] = None, compression: str = "zstd", flush_period: float = 1.0,
                 qos_depth: int = 10):
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        p = Path(path)
        self.bag_dir: Optional[Path] = None
        if p.suffix == ".mcap":
            self.mcap_path = p
        else:
            self.bag_dir = p
            self.mcap_path = p / f"{p.name}_0.mcap"
        target = self.bag_dir or self.mcap_path
        if target.exists() and not overwrite:
            raise RecordingError(f"{target} exists already; not overwriting (pass overwrite=True)")
        if self.bag_dir is not None:
            if self.bag_dir.exists():
                for f in (self.mcap_path, self.bag_dir / "metadata.yaml"):
                    f.unlink(missing_ok=True)
            self.bag_dir.mkdir(parents=True, exist_ok=True)
        else:
            self.mcap_path.parent.mkdir(parents=True, exist_ok=True)
        names = {"observation": "/salsa/observation", "action": "/salsa/action",
                 "spectral_radius": "/salsa/spectral_radius", "report": "/salsa/report",
                 "episode": "/salsa/episode"}
        for k, v in dict(topics or {}).items():
            if k not in names:
                raise RecordingError(f"unknown topic key {k!r}; known: {sorted(names)}")
            if not isinstance(v, str) or not v.startswith("/"):
                raise RecordingError(f"topic for {k!r} must be an absolute name like '/salsa/{k}', got {v!r}")
            names[k] = v
        self.topics = names
        kinds = {"observation": "std_msgs/msg/Float64MultiArray", "action": "std_msgs/msg/Float64MultiArray",
                 "spectral_radius": "std_msgs/msg/Float64", "report": "salsa_msgs/msg/StabilityReport",
                 "episode": "salsa_msgs/msg/EpisodeEvent"}
        self._types = {names[k]: t for k, t in kinds.items()}
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise RecordingError(f"compression must be one of {sorted(comp)}, got {compression!r}")
        self._lock = threading.Lock()
        self._writer = Writer(str(self.mcap_path), compression=comp[compression])
        self._schemas: dict[str, Any] = {}
        self._channels: set[str] = set()
        self._counts: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._t0: Optional[int] = None
        self._t1: Optional[int] = None
        self._closed = False
        if not (float(flush_period) >= 0.0):
            raise RecordingError(f"flush_period must be >= 0 s, got {flush_period!r}")
        self.flush_period = float(flush_period)
        self.qos_depth = int(qos_depth)  # the publishers' KEEP_LAST depth, recorded as their offered QoS
        self._last_flush = time.monotonic()
        self._unflushed = 0
        if metadata:
            self._writer.add_metadata("salsa_run", {str(k): str(v) for k, v in metadata.items()})

    # --- writing ----------------------------------------------------------------------------
    def write(self, topic: str, stamp_ns: int, message: dict) -> None:
        """Write one message (a dict in the topic's type) with log/publish time ``stamp_ns``."""
        s = _stamp(stamp_ns)
        if topic not in self._types:
            raise RecordingError(f"no type registered for topic {topic!r}; topics: {sorted(self._types)}")
        with self._lock:
            if self._closed:
                raise RecordingError(f"recorder for {self.mcap_path} is closed")
            typ = self._types[topic]
            schema = self._schemas.get(typ)
            if schema is None:
                schema = self._schemas[typ] = self._writer.register_msgdef(typ, MSG_DEFS[typ])
            if topic not in self._channels:
                self._channels.add(topic)
                self._register_channel(topic, typ, schema)
            seq = self._seq.get(topic, 0)
            self._writer.write_message(topic, schema, message, log_time=s, publish_time=s, sequence=seq)
            self._seq[topic] = seq + 1
            self._counts[topic] = self._counts.get(topic, 0) + 1
            self._t0 = s if self._t0 is None else min(self._t0, s)
            self._t1 = s if self._t1 is None else max(self._t1, s)
            self._unflushed += 1
            if time.monotonic() - self._last_flush >= self.flush_period:
                self._flush_locked()

    def flush_if_due(self) -> bool:
        """Write out the chunk in memory if it holds messages older than ``flush_period``; True if it did."""
        with self._lock:
            if self._closed or not self._unflushed or time.monotonic() - self._last_flush < self.flush_period:
                return False
            self._flush_locked()
            return True

    def _flush_locked(self) -> None:
        # mcap's Writer.flush() ends the chunk in progress and flushes the stream; mcap_ros2 keeps that
        # writer as ``_writer`` (the channel registration below relies on it too)
        inner = getattr(self._writer, "_writer", None)
        if inner is not None and hasattr(inner, "flush"):
            inner.flush()
        self._last_flush = time.monotonic()
        self._unflushed = 0

    def _register_channel(self, topic: str, typ: str, schema) -> None:
        """Register the channel with the metadata rosbag2_storage_mcap writes.

        That is offered_qos_profiles and topic_type_hash: rosbags matches a bag's
        connections to its MCAP channels by them, and ``ros2 bag play`` uses the QoS.
        """
        inner = getattr(self._writer, "_writer", None)
        ids = getattr(self._writer, "_channel_ids", None)
        if inner is None or not isinstance(ids, dict):  # mcap_ros2 changed: fall back to a bare channel
            return
        meta = {"offered_qos_profiles": _qos_yaml(typ, self.qos_depth)}
        h = _type_hashes().get(typ)
        if h:
            meta["topic_type_hash"] = h
        ids[topic] = inner.register_channel(topic=topic, message_encoding="cdr", schema_id=schema.id,
                                            metadata=meta)

    def observation(self, stamp_ns: int, vec, label: str = "") -> None:
        """s_t as Float64MultiArray; ``label`` (e.g. the sim's step tag) goes in layout.dim[0].label."""
        self.write(self.topics["observation"], stamp_ns, _multiarray(vec, "observation", label))

    def action(self, stamp_ns: int, vec, label: str = "") -> None:
        """a_t as Float64MultiArray (label as for ``observation``)."""
        self.write(self.topics["action"], stamp_ns, _multiarray(vec, "action", label))

    def spectral_radius(self, stamp_ns: int, value: float) -> None:
        """rho(I + A_t) as std_msgs/Float64."""
        self.write(self.topics["spectral_radius"], stamp_ns, {"data": float(value)})

    def report(self, stamp_ns: int, fields, frame_id: str = "", spectral_radius: bool = True) -> None:
        """Write a StabilityReport from a dict of its fields (or an object with them, e.g. ``monitor_core.Report``).

        Unset fields take the message's neutral defaults (NaN for floats).
        ``stamp_ns`` is the header stamp (when s_t was received).
        Also writes the report's spectral_radius on the Float64 topic unless
        ``spectral_radius=False`` (use that when the node records that topic itself).
        """
        msg = _report_msg(_stamp(stamp_ns), fields, frame_id)
        self.write(self.topics["report"], stamp_ns, msg)
        if spectral_radius:
            self.spectral_radius(stamp_ns, msg["spectral_radius"])

    def episode_event(self, stamp_ns: int, event, episode: int, step: int = 0,
                      episode_return: float = math.nan, seed: int = -1, frame_id: str = "") -> None:
        """Write an EpisodeEvent; ``event`` is 0/1/2 or 'reset'/'terminated'/'truncated'."""
        ev = EPISODE_EVENTS.get(event, event) if isinstance(event, str) else event
        if ev not in (0, 1, 2):
            raise RecordingError(f"event must be one of {EPISODE_EVENTS} or its value, got {event!r}")
        s = _stamp(stamp_ns)
        self.write(self.topics["episode"], s, {"header": _header(s, frame_id), "event": int(ev),
                                               "episode": int(episode), "step": int(step),
                                               "episode_return": float(episode_return),
                                               "seed": int(-1 if seed is None else seed)})

    # --- closing ----------------------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        with self._lock:
            return dict(self._counts)

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes, footer) and, for a bag, write metadata.yaml.

        Idempotent.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            if self.bag_dir is not None:
                self._write_metadata_yaml()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):  # a forgotten close still leaves a readable file
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown)
            pass

    def _write_metadata_yaml(self) -> None:
        import yaml

        t0 = self._t0 or 0
        dur = (self._t1 - self._t0) if self._t0 is not None else 0
        total = sum(self._counts.values())
        hashes = _type_hashes()
        topics = []
        for topic, typ in self._types.items():
            if topic not in self._counts:
                continue  # like ros2 bag: only topics that were recorded
            topics.append({"topic_metadata": {"name": topic, "type": typ, "serialization_format": "cdr",
                                              "offered_qos_profiles": [_qos(typ, self.qos_depth)],
                                              "type_description_hash": hashes.get(typ, "")},
                           "message_count": self._counts[topic]})
        info = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap", "duration": {"nanoseconds": dur},
            "starting_time": {"nanoseconds_since_epoch": t0}, "message_count": total,
            "topics_with_message_count": topics, "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.mcap_path.name],
            "files": [{"path": self.mcap_path.name, "starting_time": {"nanoseconds_since_epoch": t0},
                       "duration": {"nanoseconds": dur}, "message_count": total}],
            "custom_data": {}, "ros_distro": "jazzy"}}
        tmp = self.bag_dir / "metadata.yaml.tmp"
        tmp.write_text(yaml.dump(info, Dumper=_NoAliasDumper, sort_keys=False))
        tmp.replace(self.bag_dir / "metadata.yaml")


def _qos(typ: str, depth: int = 10) -> dict:
    """Return the offered QoS of a topic of type ``typ`` as the shipped nodes publish it (metadata.yaml v9 form)."""
    q = dict(_QOS_RELIABLE, depth=int(depth))
    if typ == "salsa_msgs/msg/EpisodeEvent":
        q["durability"] = "transient_local"
    q.update(copy.deepcopy(_QOS_TAIL))
    return q


def _qos_yaml(typ: str, depth: int = 10) -> str:
    import yaml
    return yaml.dump([_qos(typ, depth)], Dumper=_NoAliasDumper, sort_keys=False)


try:
    import yaml as _yaml

    class _NoAliasDumper(_yaml.SafeDumper):
        """No &id001 anchors: metadata.yaml as ros2 bag writes it."""

        def ignore_aliases(self, data):
            return True
except ImportError:  # pragma: no cover  (pyyaml is an install requirement)
    _NoAliasDumper = None


_HASHES: Optional[dict] = None


def _type_hashes() -> dict[str, str]:
    """RIHS01 type hashes (rosbags computes them from the .msg text); {} without rosbags."""
    global _HASHES
    if _HASHES is None:
        try:
            ts = typestore_with_salsa_msgs()
            _HASHES = {t: ts.hash_rihs01(t) for t in MSG_DEFS}
        except Exception:  # noqa: BLE001  (rosbags is optional: the hash is optional in metadata.yaml)
            _HASHES = {}
    return _HASHES


def typestore_with_salsa_msgs():
    """Return a rosbags Jazzy typestore with salsa_msgs/StabilityReport and EpisodeEvent registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    add = {}
    for name in ("salsa_msgs/msg/StabilityReport", "salsa_msgs/msg/EpisodeEvent"):
        add.update(get_types_from_msg(MSG_TEXTS[name], name))
    ts.register(add)
    return ts


# --- reading ------------------------------------------------------------------------------------
@dataclass
class RunData:
    """A recorded run, aligned per observation (step)."""

    obs: np.ndarray
    """s_t, (T, n)."""
    action: np.ndarray
    """a_t: the controller's response to s_t (the latest action before s_{t+1}, or the one
    with s_t's step tag), (T, m); NaN rows where none was recorded."""
    prev_action: np.ndarray
    """a_{t-1}: the latest action received before s_t, (T, m); NaN rows where none."""
    stamps_ns: np.ndarray
    """Log time of each observation, int64 (T,)."""
    rho: np.ndarray
    """Recorded rho(I + A_t) per step (from the report, else the Float64 topic), NaN where absent."""
    rho_a: np.ndarray
    """Recorded rho(A_t) per step (from the report), NaN where absent."""
    episode: np.ndarray
    """Episode index per step from step tags or episode events; -1 where unknown."""
    step: np.ndarray
    """Step index within the episode from step tags; -1 where unknown."""
    topics: dict = field(default_factory=dict)
    """All topics in the file: name -> message type."""
    reports: list = field(default_factory=list)
    """The decoded reports as dicts (all fields), in file order."""
    episode_events: list = field(default_factory=list)
    """The decoded episode events as dicts."""
    metadata: dict = field(default_factory=dict)
    """MCAP metadata records: name -> dict."""
    source: str = ""

    def __len__(self):
        return int(self.obs.shape[0])


def parse_index(spec) -> Optional[list[int]]:
    """Index selection: None, an int, a list of ints, or text '0,2,5' / '0:3' (slice)."""
    if spec is None or (isinstance(spec, str) and spec.strip() == ""):
        return None
    if isinstance(spec, (int, np.integer)):
        return [int(spec)]
    if isinstance(spec, str):
        s = spec.strip()
        try:
            if ":" in s and "," not in s:
                parts = [int(x) if x else None for x in s.split(":")]
                if len(parts) > 3 or parts[1] is None:
                    raise ValueError
                return list(range(*[p if p is not None else d for p, d in zip(parts, (0, None, 1))]))
            return [int(x) for x in s.split(",")]
        except (TypeError, ValueError):
            raise RecordingError(f"index selection must look like '0,2,5' or '0:3', got {spec!r}") from None
    return [int(x) for x in spec]


def _bag_files(path) -> list[Path]:
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"run file not found: {p}")
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise RecordingError(f"bag directory {p} holds no .mcap or .db3 file")
        return files
    return [p]


def _is_sqlite_bag(path) -> bool:
    p = Path(path)
    return p.is_dir() and not any(p.glob("*.mcap")) and any(p.glob("*.db3"))


def _sqlite_reader(path):
    """Open an sqlite3 rosbag2 directory with rosbags' AnyReader, salsa_msgs types known."""
    from rosbags.highlevel import AnyReader
    try:
        return AnyReader([Path(path)], default_typestore=typestore_with_salsa_msgs())
    except Exception as e:  # noqa: BLE001 - rosbags raises several kinds for a broken bag
        raise RecordingError(f"{path} is not a readable rosbag2 sqlite3 bag: {e}") from None


def _iter_sqlite(path, topics):
    with _sqlite_reader(path) as reader:
        conns = [c for c in reader.connections if c.topic in set(topics)]
        for conn, t, raw in reader.messages(connections=conns):
            try:
                yield conn.topic, int(t), reader.deserialize(raw, conn.msgtype)
            except Exception as e:  # noqa: BLE001
                raise RecordingError(f"cannot decode {conn.topic} in {path}: {type(e).__name__}: {e}") from None


def list_topics(path) -> dict[str, str]:
    """Map topic -> message type of an MCAP file or bag directory."""
    from mcap.reader import make_reader

    out = {}
    if _is_sqlite_bag(path):  # sqlite3 storage: through rosbags' public reader
        with _sqlite_reader(path) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    for f in _bag_files(path):
        if not _has_footer(f):  # no summary to read: the stream's channel records
            schemas, channels, _ = _stream_records(f)
            for ch in channels.values():
                sch = schemas.get(ch.schema_id)
                out[ch.topic] = sch.name if sch is not None else ""
            continue
        with open(f, "rb") as fh:
            try:
                summary = make_reader(fh).get_summary()
            except Exception as e:  # noqa: BLE001
                raise RecordingError(f"{f} is not a readable MCAP file: {e}") from None
            if summary is None:
                continue
            for ch in summary.channels.values():
                sch = summary.schemas.get(ch.schema_id)
                out[ch.topic] = sch.name if sch is not None else ""
    return out


def _field(msg, path: str):
    cur = msg
    for part in path.split("."):
        if not part:
            continue
        cur = cur[int(part)] if part.isdigit() else getattr(cur, part)
    return cur


def _has_footer(f: Path) -> bool:
    """Whether an MCAP file ends in its footer and closing magic (a recorder that was killed leaves neither)."""
    with open(f, "rb") as fh:
        fh.seek(0, 2)
        if fh.tell() < 8 + 8 + 20:
            return False
        fh.seek(-8, 2)
        return fh.read(8) == b"\x89MCAP0\r\n"


def _stream_records(f: Path):
    """(schemas, channels, messages) of an MCAP file read as a stream, up to where it breaks off."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    import warnings
    schemas, channels, messages = {}, {}, []
    with open(f, "rb") as fh:
        head = fh.read(8)
        if not head:
            raise RecordingError(f"{f} is empty: its recorder stopped before anything was flushed")
        if head != b"\x89MCAP0\r\n":
            raise RecordingError(f"{f} is not a readable MCAP file (no MCAP magic at its start)")
        fh.seek(0)
        try:
            for rec in StreamReader(fh).records:  # chunks are opened and their records yielded
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
        except Exception:  # noqa: BLE001 - the cut-off end: a partial record or chunk
            pass
    warnings.warn(f"{f} has no footer (its recorder did not close it): recovered {len(messages)} messages by "
                  f"reading it as a stream", RuntimeWarning, stacklevel=4)
    return schemas, channels, messages


def _recover(f: Path, topics) -> list:
    """Every complete message of an MCAP file without a footer, read as a stream up to where it breaks off."""
    from mcap_ros2.decoder import DecoderFactory
    schemas, channels, messages = _stream_records(f)
    factory, decoders, out = DecoderFactory(), {}, []
    for m in messages:
        ch = channels.get(m.channel_id)
        if ch is None or (topics and ch.topic not in topics):
            continue
        dec = decoders.get(ch.schema_id)
        if dec is None:
            dec = decoders[ch.schema_id] = factory.decoder_for(ch.message_encoding, schemas[ch.schema_id])
        out.append((ch.topic, int(m.log_time), dec(m.data)))
    out.sort(key=lambda x: x[1])
    return out


def _iter(path, topics: Sequence[str]):
    """(topic, log_time_ns, decoded message) of the given topics, in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    if _is_sqlite_bag(path):
        yield from _iter_sqlite(path, topics)
        return
    for f in _bag_files(path):
        if not _has_footer(f):
            yield from _recover(f, topics)
            continue
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            try:
                for _sch, ch, m, dec in reader.iter_decoded_messages(topics=list(topics), log_time_order=True):
                    yield ch.topic, int(m.log_time), dec
            except Exception as e:  # noqa: BLE001
                raise RecordingError(f"cannot decode {f}: {type(e).__name__}: {e}") from None


def _label(msg) -> str:
    try:
        dims = msg.layout.dim
        return str(dims[0].label) if len(dims) else ""
    except AttributeError:
        return ""


def _to_vec(msg, field_path: str, index, topic: str) -> np.ndarray:
    try:
        v = _field(msg, field_path)
    except (AttributeError, IndexError, ValueError, TypeError):
        raise RecordingError(f"topic {topic}: message has no field {field_path!r} "
                             f"(fields: {getattr(msg, '__slots__', '?')})") from None
    a = np.atleast_1d(np.asarray(v, dtype=np.float64)).reshape(-1)
    if index is not None:
        if any(i >= a.size or i < -a.size for i in index):
            raise RecordingError(f"topic {topic}: index {index} out of range for a {a.size}-vector")
        a = a[index]
    return a


def _stack(vecs: list, topic: str) -> np.ndarray:
    sizes = sorted({v.size for v in vecs})
    if len(sizes) > 1:
        raise RecordingError(f"topic {topic}: messages have different lengths {sizes}")
    return np.stack(vecs).astype(np.float64) if vecs else np.zeros((0, 0))


EXECUTED_ACTION_TOPIC = "/salsa/executed_action"
"""Where the shipped parameter files feed the monitor the executed action (the sim publishes it): a recording
of the monitor holds its actions there. ``read_run``'s default action topic /salsa/action falls back to it
when a recording has no /salsa/action."""


def read_run(path, obs_topic: str = "/salsa/observation", action_topic: Optional[str] = "/salsa/action",
             obs_field: str = "data", action_field: str = "data", obs_index=None, action_index=None,
             report_topic: Optional[str] = "/salsa/report", rho_topic: Optional[str] = "/salsa/spectral_radius",
             episode_topic: Optional[str] = "/salsa/episode") -> RunData:
    """Read a run from an MCAP file or rosbag2 (mcap) bag directory into aligned arrays.

    Parameters
    ----------
    path : str or Path
        ``.mcap`` file or bag directory.
    obs_topic, action_topic : str
        Topics of s_t and a_t. ``action_topic=None``: no actions. The default /salsa/action falls back to
        /salsa/executed_action (EXECUTED_ACTION_TOPIC) when the recording has only that.
    obs_field, action_field : str
        Dotted path of the vector field in the message (``data`` for Float64MultiArray).
    obs_index, action_index : optional
        Components to keep (see ``parse_index``), e.g. ``"0:3"``.
    report_topic, rho_topic, episode_topic : str or None
        Optional topics; ignored when absent from the file.

    Raises
    ------
    RecordingError
        Missing file, unreadable MCAP, a configured topic that is not in the
        file (the message names it and lists the topics present), no
        observations, messages of unequal length.

    Notes
    -----
    Alignment: s_t's response a_t is the action with s_t's step tag when tags
    are present, else the latest action logged in [stamp(s_t), stamp(s_{t+1})).
    a_{t-1} is the latest action logged strictly before s_t. A report belongs to
    the observation with the same stamp (header stamp = when s_t was received),
    else to the latest observation logged at or before it.

    """
    present = list_topics(path)
    listing = ", ".join(f"{t} [{ty}]" for t, ty in sorted(present.items())) or "none"
    if action_topic == "/salsa/action" and action_topic not in present and EXECUTED_ACTION_TOPIC in present:
        action_topic = EXECUTED_ACTION_TOPIC  # the shipped monitor's input (issue 27): the default finds it too
    for name, topic in (("obs_topic", obs_topic), ("action_topic", action_topic)):
        if topic is not None and topic not in present:
            raise RecordingError(f"{path}: {name} {topic!r} is not in the recording; topics present: {listing}")
    oi, ai = parse_index(obs_index), parse_index(action_index)
    want = [t for t in (obs_topic, action_topic, report_topic, rho_topic, episode_topic) if t and t in present]
    obs, o_st, o_lab = [], [], []
    act, a_st, a_lab = [], [], []
    reports, r_st, rho_f, rho_f_st, events = [], [], [], [], []
    for topic, t, msg in _iter(path, want):
        if topic == obs_topic:
            obs.append(_to_vec(msg, obs_field, oi, topic))
            o_st.append(t)
            o_lab.append(_label(msg))
        elif topic == action_topic:
            act.append(_to_vec(msg, action_field, ai, topic))
            a_st.append(t)
            a_lab.append(_label(msg))
        elif topic == report_topic:
            d = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in
                 ((k, getattr(msg, k, _REPORT_FIELDS[k][1])) for k in _REPORT_FIELDS)}  # older bags lack some
            st = msg.header.stamp
            d["stamp_ns"] = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            d["frame_id"] = msg.header.frame_id
            d["log_time_ns"] = t
            reports.append(d)
            r_st.append(d["stamp_ns"])
        elif topic == rho_topic:
            rho_f.append(float(msg.data))
            rho_f_st.append(t)
        elif topic == episode_topic:
            st = msg.header.stamp
            events.append({"stamp_ns": int(st.sec) * 1_000_000_000 + int(st.nanosec), "log_time_ns": t,
                           "event": int(msg.event), "episode": int(msg.episode), "step": int(msg.step),
                           "episode_return": float(msg.episode_return), "seed": int(msg.seed)})
    if not obs:
        raise RecordingError(f"{path}: topic {obs_topic!r} has no messages (empty run)")
    obs_arr = _stack(obs, obs_topic)
    T = obs_arr.shape[0]
    stamps = np.asarray(o_st, dtype=np.int64)
    from salsa_ros.runtime.monitor_core import parse_tag  # plain Python, no ROS

    tags = [parse_tag(x) for x in o_lab]
    m = act[0].size if act else 0
    A = _stack(act, action_topic) if act else np.zeros((0, 0))
    action = np.full((T, m), np.nan)
    prev = np.full((T, m), np.nan)
    if act:
        a_stamps = np.asarray(a_st, dtype=np.int64)
        a_tags = [parse_tag(x) for x in a_lab]
        by_tag = {tg: i for i, tg in enumerate(a_tags) if tg is not None}  # latest wins
        for t in range(T):
            j = bisect.bisect_left(a_stamps, stamps[t]) - 1  # latest strictly before s_t
            if j >= 0:
                prev[t] = A[j]
            if tags[t] is not None and tags[t] in by_tag:
                action[t] = A[by_tag[tags[t]]]
                continue
            hi = stamps[t + 1] if t + 1 < T else np.iinfo(np.int64).max
            k = bisect.bisect_left(a_stamps, hi) - 1
            if k >= 0 and a_stamps[k] >= stamps[t]:
                action[t] = A[k]
    rho = np.full(T, np.nan)
    rho_a = np.full(T, np.nan)

    def owner(st: int) -> int:  # the observation a stamped value belongs to
        i = bisect.bisect_right(stamps, st) - 1
        return i

    if reports:
        for d in reports:
            i = owner(d["stamp_ns"])
            if i >= 0:
                rho[i] = d["spectral_radius"]
                rho_a[i] = d["spectral_radius_a"]
    elif rho_f:
        for st, v in zip(rho_f_st, rho_f):
            i = owner(st)
            if i >= 0:
                rho[i] = v
    episode = np.array([tg[0] if tg else -1 for tg in tags], dtype=np.int64)
    step = np.array([tg[1] if tg else -1 for tg in tags], dtype=np.int64)
    if np.all(episode < 0) and events:
        resets = sorted((e["log_time_ns"], e["episode"]) for e in events if e["event"] == EPISODE_EVENTS["reset"])
        if resets:
            rs = [r[0] for r in resets]
            for t in range(T):
                j = bisect.bisect_right(rs, stamps[t]) - 1
                episode[t] = resets[j][1] if j >= 0 else -1
    meta = {}
    try:
        from mcap.reader import make_reader
        for f in _bag_files(path):
            with open(f, "rb") as fh:
                for rec in make_reader(fh).iter_metadata():
                    meta[rec.name] = dict(rec.metadata)
    except Exception:  # noqa: BLE001  (metadata is optional)
        pass
    return RunData(obs_arr, action, prev, stamps, rho, rho_a, episode, step, present, reports, events, meta, str(path))


def now_ns() -> int:
    """Wall-clock nanoseconds (for callers without a ROS clock)."""
    return time.time_ns()
