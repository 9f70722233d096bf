# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor node as a separate process, driven over DDS by a test harness.

One monitor process serves the tests of this module (its start costs seconds on 2 cores);
before each test the ``fresh`` fixture restores it through its own interfaces: the
``~/reset`` service (a_{t-1}, detector state, counters), the risk parameters, and empty
collectors, so every test sees the same starting state in any order. A mirror
StabilityMonitor in the test process is fed the same messages, so published values can be
compared with the core's exactly.
"""
import math
import time

import numpy as np
import pytest

from ros_utils import (DomainLease, Harness, NodeProcess, child_env, node_cmd, make_small_model,  # noqa: F401
                       harness_factory, procs, ros_domain, wait_until)

pytestmark = pytest.mark.ros

DIAG_RATE = 5.0
STALE = 1.0


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return make_small_model(tmp_path_factory.mktemp("mon_model") / "small.npz")


@pytest.fixture(scope="module")
def levels(model_path):
    """Three observations with well separated rho(I+A) and thresholds between them."""
    from salsa_ros import load_model
    from salsa_ros.runtime.stability import local_stability
    m = load_model(model_path)
    rng = np.random.default_rng(3)
    obs = rng.uniform(-3, 3, size=(2000, 3))
    rho = local_stability(m.dynamics(obs)).spectral_radius
    order = np.argsort(rho)
    lo, mid, hi = (obs[order[int(q * (len(obs) - 1))]] for q in (0.1, 0.5, 0.9))
    r = lambda o: float(local_stability(m.dynamics(o)).spectral_radius)  # noqa: E731
    clear, raise_ = (r(lo) + r(mid)) / 2, (r(mid) + r(hi)) / 2
    assert r(lo) < clear < r(mid) < raise_ < r(hi)
    return dict(lo=lo, mid=mid, hi=hi, clear=clear, raise_=raise_)


@pytest.fixture(scope="module")
def rig(model_path, levels, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Bool, Float64, Float64MultiArray

    from salsa_ros import load_model
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.risk import RiskConfig
    lease = DomainLease()
    log = tmp_path_factory.mktemp("mon_logs") / "monitor.log"
    params = dict(raise_threshold=levels["raise_"], clear_threshold=levels["clear"], raise_steps=3,
                  clear_steps=4, kreiss_every=5)
    args = [f"model_file:={model_path}", f"diagnostics_rate:={DIAG_RATE}", f"stale_timeout:={STALE}",
            "publish_set:=full"]  # eig_imag and at_risk every evaluation, checked below (lean: test_ros_publish_set)
    args += [f"{k}:={v!r}" for k, v in params.items()]
    cmd = node_cmd("monitor_node", *sum((["-p", a] for a in args), []))
    proc = NodeProcess(cmd, child_env(lease.domain_id), log)
    h = Harness(lease.domain_id)
    try:
        rig = dict(proc=proc, h=h, levels=levels, params=params,
                   risk_config=RiskConfig(params["raise_threshold"], params["clear_threshold"], 3, 4),
                   rho=h.collect(Float64, "/salsa/spectral_radius"),
                   imag=h.collect(Float64MultiArray, "/salsa/eig_imag"),
                   risk=h.collect(Bool, "/salsa/at_risk"),
                   report=h.collect(StabilityReport, "/salsa/report"),
                   diag=h.collect(DiagnosticArray, "/diagnostics"),
                   obs=h.publisher(Float64MultiArray, "/salsa/observation"),
                   act=h.publisher(Float64MultiArray, "/salsa/action"),
                   mirror=StabilityMonitor(load_model(model_path),
                                           RiskConfig(params["raise_threshold"], params["clear_threshold"], 3, 4),
                                           kreiss_every=5, stale_timeout=STALE))
        assert proc.wait_for_output(r"monitoring model", 60), proc.output()
        assert h.wait_for_subscribers(rig["obs"], 1, 30) and h.wait_for_subscribers(rig["act"], 1, 30)
        assert h.spin_until(lambda: len(rig["diag"]) > 0, 10), "no /diagnostics from the monitor"
        yield rig
    finally:
        h.close()
        proc.kill()
        lease.release()


def _arr(values, tag=None):
    from salsa_ros.runtime.monitor_core import make_tag
    from salsa_ros.ros.nodes import fill_array
    from std_msgs.msg import Float64MultiArray
    if tag is not None:
        return fill_array(Float64MultiArray(), [float(v) for v in values], make_tag(*tag))
    return Float64MultiArray(data=[float(v) for v in values])


@pytest.fixture(autouse=True)
def fresh(request):
    """Restore the shared monitor before each test that uses it (reset service + default parameters)."""
    if "rig" not in request.fixturenames:
        yield
        return
    rig = request.getfixturevalue("rig")
    from std_srvs.srv import Trigger
    h = rig["h"]
    res = h.set_parameters("monitor", dict(rig["params"]))
    assert all(r.successful for r in res)
    cli = h.node.create_client(Trigger, "/monitor/reset")
    assert h.spin_until(cli.service_is_ready, 20)
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done, 10) and fut.result().success
    h.node.destroy_client(cli)
    h.spin_for(0.3)  # messages published by the previous test are in by now
    for k in ("rho", "imag", "risk", "report", "diag"):
        del rig[k][:]
    rig["mirror"].reset()
    rig["mirror"].reconfigure(risk_config=rig["risk_config"])
    yield


def _diag_values(msg) -> dict:
    st = msg.status[0]
    return {"level": st.level[0] if isinstance(st.level, bytes) else int(st.level), "message": st.message,
            **{kv.key: kv.value for kv in st.values}}


def _wait_diag(rig, pred, timeout=10.0):
    """The first /diagnostics message after now that satisfies pred (or None)."""
    start = len(rig["diag"])
    found = []

    def check():
        for m in rig["diag"][start:]:
            d = _diag_values(m)
            if pred(d):
                found.append(d)
                return True
        return False
    rig["h"].spin_until(check, timeout)
    return found[0] if found else None


def test_action_before_any_observation_is_counted(rig):
    rig["act"].publish(_arr([0.5]))
    rig["mirror"].on_action([0.5])
    d = _wait_diag(rig, lambda d: d["rejected_action_action_before_observation"] == "1")
    assert d is not None, "diagnostics never showed the action before observation"
    assert rig["proc"].alive()


def test_published_values_equal_core_and_risk_flag_raises_and_clears(rig):
    """rho, Im lambda and every report field equal the core's for the same inputs; risk as specified."""
    L = rig["levels"]
    seq = ["lo", "lo", "hi", "hi", "lo", "hi", "hi", "hi", "mid", "mid", "mid", "mid", "mid",
           "lo", "lo", "lo", "mid", "lo", "lo", "lo", "lo"]
    #       raised at the third consecutive hi ----^      not cleared by mid   ^ 3 lo then mid: still raised
    expected_risk = [False] * 7 + [True] * 13 + [False]
    rng = np.random.default_rng(0)
    h, mirror = rig["h"], rig["mirror"]
    rig["act"].publish(_arr([0.5]))  # before any observation: rejected and counted
    mirror.on_action([0.5])
    assert _wait_diag(rig, lambda d: d["rejected_action_action_before_observation"] == "1") is not None
    flags = []
    for k, name in enumerate(seq):
        obs = L[name]
        n_rep = len(rig["report"])
        # step tags pair s_k with a_{k-1} whatever order the two topics deliver in: no sleep needed
        rig["obs"].publish(_arr(obs, (0, k)))
        mine = mirror.on_observation(obs, 0.0, tag=(0, k))
        assert h.spin_until(lambda: len(rig["report"]) > n_rep and len(rig["rho"]) > n_rep
                            and len(rig["imag"]) > n_rep and len(rig["risk"]) > n_rep, 10), f"no report for {k}"
        rep = rig["report"][n_rep]
        assert rig["rho"][n_rep].data == pytest.approx(mine.spectral_radius, abs=1e-9)
        np.testing.assert_allclose(rig["imag"][n_rep].data, mine.eigenvalues.imag, atol=1e-9, rtol=0)
        np.testing.assert_allclose(rep.eig_real, mine.eigenvalues.real, atol=1e-9, rtol=0)
        np.testing.assert_allclose(rep.eig_imag, mine.eigenvalues.imag, atol=1e-9, rtol=0)
        for f in ("spectral_radius", "spectral_radius_a", "max_imag", "risk_score", "action_spectral_radius",
                  "manifold_gap", "action_residual_norm"):
            a, b = getattr(rep, f), getattr(mine, f)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-9), f
        assert ((math.isnan(rep.kreiss) and math.isnan(mine.kreiss))
                or rep.kreiss == pytest.approx(mine.kreiss, rel=1e-9))
        np.testing.assert_allclose(rep.predicted_action, mine.predicted_action, atol=1e-9, rtol=0)
        np.testing.assert_allclose(rep.action_residual, mine.action_residual, atol=1e-9, rtol=0)
        assert (rep.regime, rep.at_risk, rep.risk_level, rep.detector, rep.model_id, rep.seq) == \
               (mine.regime, mine.at_risk, mine.risk_level, mine.detector, mine.model_id, mine.seq)
        assert rig["risk"][n_rep].data == rep.at_risk
        flags.append(rep.at_risk)
        a = rng.uniform(-2, 2, size=1)
        rig["act"].publish(_arr(a, (0, k)))
        mirror.on_action(a, tag=(0, k))
    assert flags == expected_risk
    assert rep.bad_input_count == 1  # the action before the first observation
    assert any(not math.isnan(r.kreiss) for r in rig["report"]), "kreiss_every=5 never computed"


@pytest.mark.parametrize("case", ["nan", "inf", "wrong_length", "empty"])
def test_bad_observation_is_rejected_counted_and_diagnosed(rig, case):
    obs = {"nan": [float("nan"), 0.0, 0.0], "inf": [0.0, float("inf"), 0.0], "wrong_length": [0.0, 1.0],
           "empty": []}[case]
    before = len(rig["report"])
    rig["obs"].publish(_arr(obs))
    d = _wait_diag(rig, lambda d: int(d[f"rejected_observation_{case}"]) >= 1)
    assert d is not None, f"diagnostics never counted {case}"
    assert int(d["bad_input_count"]) == 1
    assert len(rig["report"]) == before, "a bad observation produced a report"
    assert rig["proc"].alive()


@pytest.mark.parametrize("case", ["nan", "wrong_length", "empty"])
def test_bad_action_is_rejected_and_counted(rig, case):
    a = {"nan": [float("nan")], "wrong_length": [0.1, 0.2], "empty": []}[case]
    rig["act"].publish(_arr(a))
    assert _wait_diag(rig, lambda d: int(d[f"rejected_action_{case}"]) >= 1) is not None
    assert rig["proc"].alive()


def test_burst_of_10000_messages_leaves_node_running(rig):
    h = rig["h"]
    d0 = _wait_diag(rig, lambda d: True)
    good, bad = _arr(rig["levels"]["mid"]), _arr([float("nan")] * 3)
    t0 = time.monotonic()
    for i in range(10_000):
        rig["obs"].publish(bad if i % 2 else good)
    burst_s = time.monotonic() - t0
    # the node is still there, answers a fresh observation and has counted what it received
    n = len(rig["report"])
    h.spin_for(1.0)
    rig["obs"].publish(good)
    assert h.spin_until(lambda: len(rig["report"]) > n, 20), "monitor did not answer after the burst"
    assert rig["proc"].alive()
    d = _wait_diag(rig, lambda d: int(d["observations_received"]) > int(d0["observations_received"]) + 10, 20)
    assert d is not None
    assert int(d["rejected_observation_nan"]) > int(d0["rejected_observation_nan"])
    got = int(d["observations_received"]) - int(d0["observations_received"])
    assert got <= 10_001  # never more than was sent (no double counting)
    # every received observation is accounted for exactly once: accepted, rejected by kind, or duplicate
    rejected = sum(int(v) for k, v in d.items() if k.startswith("rejected_observation_"))
    assert int(d["observations_received"]) == (int(d["observations_accepted"]) + rejected + int(d["duplicates"]))
    print(f"burst of 10000 published in {burst_s:.2f} s; monitor received "
          f"{int(d['observations_received']) - int(d0['observations_received'])}")


def test_input_stopping_turns_diagnostics_stale_and_back(rig):
    """Inputs stale: WARN with inputs_stale True from a live monitor; STALE (3) is never published by the
    node (an aggregator uses it for a status that stopped arriving). The status name has no leading slash."""
    d = _wait_diag(rig, lambda d: d["inputs_stale"] == "True", timeout=STALE + 5)
    assert d is not None and d["level"] == 1 and d["message"].startswith("inputs stale: no observation")
    assert rig["diag"][-1].status[0].name == "monitor: SALSA stability"
    rig["obs"].publish(_arr(rig["levels"]["lo"]))
    assert _wait_diag(rig, lambda d: d["inputs_stale"] == "False", timeout=5) is not None
    assert "STALE" in rig["proc"].output()  # logged on the change
    assert not any(_diag_values(m)["level"] == 3 for m in rig["diag"])


def test_runtime_reconfiguration_is_validated(rig):
    h = rig["h"]
    L = rig["levels"]
    ok = h.set_parameters("monitor", {"raise_threshold": L["raise_"] + 0.001, "clear_threshold": L["clear"]})
    assert all(r.successful for r in ok)
    bad = h.set_parameters("monitor", {"clear_threshold": L["raise_"] + 0.5})
    assert not bad[0].successful and "clear_threshold" in bad[0].reason
    out_of_range = h.set_parameters("monitor", {"raise_threshold": 1000.0})
    assert not out_of_range[0].successful
    missing = h.set_parameters("monitor", {"model_file": "/nope.npz"})  # writable, but the file must load
    assert not missing[0].successful and "/nope.npz" in missing[0].reason
    unknown = h.set_parameters("monitor", {"detector": "no_such_detector"})
    assert not unknown[0].successful and "unknown detector" in unknown[0].reason
    got = h.get_parameters("monitor", ["raise_threshold", "clear_threshold"])
    assert got["raise_threshold"] == pytest.approx(L["raise_"] + 0.001)
    d = _wait_diag(rig, lambda d: float(d["raise_threshold"]) == pytest.approx(L["raise_"] + 0.001, rel=1e-5))
    assert d is not None
    assert rig["proc"].alive()


def test_sigint_exits_cleanly(model_path, ros_domain, procs, harness_factory):
    proc = procs(node_cmd("monitor_node", "-p", f"model_file:={model_path}"), ros_domain, "sigint")
    assert proc.wait_for_output("monitoring model", 60), proc.output()
    h = harness_factory(ros_domain)
    pub = h.publisher(type(_arr([0.0])), "/salsa/observation", 100)
    assert h.wait_for_subscribers(pub, 1, 30)
    for _ in range(200):
        pub.publish(_arr([0.1, 0.2, 0.3]))
    h.spin_for(0.5)
    assert proc.sigint(20) == 0, proc.output()
    out = proc.output()
    assert "Traceback" not in out, out
    # logged on change only: far fewer lines than messages handled
    assert len(out.splitlines()) < 40, out


@pytest.mark.parametrize("case", ["missing", "mismatched", "corrupt", "empty_param"])
def test_bad_model_file_fails_at_start_with_one_clear_line(case, model_path, tmp_path, ros_domain, procs):
    args = {"missing": ["-p", f"model_file:={tmp_path / 'nope.npz'}"],
            "mismatched": ["-p", f"model_file:={model_path}", "-p", "expected_obs_dim:=5"],
            "corrupt": ["-p", f"model_file:={tmp_path / 'corrupt.npz'}"],
            "empty_param": []}[case]
    (tmp_path / "corrupt.npz").write_bytes(b"\x00not a model" * 100)
    p = procs(node_cmd("monitor_node", *args) if args else node_cmd("monitor_node"), ros_domain, case)
    rc = p.wait(90)
    out = p.output()
    assert rc not in (None, 0), out
    lines = [x for x in out.splitlines() if x.strip()]
    assert "Traceback" not in out, out
    assert len(lines) == 1 and "cannot start" in lines[0], out
    want = {"missing": "not found", "mismatched": "obs_dim=3, expected 5", "corrupt": "corrupt",
            "empty_param": "model_file is empty"}[case]
    assert want in lines[0], out


def test_runtime_threshold_change_alters_the_risk_flag(rig):
    """The same observations raise the flag only after raise_threshold is lowered below their rho at runtime."""
    L, h = rig["levels"], rig["h"]

    def run(n_before):
        for k in range(3):  # raise_steps 3
            rig["obs"].publish(_arr(L["mid"], (5, k)))
        assert h.spin_until(lambda: len(rig["report"]) >= n_before + 3, 10)
        return [r.at_risk for r in rig["report"][n_before:n_before + 3]]
    assert run(0) == [False, False, False]  # mid is below the raise threshold (between mid and hi)
    # one at a time (set_parameters is not atomic): clear first, so clear <= raise holds at every step
    res = h.set_parameters("monitor", {"clear_threshold": L["clear"] - 0.02, "raise_threshold": L["clear"] - 0.01})
    assert all(r.successful for r in res)
    h.spin_for(0.2)
    assert run(3) == [False, False, True]  # now above it: raised at the third consecutive step
