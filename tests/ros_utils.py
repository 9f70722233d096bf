# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Helpers for tests that start real ROS 2 nodes as processes and talk to them with rclpy.

* ``DomainLease`` / the ``ros_domain`` fixture: a ROS_DOMAIN_ID from 20-101 held with a
  file lock, so parallel test runs on this machine never share a domain.
* ``NodeProcess``: a child process (its own session) with output to a file,
  ``wait_for_output``, ``sigint`` (returns the exit code) and ``kill``.
* ``Harness``: an rclpy node in its own Context on the test's domain, with
  collecting subscriptions, ``spin_until(predicate, timeout)`` and parameter services.
* fixtures ``procs`` (start processes; every one is killed at teardown) and
  ``ros_model_path`` (a small SALSA model file made once per session).

Every child gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: DDS stays on loopback.
"""
from __future__ import annotations

import fcntl
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before any rclpy.init in this process

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
LOCK_DIR = Path("/tmp/salsa_ros_test_domains")

__all__ = ["REPO", "PY", "DomainLease", "NodeProcess", "Harness", "child_env", "node_cmd",
           "ros_domain", "procs", "ros_model_path", "harness_factory", "make_small_model", "wait_until"]


def wait_until(pred, timeout: float, interval: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(interval)
    return bool(pred())


class DomainLease:
    """Hold a ROS_DOMAIN_ID in [lo, hi] exclusively (among processes using this lock dir)."""

    def __init__(self, lo: int = 20, hi: int = 101):  # ROS 2 documents 0-101 as safe on Linux
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(range(lo, hi + 1))
        random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(ids)
        for d in ids:
            f = open(LOCK_DIR / f"{d}.lock", "w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            self.domain_id, self._f = d, f
            return
        raise RuntimeError(f"no free ROS_DOMAIN_ID in [{lo}, {hi}]")

    def release(self) -> None:
        if self._f is not None:
            fcntl.flock(self._f, fcntl.LOCK_UN)
            self._f.close()
            self._f = None


def child_env(domain_id: int, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id),
                "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"})
    # Let the child's own .pth bootstrap set LD_LIBRARY_PATH (matters for another venv's Python).
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env.update(extra or {})
    return env


def node_cmd(module: str, *ros_args: str) -> list[str]:
    """[python, -m, salsa_ros.ros.nodes.<module>, --ros-args, ...]."""
    cmd = [PY, "-m", f"salsa_ros.ros.nodes.{module}"]
    return cmd + (["--ros-args", *ros_args] if ros_args else [])


class NodeProcess:
    """A node (or any command) in its own process session, output captured to a file."""

    def __init__(self, cmd: list[str], env: dict, log_path: Path, cwd: Path = REPO):
        self.cmd = cmd
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for_output(self, pattern: str, timeout: float = 30.0) -> bool:
        rx = re.compile(pattern)
        return wait_until(lambda: bool(rx.search(self.output())) or not self.alive(), timeout, 0.1) \
            and bool(rx.search(self.output()))

    def wait(self, timeout: float = 30.0) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def sigint(self, timeout: float = 15.0) -> int | None:
        """Send SIGINT to the process (not its group); the exit code, or None if it did not exit."""
        if self.alive():
            self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: only its children
            except ProcessLookupError:
                pass
            self.proc.wait(10)
        self._log.close()


class Harness:
    """An rclpy node in a private Context on ``domain_id``, for the test process."""

    def __init__(self, domain_id: int, name: str = "test_harness"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}

    def collect(self, msg_type, topic: str, depth: int = 1000, key: str | None = None, qos=None) -> list:
        """Subscribe and append every message to a list (returned, also in .received[key or topic])."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        buf = self.received.setdefault(key or topic, [])
        q = qos or QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(msg_type, topic, buf.append, q)
        return buf

    def publisher(self, msg_type, topic: str, depth: int = 10):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        return self.node.create_publisher(msg_type, topic,
                                          QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(pred())

    def wait_for_subscribers(self, pub, n: int = 1, timeout: float = 30.0) -> bool:
        return self.spin_until(lambda: pub.get_subscription_count() >= n, timeout)

    def set_parameters(self, node_name: str, values: dict, timeout: float = 10.0):
        """Call <node>/set_parameters; returns the list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        cli = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        try:
            assert self.spin_until(cli.service_is_ready, timeout), f"/{node_name}/set_parameters not available"
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            fut = cli.call_async(req)
            assert self.spin_until(fut.done, timeout), "set_parameters timed out"
            return fut.result().results
        finally:
            self.node.destroy_client(cli)

    def get_parameters(self, node_name: str, names: list[str], timeout: float = 10.0) -> dict:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        cli = self.node.create_client(GetParameters, f"/{node_name}/get_parameters")
        try:
            assert self.spin_until(cli.service_is_ready, timeout), f"/{node_name}/get_parameters not available"
            fut = cli.call_async(GetParameters.Request(names=names))
            assert self.spin_until(fut.done, timeout), "get_parameters timed out"
            return {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values)}
        finally:
            self.node.destroy_client(cli)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


def make_small_model(path, obs_dim: int = 3, action_dim: int = 1, seed: int = 0, env_id: str = "Pendulum-v1"):
    """A small SALSA model file (autoencoder briefly pretrained; dynamics network random)."""
    import torch

    from salsa_ros import save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet, pretrain_autoencoder
    torch.manual_seed(seed)
    cfg = SalsaConfig(obs_dim=obs_dim, action_dim=action_dim, latent_dim=3,
                      action_low=[-2.0] * action_dim, action_high=[2.0] * action_dim,
                      encoder_hidden=[16, 16], decoder_hidden=[32, 32], dynamics_hidden=[32, 32])
    net = SalsaNet(cfg)
    info = pretrain_autoencoder(net, steps=300, batch_size=256, seed=seed)
    save_model(path, net, env_id, provenance={"command": "tests/ros_utils.make_small_model", "seed": seed,
                                              "recon_mse": info["recon_mse"]})
    return Path(path)


# --- fixtures ------------------------------------------------------------------------------------------
@pytest.fixture
def ros_domain():
    lease = DomainLease()
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def procs(tmp_path):
    """Factory: procs(cmd, domain_id, name, extra_env=None, cwd=REPO) -> NodeProcess; all killed at teardown."""
    started: list[NodeProcess] = []

    def start(cmd, domain_id, name="node", extra_env=None, cwd=REPO):
        p = NodeProcess(cmd, child_env(domain_id, extra_env), tmp_path / f"{name}-{len(started)}.log", cwd)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in started:
            p.kill()


@pytest.fixture
def harness_factory():
    made: list[Harness] = []

    def make(domain_id, name="test_harness"):
        h = Harness(domain_id, name)
        made.append(h)
        return h

    try:
        yield make
    finally:
        for h in made:
            h.close()


@pytest.fixture(scope="session")
def ros_model_path(tmp_path_factory):
    return make_small_model(tmp_path_factory.mktemp("ros_models") / "small.npz")
