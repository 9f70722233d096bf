# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Behaviour kept through the lean-runtime change: a run recorded with the code before it, replayed now.

tests/fixtures/pre_lean_run.npz was written by tests/fixtures/make_pre_lean_run.py at commit ef277c6
(model 6757dd0a0057, kept here converted as pendulum_h3_v1.npz with its calibration; torch model file,
three numpy copies of the step, Kreiss in the callback). Replaying its inputs through
today's core must give the same published values to 1e-9: rho(I+A), rho(A), Im and Re of the eigenvalues,
max |Im|, the Kreiss constant (every 20th evaluation), action-Jacobian radius, manifold gap, predicted
action, residual, and the scores, flags and levels of three calibrated detectors. The `salsa` detector is
not compared: its Kreiss feature was dropped (no Kreiss constant per step) and it is recalibrated.

jac_gap (a logistic detector) is replayed with raise/clear steps 1: the code before flagged each step
whose score exceeded the threshold and ignored raise_steps/clear_steps for logistic detectors (the
recording's 1, 5 had no effect); since the alarms issue they apply to every detector
(test_monitor_core.py::test_risk_steps_apply_to_logistic_detectors), and steps 1, 1 are the old behaviour.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "fixtures"))
import make_pre_lean_run as F  # noqa: E402

from salsa_ros import load_model  # noqa: E402

FIXTURE = np.load(HERE / "fixtures" / "pre_lean_run.npz")
DETECTORS = {"rho_persistence": (1.1315, 1.1315, 1, 5), "jac_gap": (1.859, 1.859, 1, 1),
             "rho_a_persistence": (0.6156, 0.6156, 1, 5)}
CALIBRATION = HERE / "fixtures" / "pre_lean_calibration.yaml"


@pytest.fixture(scope="module")
def model():
    m = load_model(HERE / "fixtures" / "pendulum_h3_v1.npz")
    assert m.model_id == str(FIXTURE["model_id"])  # the converted file kept its id
    return m


@pytest.mark.parametrize("detector", sorted(DETECTORS))
def test_replay_equals_the_recording(model, detector):
    res = F.replay(model, FIXTURE["obs"], FIXTURE["act"], FIXTURE["tags"], detector, risk=DETECTORS[detector],
                   kreiss_every=20, action_diagnostics=True, calibration_file=str(CALIBRATION))
    checked = 0
    for k, v in res.items():
        ref = FIXTURE[f"{detector}/{k}"]
        assert v.shape == ref.shape, k
        np.testing.assert_array_equal(np.isnan(v), np.isnan(ref), err_msg=k)
        ok = ~np.isnan(ref)
        np.testing.assert_allclose(v[ok], ref[ok], rtol=0, atol=1e-9, err_msg=k)
        checked += 1
    assert checked == 13
    assert np.isfinite(res["kreiss"][::20]).sum() > 0 and np.isnan(res["kreiss"][1::20]).all()
