"""Replay a simulated failure episode through the real monitor node: the alarm comes before the failure.

A Pendulum control-loss episode (salsa_ros.ew_scenarios) is simulated offline; its
observations and executed actions are published, tagged step by step, to a monitor
process running the rho_persistence detector with a threshold set at 5% false alarms
on nominal episodes. The node's at_risk must rise at the same step as the offline
detector (salsa_ros.detectors.PersistenceDetector on rho(I + A_t)), after the fault
onset and before the failure.
"""
import os
from pathlib import Path

import numpy as np
import pytest

from ros_utils import DomainLease, Harness, NodeProcess, child_env, node_cmd  # noqa: F401

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
MODEL = Path(os.environ.get("SALSA_EW_MODEL", REPO / "salsa_ros" / "models" / "pendulum_h3.npz"))
K = 3


@pytest.fixture(scope="module")
def episode():
    if not MODEL.exists():
        pytest.skip(f"{MODEL} does not exist (the shipped Pendulum model; SALSA_EW_MODEL overrides)")
    from salsa_ros import load_model
    from salsa_ros import detectors as D
    from salsa_ros import ew_metrics as M
    from salsa_ros import ew_scenarios as S  # noqa: N812
    model = load_model(MODEL)
    fx = D.FeatureExtractor(model, kreiss_every=0)
    nom = S.simulate("pendulum_nominal", model, 900000 + np.arange(40))
    keep = nom.valid & (nom.t_fail < 0)
    det = D.PersistenceDetector("rho", K)
    s_nom = det.score_batch(fx.batch(nom.obs, nom.prev_action))
    thr = M.threshold_at_far(s_nom, np.where(keep, nom.window_start, -1), nom.window_end, 0.05)
    ep = S.simulate("pendulum_control_loss", model, 910000 + np.arange(20))
    rho = fx.batch(ep.obs, ep.prev_action)["rho"]
    for i in np.flatnonzero(ep.failed & (ep.t_onset >= 0)):
        on = D.PersistenceDetector("rho", K, thr, clear_margin=0.0, clear_steps=5)
        flags = [on.update({"rho": r}).alarm for r in rho[i]]  # RiskFlag, as in the node
        t_on, t_fail = int(ep.t_onset[i]), int(ep.t_fail[i])
        if not flags[t_on - 1] and any(flags[t_on:t_fail]):
            return dict(thr=thr, obs=ep.obs[i], act=ep.action[i], t_fail=t_fail, t_onset=t_on,
                        flags=flags[:t_fail + 5])
    pytest.skip("rho_persistence warns in none of 20 control-loss episodes at 5% false alarms for this model")


def _arr(values, label):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray(data=[float(x) for x in values])
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(msg.data), stride=len(msg.data))]
    return msg


def test_replayed_failure_raises_the_alarm_before_the_failure(episode, tmp_path):
    from salsa_msgs.msg import StabilityReport
    from salsa_ros.monitor_core import make_tag
    thr = episode["thr"]
    lease = DomainLease()
    args = [f"model_file:={MODEL}", "detector:=rho_persistence", f"raise_threshold:={thr!r}",
            f"clear_threshold:={thr!r}", f"raise_steps:={K}", "clear_steps:=5", "kreiss_every:=0"]
    proc = NodeProcess(node_cmd("monitor_node", *sum((["-p", a] for a in args), [])), child_env(lease.domain_id),
                       tmp_path / "monitor.log")
    h = Harness(lease.domain_id)
    try:
        from std_msgs.msg import Float64MultiArray
        reports = h.collect(StabilityReport, "/salsa/report")
        pub_o = h.publisher(Float64MultiArray, "/salsa/observation", depth=100)
        pub_a = h.publisher(Float64MultiArray, "/salsa/action", depth=100)
        assert proc.wait_for_output(r"monitoring model", 60), proc.output()
        assert h.wait_for_subscribers(pub_o, 1, 30) and h.wait_for_subscribers(pub_a, 1, 30)
        end = min(len(episode["obs"]), episode["t_fail"] + 5)
        for t in range(end):
            tag = make_tag(1, t)
            n = len(reports)
            pub_o.publish(_arr(episode["obs"][t], tag))
            assert h.spin_until(lambda: len(reports) > n, 10), f"no report for step {t}\n{proc.output()[-2000:]}"
            pub_a.publish(_arr(episode["act"][t], tag))
            h.spin_for(0.005)
        flags = [bool(r.at_risk) for r in reports[-end:]]
        assert flags == episode["flags"][:end]  # the node's RiskFlag == the offline detector, step by step
        first = next(t for t in range(episode["t_onset"], end) if flags[t])
        assert first < episode["t_fail"], "the alarm must come before the failure"
        print(f"alarm {episode['t_fail'] - first} steps ({(episode['t_fail'] - first) * 0.05:.2f} s) before "
              f"the failure, {first - episode['t_onset']} steps after the fault onset")
        assert proc.sigint() == 0
    finally:
        h.close()
        proc.kill()
        lease.release()
