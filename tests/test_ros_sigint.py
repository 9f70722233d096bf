# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One SIGINT ends every node promptly with exit code 0: right after start and mid-lockstep, repeated.

A controller once sat through its first SIGINT in a tutorial run (a futex wait; a second SIGINT ended it).
The cause: rclpy's signal thread (Jazzy) first triggers the executors' signal guard condition and then
shuts the context down. An executor woken in between sees a valid context and waits again, and a node
with no timer of its own (the controller) then never wakes (salsa_ros.ros.nodes._StopRequest). The window
is microseconds, so the first test widens it on purpose: a preloaded shim delays rcl_shutdown on rclpy's
signal thread by 0.3 s (the real rcl, real rclpy; only the scheduling is made unlucky). The other tests
run several instances at once, signalled together as ``kill -INT $MON $CTL`` does, over several rounds.
"""
import re
import shutil
import signal
import subprocess
import time
import warnings

import pytest

from ros_utils import REPO, harness_factory, node_cmd, procs, ros_domain, ros_model_path  # noqa: F401
from salsa_ros.ros.nodes import TEARDOWN_DEADLINE_S

pytestmark = pytest.mark.ros

TEARDOWN_DUMP = f"Timeout (0:00:{TEARDOWN_DEADLINE_S:02.0f})!"  # faulthandler's first line when the deadline fires
EXIT_S = 20.0
"""A hung node never exits; a healthy one takes under a second idle, 3.3 s at most at load 11 (with torch), and
once more than 10 s in a full ROS series at load 26 (a second series and a busy loop beside it)."""
LATE_S = 30.0
"""After EXIT_S, how much longer a process gets to tell a slow exit from a hang in the failure message."""
ROUNDS = 2
INSTANCES = 3


@pytest.fixture(scope="module")
def torchscript_policy(tmp_path_factory):
    """A TorchScript Pendulum policy (the tutorial's foreign-policy form): a = K s."""
    import torch
    lin = torch.nn.Linear(3, 1, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[-2.0, -0.3, -0.9]]))
    path = tmp_path_factory.mktemp("policy") / "actor.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch 2.13 deprecates jit; the tutorial uses it
        torch.jit.trace(lin, torch.zeros(1, 3)).save(str(path))
    return path


SHIM = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>
/* rcl_shutdown, 0.3 s late when called off the main thread (rclpy's signal thread): the tutorial's
   unlucky scheduling, every time. librcl is loaded RTLD_LOCAL under Python, so look the real one up there. */
int rcl_shutdown(void * context)
{
  static int (*real)(void *) = 0;
  if (!real) {real = (int (*)(void *))dlsym(dlopen("librcl.so", RTLD_LAZY | RTLD_NOLOAD), "rcl_shutdown");}
  if (syscall(SYS_gettid) != getpid()) {
    struct timespec ts = {0, 300000000};
    nanosleep(&ts, 0);
  }
  return real(context);
}
"""


def _build_shim(tmp_path_factory, name: str, source: str):
    """Compile an LD_PRELOAD shim from C source; skip where no C compiler is."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to build the LD_PRELOAD shim")
    d = tmp_path_factory.mktemp(name)
    (d / f"{name}.c").write_text(source)
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", str(d / f"{name}.so"), str(d / f"{name}.c"), "-ldl"],
                   check=True)
    return d / f"{name}.so"


@pytest.fixture(scope="module")
def late_shutdown_shim(tmp_path_factory):
    return _build_shim(tmp_path_factory, "late_shutdown", SHIM)


def _interrupt_together(nodes, limit: float = EXIT_S) -> list:
    """SIGINT to every process at once; returns (exit code, seconds to exit) per process (code None: hung)."""
    t0 = time.monotonic()
    for p in nodes:
        p.proc.send_signal(signal.SIGINT)
    out = []
    for p in nodes:
        code = p.wait(max(0.1, limit - (time.monotonic() - t0)))
        out.append((code, round(time.monotonic() - t0, 2)))
    return out


def _stacks(p) -> str:
    """py-spy's dump of a process's threads where py-spy is installed (the evidence for a hang), else ''."""
    spy = shutil.which("py-spy") or str(REPO / ".venv" / "bin" / "py-spy")
    try:
        return subprocess.run([spy, "dump", "--native", "-p", str(p.pid)], capture_output=True, text=True,
                              timeout=60).stdout[-6000:]
    except (OSError, subprocess.TimeoutExpired):
        return ""


def _check_exits(nodes, results, what: str, limit: float = EXIT_S) -> None:
    for p, (code, took) in zip(nodes, results):
        if code is None:  # slow or hung: its threads now, then LATE_S more to tell which
            stacks = _stacks(p)
            t0 = time.monotonic()
            late = p.wait(LATE_S)
            fate = (f"exited {late} {limit + time.monotonic() - t0:.1f} s after the signal" if late is not None
                    else f"still running {limit + LATE_S:.0f} s after the signal")
            raise AssertionError(f"{what}: no exit within {limit} s of one SIGINT; {fate}\n{stacks}\n"
                                 + p.output()[-3000:])
        if code == 1 and TEARDOWN_DUMP in p.output() and "in destroy_node" in p.output():
            # DDS stuck deleting the participant (rcl_node_fini; processes signalled together, peers going
            # away at once): the node's teardown deadline ended it with every thread's stack, as designed
            print(f"{what}: DDS teardown stuck, ended by the {TEARDOWN_DEADLINE_S:.0f} s deadline after {took} s")
            continue
        assert code == 0, f"{what}: exit {code} after {took} s on one SIGINT\n" + p.output()[-3000:]
        assert "Traceback" not in p.output(), p.output()[-3000:]


def _node_args(kind: str, model, policy, i: int) -> tuple[str, list, str]:
    """(module, ros args, log line that says it is up) of instance ``i`` of a node kind, renamed apart."""
    rename = ["-r", f"__node:=sig_{kind}_{i}"]
    m = f"model_file:={model}"
    if kind == "controller":
        return "controller_node", [*rename, "-p", m], "controlling with model"
    if kind == "controller_policy":
        return "controller_node", [*rename, "-p", m, "-p", f"policy_file:={policy}"], "controlling with model"
    if kind == "monitor":
        return "monitor_node", [*rename, "-p", m], "monitoring model"
    if kind == "monitor_events":
        return "monitor_node", [*rename, "-p", m, "-p", "executor:=events"], "monitoring model"
    if kind == "managed_monitor":
        return "managed_monitor_node", [*rename, "-p", m], "unconfigured"
    if kind == "sim":
        return "sim_node", [*rename, "-p", "env_id:=Pendulum-v1", "-p", "wait_for_subscribers:=1",
                            "-p", f"observation_topic:=sig_{i}/observation"], "lockstep mode"
    raise AssertionError(kind)


KINDS = ["controller", "controller_policy", "sim", "monitor", "monitor_events", "managed_monitor"]


@pytest.mark.parametrize("kind", KINDS)
def test_one_sigint_ends_the_node_when_rclpy_shuts_the_context_down_late(
        ros_domain, procs, ros_model_path, torchscript_policy, late_shutdown_shim, kind):
    """Before the fix the controller never exited here (3 of 3 tries, SALSA model and TorchScript policy:
    still running 5-35 s after the signal, its main thread in rcl_wait) and the sim and the monitors left at
    their next timer (0.8-0.9 s); now each exits as soon as its executor wakes (the TorchScript controller's
    exit took more than 5 s once at load 25: torch's objects in the interpreter's last collection)."""
    module, args, up = _node_args(kind, ros_model_path, torchscript_policy, 0)
    p = procs(node_cmd(module, *args), ros_domain, kind, extra_env={"LD_PRELOAD": str(late_shutdown_shim)})
    assert p.wait_for_output(up, 120), p.output()
    time.sleep(0.5)  # idle in its wait set
    (code, took), = _interrupt_together([p])
    _check_exits([p], [(code, took)], kind)
    print(f"{kind}: exit {took:.2f} s after one SIGINT, rcl_shutdown 0.3 s late")


@pytest.mark.parametrize("kind", KINDS)
def test_one_sigint_right_after_start_ends_the_node(ros_domain, procs, ros_model_path, torchscript_policy, kind):
    times = []
    for r in range(ROUNDS):
        nodes = []
        for i in range(INSTANCES):
            module, args, up = _node_args(kind, ros_model_path, torchscript_policy, i)
            nodes.append((procs(node_cmd(module, *args), ros_domain, f"{kind}{r}_{i}"), up))
        for p, up in nodes:
            assert p.wait_for_output(up, 120), p.output()
        results = _interrupt_together([p for p, _ in nodes])
        _check_exits([p for p, _ in nodes], results, f"{kind} round {r}")
        times += [t for _, t in results]
    print(f"{kind}: exit after one SIGINT in {min(times):.2f}-{max(times):.2f} s ({len(times)} processes)")


def _lockstep(procs, ros_domain, model, policy, tmp_path, r: int, managed: bool):
    """Monitor (recording), controller and a lockstep sim paced on the monitor's reports, as in the tutorial."""
    bag = tmp_path / f"run{r}.mcap"
    reliable = ["-p", "qos_reliability:=reliable", "-p", "qos_depth:=1000"]
    mon_module = "managed_monitor_node" if managed else "monitor_node"
    mon = procs(node_cmd(mon_module, "-p", f"model_file:={model}", *reliable, "-p", f"record_path:={bag}"),
                ros_domain, f"monitor{r}")
    ctl_args = ["-p", f"policy_file:={policy}"] if policy else []
    ctl = procs(node_cmd("controller_node", "-p", f"model_file:={model}", *reliable, *ctl_args),
                ros_domain, f"controller{r}")
    sim = procs(node_cmd("sim_node", "-p", "env_id:=Pendulum-v1", "-p", "max_episodes:=0",
                         "-p", "wait_for_subscribers:=2", "-p", "pace_on_report:=salsa/report",
                         "-p", "qos_depth:=1000"), ros_domain, f"sim{r}")
    return mon, ctl, sim, bag


@pytest.mark.parametrize("variant", ["salsa", "policy_managed"])
def test_one_sigint_mid_lockstep_ends_every_node_and_the_recording_is_closed(
        ros_domain, procs, harness_factory, ros_model_path, torchscript_policy, tmp_path, variant):
    from salsa_msgs.msg import StabilityReport

    from salsa_ros.runtime.recordings import _has_footer, read_run
    managed = variant == "policy_managed"
    policy = torchscript_policy if variant == "policy_managed" else None
    h = harness_factory(ros_domain)
    reports = h.collect(StabilityReport, "/salsa/report")
    times = []
    for r in range(ROUNDS):
        mon, ctl, sim, bag = _lockstep(procs, ros_domain, ros_model_path, policy, tmp_path, r, managed)
        if managed:
            from lifecycle_msgs.msg import Transition
            from lifecycle_msgs.srv import ChangeState
            assert mon.wait_for_output("unconfigured", 120), mon.output()
            cli = h.node.create_client(ChangeState, "/monitor/change_state")
            assert h.spin_until(cli.service_is_ready, 60)
            for t in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
                fut = cli.call_async(ChangeState.Request(transition=Transition(id=t)))
                assert h.spin_until(fut.done, 60) and fut.result().success, mon.output()
            h.node.destroy_client(cli)
        else:
            assert mon.wait_for_output("monitoring model", 120), mon.output()
        assert ctl.wait_for_output("controlling", 120) and sim.wait_for_output("lockstep mode", 120), \
            ctl.output() + sim.output()
        h.spin_for(0.5)  # the previous round's reports still queued here are taken before counting
        n0 = len(reports)  # 40 of this round's: all three nodes up, the sim stepping
        assert h.spin_until(lambda: len(reports) >= n0 + 40, 180), sim.output()[-2000:] + mon.output()[-2000:]
        assert sim.alive() and ctl.alive() and mon.alive()  # mid-lockstep: the sim runs until stopped
        nodes = [mon, ctl, sim]
        results = _interrupt_together(nodes)
        _check_exits(nodes, results, f"{variant} round {r} (monitor, controller, sim)")
        times += [t for _, t in results]
        assert _has_footer(bag)  # the recording was finished, not cut
        run = read_run(bag)
        m = re.search(r"stopped: (\d+) observations evaluated, (\d+) reports handed out", mon.output())
        assert m, mon.output()[-2000:]
        evaluated, emitted = int(m.group(1)), int(m.group(2))
        # every evaluation went out and into the closed file (40 reports were heard before the signal, a few of
        # them maybe the previous round's, taken late by this harness)
        assert 20 <= evaluated == emitted == len(run.obs) == len(run.rho), (evaluated, emitted, len(run.obs))
        if managed:  # the next round's client must not find this round's (gone) server still in the graph: a
            # request sent only to it was never answered (a series beside a busy loop, round 2's configure)
            from lifecycle_msgs.srv import ChangeState
            probe = h.node.create_client(ChangeState, "/monitor/change_state")
            assert h.spin_until(lambda: not probe.service_is_ready(), 60), "the stopped monitor's service stays"
            h.node.destroy_client(probe)
    print(f"{variant}: exit after one SIGINT mid-lockstep in {min(times):.2f}-{max(times):.2f} s")


HANG_SHIM = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdlib.h>
#include <unistd.h>
/* Two teardown hangs that real DDS code has shown (eProsima/Fast-DDS#235, ros2/rclpy#456), on purpose:
   SALSA_HANG=node_fini: rcl_node_fini never returns (a participant's threads that never join, under the GIL);
   SALSA_HANG=exit: a destructor at process exit never returns (a static singleton's teardown). */
int rcl_node_fini(void * node)
{
  static int (*real)(void *) = 0;
  const char * h = getenv("SALSA_HANG");
  if (h && h[0] == 'n') {for (;;) {pause();}}
  if (!real) {real = (int (*)(void *))dlsym(dlopen("librcl.so", RTLD_LAZY | RTLD_NOLOAD), "rcl_node_fini");}
  return real(node);
}
__attribute__((destructor)) static void hang_at_exit(void)
{
  const char * h = getenv("SALSA_HANG");
  if (h && h[0] == 'e') {for (;;) {pause();}}
}
"""


@pytest.fixture(scope="module")
def hang_shim(tmp_path_factory):
    return _build_shim(tmp_path_factory, "hang", HANG_SHIM)


def test_a_teardown_stuck_at_process_exit_does_not_keep_the_node_alive(ros_domain, procs, hang_shim):
    """After one SIGINT everything of the node's is closed in Python, and the process leaves without the
    interpreter's and the C++ destructors' teardown: a destructor that never returns is never reached
    (before: the node ran until killed)."""
    module, args, up = _node_args("sim", None, None, 0)
    p = procs(node_cmd(module, *args), ros_domain, "sim_exit_hang",
              extra_env={"LD_PRELOAD": str(hang_shim), "SALSA_HANG": "exit"})
    assert p.wait_for_output(up, 120), p.output()
    (code, took), = _interrupt_together([p])
    _check_exits([p], [(code, took)], "sim, destructor stuck at exit")


def test_a_teardown_stuck_in_dds_ends_within_the_deadline_with_every_threads_stack(ros_domain, procs, hang_shim):
    """A node teardown that never returns (rcl_node_fini blocked, the GIL held): the process prints where
    each thread is and exits 1 about TEARDOWN_DEADLINE_S after the signal, instead of running for ever."""
    module, args, up = _node_args("sim", None, None, 0)
    p = procs(node_cmd(module, *args), ros_domain, "sim_fini_hang",
              extra_env={"LD_PRELOAD": str(hang_shim), "SALSA_HANG": "node_fini"})
    assert p.wait_for_output(up, 120), p.output()
    (code, took), = _interrupt_together([p], limit=TEARDOWN_DEADLINE_S + EXIT_S)
    assert code == 1, (code, took, p.output()[-3000:])
    assert TEARDOWN_DEADLINE_S - 0.5 <= took <= TEARDOWN_DEADLINE_S + EXIT_S, took
    out = p.output()
    assert TEARDOWN_DUMP in out and "destroy_node" in out, out[-3000:]  # faulthandler's dump: where it sat
