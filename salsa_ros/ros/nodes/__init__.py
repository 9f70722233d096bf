# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ROS 2 nodes of salsa_ros: thin wiring around the pure-Python core.

* ``monitor_node``: the stability monitor (salsa_ros.runtime.monitor_core) on topics;
* ``sim_node``: a gymnasium environment with fault injection (salsa_ros.tools.faults);
* ``controller_node``: a SALSA model acting on observations.

This module holds what the three share: parameter descriptors, QoS from
parameters, the step-tag helpers on Float64MultiArray, and the Jazzy ``main``.
"""
from __future__ import annotations

import functools
import os
import sys
from array import array

# The per-step maths is on 3x3 to 16x16 matrices: BLAS threads add latency jitter and memory, never speed.
# Set before numpy loads its BLAS; a user's explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from salsa_ros.runtime.params_file import node_params  # noqa: E402,F401 - the nodes' and tests' name for it


class StartupError(RuntimeError):
    """A configuration problem found at start; main() logs it as one line and exits 1."""


def describe(description: str, *, fmin=None, fmax=None, imin=None, imax=None, read_only=False,
             additional_constraints: str = "", dynamic_typing: bool = False):
    """Make a ParameterDescriptor with a description and, where given, a range."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=additional_constraints, dynamic_typing=dynamic_typing)
    if fmin is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(fmin), to_value=float(fmax), step=0.0)]
    if imin is not None:
        d.integer_range = [IntegerRange(from_value=int(imin), to_value=int(imax), step=1)]
    return d


def qos(reliability: str, depth: int, durability: str = "volatile"):
    """Make a QoS profile from parameter values.

    Reliability 'reliable' or 'best_effort', KEEP_LAST ``depth``, durability
    'volatile' or 'transient_local' (late joiners get the last ``depth`` messages).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    rel = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}.get(reliability)
    if rel is None:
        raise StartupError(f"qos_reliability must be 'reliable' or 'best_effort', got {reliability!r}")
    dur = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[durability]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=rel, durability=dur)


def check_topic_names(node, names) -> None:
    """Raise StartupError naming the parameter for the first of ``names`` whose value is not a valid topic name."""
    from rclpy.exceptions import NameValidationException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.validate_topic_name import validate_topic_name
    for param in names:
        value = node.get_parameter(param).value
        try:
            validate_topic_name(value)
            node.resolve_topic_name(value)  # what only the expanded name shows (a repeated '/')
        except (NameValidationException, _rclpy.RCLError) as e:
            reason = str(e).splitlines()[0]
            reason = reason.removeprefix("Invalid topic name: ").removeprefix("failed to resolve name: ")
            reason = reason.split(", at /")[0].rstrip(":")  # rcl appends its source location
            raise StartupError(f"{param} {value!r} is not a valid topic name: {reason}") from None


def qos_overrides():
    """Return rclpy's standard QoS override options for a publisher or subscription.

    The parameters ``qos_overrides.<topic>.<publisher|subscription>.<policy>``,
    set at start with -p or a params file, win over our defaults.
    """
    from rclpy.qos_overriding_options import QoSOverridingOptions
    return QoSOverridingOptions.with_default_policies()


def steady_clock():
    """Return a steady clock for timers and timeouts: with use_sim_time a dead sim freezes ROS time, not this."""
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def declare_model_parameters(node, description: str, model_read_only: bool = True) -> None:
    """model_file and the two expected dimensions, shared by the monitor and the controller."""
    P = node.declare_parameter
    P("model_file", "", describe(description, read_only=model_read_only))
    P("expected_obs_dim", 0, describe("Refuse a model whose obs_dim differs (0: accept any).",
                                      imin=0, imax=100000, read_only=True))
    P("expected_action_dim", 0, describe("Refuse a model whose action_dim differs (0: accept any).",
                                         imin=0, imax=100000, read_only=True))


def load_model_from_parameters(node):
    """load_model() of the node's model_file, checked against its expected dimensions.

    Raises StartupError for an empty model_file and ModelFileError (one clear line,
    turned into exit code 1 by spin_main) for a bad or mismatched file.
    """
    from salsa_ros.runtime.model_file import load_model
    g = lambda n: node.get_parameter(n).value  # noqa: E731
    if not g("model_file"):
        raise StartupError("parameter model_file is empty; set it with -p model_file:=PATH")
    return load_model(g("model_file"), expected_obs_dim=g("expected_obs_dim") or None,
                      expected_action_dim=g("expected_action_dim") or None)


_PARAMS_FILES: list = []
"""The --params-file paths of this process's command line (set by spin_main)."""


def params_files(argv) -> list:
    """Return the paths given with ``--params-file`` after ``--ros-args`` in ``argv``."""
    if "--ros-args" not in argv:
        return []
    rest = argv[argv.index("--ros-args") + 1:]
    return [rest[i + 1] for i, a in enumerate(rest[:-1]) if a == "--params-file"]


def inherit_params_of(node, default_name: str) -> list:
    """Give a node renamed with ``-r __node:=NAME`` its params files' ``/**/<default_name>`` section too.

    rcl applies ``/**/monitor`` only to a node called monitor, so the rename that the duplicate-name
    error recommends would drop the model file and every setting. Values given for the new name (in a
    file or with -p) win. Call before declaring parameters; returns the names taken over.
    """
    if node.get_name() == default_name or not _PARAMS_FILES:
        return []
    from rclpy.parameter import Parameter
    own = node._parameter_overrides  # rclpy's overrides for this node: the new name's sections and -p values
    taken = []
    for path in _PARAMS_FILES:
        try:
            values = node_params(path, default_name)
        except Exception:  # noqa: BLE001 - rcl parsed the file already; a problem here only loses the fallback
            continue
        for k, v in values.items():
            if k not in own and v is not None:
                own[k] = Parameter(k, value=v)
                taken.append(k)
    return taken


MESSAGE_TYPES = ("multiarray", "stamped")
"""The shipped nodes' observation/action types: std_msgs/Float64MultiArray with the step tag in
layout.dim[0].label, or salsa_msgs/Observation and Action (std_msgs/Header, episode, step, data)."""


def loop_types(kind: str):
    """(observation class, action class) of ``message_type`` ``kind`` (multiarray | stamped)."""
    if kind == "stamped":
        from salsa_msgs.msg import Action, Observation
        return Observation, Action
    if kind == "multiarray":
        from std_msgs.msg import Float64MultiArray
        return Float64MultiArray, Float64MultiArray
    raise StartupError(f"message_type must be one of {MESSAGE_TYPES}, got {kind!r}")


def msg_tag(msg):
    """Return (episode, step) of an Observation/Action, or from a Float64MultiArray's step-tag label, or None."""
    if hasattr(msg, "episode") and hasattr(msg, "header"):  # salsa_msgs/Observation, Action
        return int(msg.episode), int(msg.step)
    from salsa_ros.runtime.monitor_core import parse_tag
    dims = msg.layout.dim
    return parse_tag(dims[0].label) if len(dims) else None


def loop_message(cls, values, tag, stamp=None):
    """Build an observation or action message of class ``cls`` holding ``values`` and the step tag ``tag``."""
    if cls.__name__ == "Float64MultiArray":
        from salsa_ros.runtime.monitor_core import make_tag
        return fill_array(cls(), values, make_tag(*tag) if tag is not None else "")
    m = cls()
    m.data = as_array(values)
    m.episode, m.step = (int(tag[0]), int(tag[1])) if tag is not None else (0, 0)
    if stamp is not None:
        m.header.stamp = stamp
    return m


def fill_array(msg, values, label: str = ""):
    """Put a float vector into a Float64MultiArray, with a one-dimension layout labelled ``label``."""
    from std_msgs.msg import MultiArrayDimension
    v = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    msg.data = array("d", v.tobytes())
    msg.layout.dim = [MultiArrayDimension(label=label, size=v.size, stride=v.size)]
    return msg


def as_array(values) -> array:
    """Convert a float64 vector to the array.array that rosidl float64[] fields hold (fast path)."""
    return array("d", np.ascontiguousarray(values, dtype=np.float64).reshape(-1).tobytes())


def _usage(node_cls, name: str) -> str:
    import inspect
    doc = inspect.getdoc(sys.modules[node_cls.__module__]) or ""
    return (f"usage: ros2 run salsa_ros {name} [--ros-args -p NAME:=VALUE ... | --params-file FILE]\n\n{doc}\n\n"
            f"Parameters, with descriptions and ranges: `ros2 param describe /{name} <name>` on a running node, "
            f"or config/*.yaml.")


@functools.lru_cache(maxsize=None)
def quiet_single_threaded_executor():
    """Return rclpy's SingleThreadedExecutor with a class-level ``_sigint_gc = None`` (made once, on first use).

    rclpy's ``Executor.__del__`` reads ``self._sigint_gc``, which ``__init__`` sets last; a SIGINT that shuts
    the context down while the executor is being built makes ``__init__`` raise (handled as a stop), and the
    half-built object's ``__del__`` then printed "Exception ignored ... AttributeError: _sigint_gc" at exit (a
    fresh-clone run of tests/test_ros_sigint.py, a sim signalled 0.07 s after start).
    """
    from rclpy.executors import SingleThreadedExecutor

    class QuietSingleThreadedExecutor(SingleThreadedExecutor):
        _sigint_gc = None

    return QuietSingleThreadedExecutor


def spin_main(node_cls, args=None, name: str = "node", until_done: bool = False) -> int:
    """Jazzy main(): init, build the node, spin, clean up; returns the exit code.

    A StartupError or salsa_ros.ModelFileError raised while building the node
    is logged as one line and gives exit code 1. SIGINT or SIGTERM gives exit code 0, promptly: the
    spin loop ends on our own stop request, not only on rclpy's context shutdown (see _StopRequest).
    ``until_done`` spins until ``node.done`` is True (then exit code 0).
    """
    import rclpy
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  NameValidationException)
    from rclpy.executors import ExternalShutdownException

    from salsa_ros.runtime.model_file import ModelFileError

    argv = sys.argv[1:] if args is None else list(args)
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        # Answer --help without joining the ROS graph: no DDS traffic for a usage question.
        print(_usage(node_cls, name))
        return 0
    stop = _defer_sigint()
    _PARAMS_FILES[:] = params_files(argv)
    try:
        rclpy.init(args=args)
    except Exception as e:  # noqa: BLE001 - RCLError: e.g. a -p value that is not valid YAML
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "params file" in first:  # a YAML error in --params-file: the bracket hint would mislead
            hint = "check the file's YAML near the line named (and that it is keyed /**: or /**/<node>:)"
        else:
            hint = ("quote list items that contain brackets, e.g. "
                    "-p \"observation_fields:=['position[0]', 'velocity[0]']\"")
        print(f"[FATAL] [{name}]: cannot start: bad --ros-args ({first}); {hint}", file=sys.stderr)
        return 1
    node = None
    code = 0
    try:
        try:
            node = node_cls()
        except (StartupError, ModelFileError, ValueError, InvalidParameterTypeException,
                InvalidParameterValueException, NameValidationException) as e:
            text = " ".join(x.strip() for x in str(e).splitlines()[:2])  # rclpy's name errors: reason, then name
            rclpy.logging.get_logger(name).fatal(f"cannot start: {text}")
            return 1
        except Exception:  # noqa: BLE001 - a signal during start shut the context down under the constructor
            if stop.requested and not rclpy.ok():
                return 0
            raise
        kind = getattr(node, "executor_kind", "single")
        if kind == "events":
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        else:
            executor = quiet_single_threaded_executor()()
        executor.add_node(node)
        if kind != "events":  # the EventsExecutor refuses guard conditions; its loop below wakes every 0.1 s anyway
            stop.attach(node)
        running = lambda: rclpy.ok() and not stop.requested  # noqa: E731
        if until_done:
            while running() and not node.done:
                executor.spin_once(timeout_sec=0.05)
            if node.done:
                node.finish(executor)
        elif kind == "events":
            # EventsExecutor.spin() does not return on SIGINT here; short spin_once calls do.
            while running():
                executor.spin_once(timeout_sec=0.1)
        else:
            while running():  # not executor.spin(): it stops only when rclpy's context shutdown is seen
                executor.spin_once()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as e:  # noqa: BLE001
        # SIGINT/SIGTERM: rclpy's handler shuts the context down; an executor caught between its ok() check
        # and building the next wait set raises RCLError ("context is not valid"), and one caught inside
        # take_message a pybind11 RuntimeError ("Unable to convert call argument '0'"), instead of
        # ExternalShutdownException. That is the same shutdown, not a failure; an exception from our own
        # callbacks (its innermost frame outside rclpy) is raised whatever the context's state.
        if rclpy.ok() or not _raised_inside_rclpy(e):
            raise
    finally:
        if stop.requested:  # a teardown stuck in DDS ends the process with its stacks, not never
            _arm_teardown_deadline()
        if node is not None:
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except Exception:  # noqa: BLE001 - RCLError "rcl_shutdown already called": rclpy's signal thread
            if not stop.requested:  # shut the context down between try_shutdown's check and its call
                raise
    if stop.requested:
        _exit_now(code)
    return code


TEARDOWN_DEADLINE_S = 10.0
"""After a stop request, the longest the node's own teardown (recorder and worker closed, DDS entities
destroyed, the context shut down) may take before the process prints every thread's stack and exits with
code 1. A healthy teardown takes well under a second; launch's default escalation is SIGTERM 5 s after
SIGINT and SIGKILL 5 s later."""


def _arm_teardown_deadline(seconds: float = TEARDOWN_DEADLINE_S) -> None:
    """Arm faulthandler's timer: dump every thread's stack and exit 1 after ``seconds``.

    A C thread that needs no GIL, so it fires even when the main thread sits in DDS code holding it (what
    a CI run once showed as a sim still running 50 s after one SIGINT, with no Python left to tell where).
    """
    import faulthandler
    faulthandler.dump_traceback_later(seconds, exit=True, file=sys.stderr)


def _exit_now(code: int) -> None:
    """End the process after a stop request without the interpreter's own teardown.

    Everything of ours is closed by then (the recorder's file, the Kreiss worker, the node's DDS entities,
    the context). What the interpreter's teardown and C++ static destructors would still do is release
    DDS and rclpy singletons, which is where a node can hang on exit beyond any Python-level deadline
    (faulthandler is off by then); the kernel releases the same memory and sockets. C stdio is flushed
    first: rcutils writes the last log lines there.
    """
    import ctypes
    import faulthandler
    faulthandler.cancel_dump_traceback_later()
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
    os._exit(code)


class _StopRequest:
    """A SIGINT or SIGTERM seen by this process: ``requested``, and a wake-up of the spin loop.

    rclpy's handler (chained to ours) shuts the context down and triggers the executors' signal guard
    condition from a helper thread, in that thread's own order. An executor woken by the guard before the
    shutdown lands sees a valid context, waits again, and with no timer of its own (the controller) sleeps
    for ever: the controller that a tutorial run left hanging on its first SIGINT until a second one. Our
    handler runs in the main thread as soon as that wake-up returns it to Python; it records the request
    and triggers a guard condition of the node, whose (empty) callback is work: ``spin_once`` returns and
    the loop, which checks ``requested``, ends whatever the context's state.
    """

    def __init__(self):
        self.requested = False
        self._guard = None

    def attach(self, node) -> None:
        self._guard = node.create_guard_condition(lambda: None)
        if self.requested:
            self._guard.trigger()

    def __call__(self, signum, frame) -> None:
        if self.requested:  # a second signal while shutting down interrupts whatever runs
            raise KeyboardInterrupt
        self.requested = True
        if self._guard is not None:
            self._guard.trigger()


def _defer_sigint() -> _StopRequest:
    """Let SIGINT and SIGTERM stop the node between callbacks, never inside one; returns the request.

    Python's default SIGINT handler raises KeyboardInterrupt wherever the main thread is, e.g. in the
    middle of a recorder write (the likely cause of a closed MCAP file once found unreadable after SIGINT
    under load). Ours records the first signal and wakes the spin loop, which ends after the callback
    under way; rclpy's handler, installed by rclpy.init on top and chained to ours, still shuts the
    context down. A second signal raises KeyboardInterrupt (a second Ctrl-C while shutting down still
    interrupts). Install before rclpy.init.
    """
    import signal
    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    return stop


def _raised_inside_rclpy(e: BaseException) -> bool:
    """Tell whether the innermost frame of ``e``'s traceback is rclpy's own code."""
    import traceback
    frames = traceback.extract_tb(e.__traceback__)
    return bool(frames) and f"{os.sep}rclpy{os.sep}" in frames[-1].filename


def main_exit(fn):
    """``sys.exit(fn())`` for ``python -m`` entry."""
    sys.exit(fn())
