# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Simulated failures and nominal runs replayed through the real monitor node with the shipped configuration.

The episodes are fixed before any detector is run: the control-loss episode is the first seed from
910000 on whose pendulum falls after the fault (ground truth from the physics, salsa_ros.tools.ew_scenarios);
the nominal episodes are seeds 920000-920009. Observations and executed actions are published,
tagged step by step, to a monitor process started with config/pendulum.yaml (its detector, thresholds
and calibration). The node's at_risk must rise after the fault onset and before the failure, and on the
nominal episodes alarm in no more episodes than the calibrated false-alarm rate allows (binomial bound).
"""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ros_utils import DomainLease, Harness, NodeProcess, child_env, node_cmd  # noqa: F401
from salsa_ros.ros.nodes import node_params

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
PARAMS = node_params(REPO / "config" / "pendulum.yaml", "monitor")
MODEL = REPO / PARAMS["model_file"]
FAULT_SEEDS = 910000 + np.arange(50)
NOMINAL_SEEDS = 920000 + np.arange(10)


@pytest.fixture(scope="module")
def episodes():
    from salsa_ros import load_model
    from salsa_ros.tools import ew_scenarios as S  # noqa: N812
    model = load_model(MODEL)
    ep = S.simulate("pendulum_control_loss", model, FAULT_SEEDS)
    i = int(np.flatnonzero(ep.failed & (ep.t_onset >= 0))[0])  # the first that falls: physics, not the detector
    nom = S.simulate("pendulum_nominal", model, NOMINAL_SEEDS)
    return {"fault": dict(obs=ep.obs[i], act=ep.action[i], t_fail=int(ep.t_fail[i]), t_onset=int(ep.t_onset[i]),
                          t_arm=int(ep.t_arm[i]), seed=int(ep.seeds[i])),
            "nominal": [dict(obs=nom.obs[j], act=nom.action[j], t_arm=int(nom.t_arm[j]), seed=int(nom.seeds[j]))
                        for j in range(len(NOMINAL_SEEDS)) if nom.valid[j] and nom.t_fail[j] < 0]}


def _arr(values, label):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray(data=[float(x) for x in values])
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(msg.data), stride=len(msg.data))]
    return msg


@pytest.fixture(scope="module")
def monitor(tmp_path_factory):
    from salsa_msgs.msg import StabilityReport
    from std_msgs.msg import Float64MultiArray
    lease = DomainLease()
    log = tmp_path_factory.mktemp("ew") / "monitor.log"
    proc = NodeProcess(node_cmd("monitor_node", "--params-file", "config/pendulum.yaml", "-p", "kreiss_every:=0"),
                       child_env(lease.domain_id), log)
    h = Harness(lease.domain_id)
    reports = h.collect(StabilityReport, "/salsa/report")
    pub_o = h.publisher(Float64MultiArray, "/salsa/observation", depth=100)
    pub_a = h.publisher(Float64MultiArray, "/" + PARAMS["action_topic"], depth=100)  # the executed action
    assert proc.wait_for_output(r"monitoring model", 60), proc.output()
    assert h.wait_for_subscribers(pub_o, 1, 30) and h.wait_for_subscribers(pub_a, 1, 30)

    def replay(ep, episode_id):
        """Publish one episode in lockstep (each observation's report before its action); the at_risk flags."""
        from salsa_ros.runtime.monitor_core import make_tag
        flags = []
        for t in range(len(ep["obs"])):
            tag = make_tag(episode_id, t)
            n = len(reports)
            pub_o.publish(_arr(ep["obs"][t], tag))
            assert h.spin_until(lambda: len(reports) > n, 10), f"no report for step {t}\n{proc.output()[-2000:]}"
            flags.append(bool(reports[-1].at_risk))
            pub_a.publish(_arr(ep["act"][t], tag))
        return flags

    try:
        yield replay, proc
    finally:
        h.close()
        proc.kill()
        lease.release()


def test_the_alarm_comes_after_the_fault_and_before_the_failure(episodes, monitor):
    replay, proc = monitor
    ep = episodes["fault"]
    flags = replay(ep, 1)
    on, fail = ep["t_onset"], ep["t_fail"]
    first = next((t for t in range(on, fail) if flags[t]), None)
    assert first is not None, f"no alarm between the fault onset {on} and the failure {fail} (seed {ep['seed']})"
    print(f"seed {ep['seed']}: alarm {fail - first} steps ({(fail - first) * 0.05:.2f} s) before the failure, "
          f"{first - on} steps after the onset; detector {PARAMS['detector']}")


def test_nominal_alarms_stay_within_the_calibrated_rate(episodes, monitor):
    """Calibrated at FAR = 5% of nominal episodes (upright window): with n episodes, P(more than k alarm) < 1%."""
    from scipy.stats import binom
    replay, proc = monitor
    n = len(episodes["nominal"])
    assert n >= 8, "most fixed nominal seeds settle upright"
    alarmed = 0
    for j, ep in enumerate(episodes["nominal"]):
        flags = replay(ep, 10 + j)
        alarmed += any(flags[ep["t_arm"]:])
    far = yaml.safe_load((REPO / "config" / "early_warning.yaml").read_text())["far"]
    k = int(binom.ppf(0.99, n, far))
    assert alarmed <= k, f"{alarmed} of {n} nominal episodes alarmed (calibrated {far:.0%}: at most {k} at 99%)"
    assert math.isfinite(far)
