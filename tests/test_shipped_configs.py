# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The shipped CartPole, LunarLander and BipedalWalker models run through the monitor core with their config files."""
from pathlib import Path

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.ros.nodes import node_params
from salsa_ros.runtime.monitor_core import Report, StabilityMonitor
from salsa_ros.runtime.risk import RiskConfig

REPO = Path(__file__).resolve().parents[1]
# config -> (steps run, steps required, largest manifold gap at the last step, flag must stay down)
CASES = {
    # the whole 1000-step noise-free balancing episode: the calibrated obs_novelty stays under its threshold
    "cartpole.yaml": (1000, 1000, 0.5, True),
    "lunarlander.yaml": (1000, 51, 0.5, False),
    # a whole walk (up to 1600 steps)
    "bipedalwalker.yaml": (1600, 51, 0.5, False),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_config_matches_the_model_and_the_env(name):
    cfg = REPO / "config" / name
    mon, sim = node_params(cfg, "monitor"), node_params(cfg, "sim")
    m = load_model(REPO / mon["model_file"], expected_obs_dim=mon["expected_obs_dim"],
                   expected_action_dim=mon["expected_action_dim"], expected_env_id=sim["env_id"])
    assert node_params(cfg, "controller")["model_file"] == mon["model_file"]
    assert len(sim["default_action"]) == m.action_dim == len(sim["fault_action_gain"])


@pytest.mark.parametrize("name", sorted(CASES))
def test_shipped_model_through_the_monitor_core(name):
    """One closed-loop episode (seed 7, fixed in advance) evaluated step by step with the config's
    detector: every report's rho(I+A) equals numpy's eigenvalues of I + A from the file's arrays."""
    from salsa_ros.tools.envs import make_env
    max_steps, min_steps, gap_max, never_at_risk = CASES[name]
    cfg = REPO / "config" / name
    p = node_params(cfg, "monitor")
    m = load_model(REPO / p["model_file"])
    cal = str(REPO / p["calibration_file"]) if p.get("calibration_file") else None
    mon = StabilityMonitor(m, RiskConfig(p["raise_threshold"], p["clear_threshold"], p["raise_steps"],
                                         p["clear_steps"]), kreiss_every=0, detector=p["detector"],
                           calibration_file=cal)
    env = make_env(node_params(cfg, "sim")["env_id"])
    obs, _ = env.reset(seed=7)
    prev = m.reset_action.copy()
    n, done = 0, False
    while not done and n < max_steps:
        r = mon.on_observation(obs, float(n), (0, n))
        assert isinstance(r, Report), r
        A = m.dynamics(obs)
        want = np.abs(np.linalg.eigvals(np.eye(m.latent_dim) + A)).max()
        assert r.spectral_radius == pytest.approx(want, abs=1e-9)
        a = r.predicted_action
        np.testing.assert_allclose(a, m.act(obs, prev), atol=1e-12)
        mon.on_action(a, float(n), (0, n))
        obs, _, term, trunc, _ = env.step(a.astype(np.float32))
        done = term or trunc
        prev, n = a, n + 1
    assert n >= min_steps and mon.bad_input_count == 0 and mon.counts["prev_action_mismatch"] == 0
    assert np.isfinite(r.manifold_gap) and r.manifold_gap < gap_max
    if never_at_risk:
        assert not mon.detector.at_risk


@pytest.mark.parametrize("name, measured", [("lunarlander.yaml", "results/lunarlander_h3_seeds/thresholds.json"),
                                            ("bipedalwalker.yaml", "results/bipedal_h6_s1/thresholds.json")])
def test_thresholds_are_the_ones_measured_for_the_shipped_model(name, measured):
    """The detector thresholds of these files come from bench/rho_thresholds.py run on the model each ships;
    swapping the model without re-running that (as when seed 2 replaced seed 1) fails here."""
    import json
    p = node_params(REPO / "config" / name, "monitor")
    measured = json.loads((REPO / measured).read_text())
    assert measured["model_id"] == load_model(REPO / p["model_file"]).model_id
    assert measured["thresholds"]["source"] == "calibration above"
    # the file's header quotes the held-out nominal rate that was measured
    header = " ".join(line.lstrip("#").strip() for line in (REPO / "config" / name).read_text().splitlines()
                      if line.startswith("#"))
    h = measured["held_out"]
    assert f"{h['nominal_raised']} of the {h['nominal']} nominal" in header
    for key in ("raise_threshold", "clear_threshold", "raise_steps", "clear_steps"):
        assert p[key] == measured["thresholds"][key], key


def test_cartpole_alarm_is_its_salsa_calibrate_file():
    """config/cartpole.yaml runs the detector, threshold and flag steps that salsa-calibrate wrote into
    config/cartpole_calibration.yaml for the same model, and its header quotes that file's held-out rate."""
    import yaml
    p = node_params(REPO / "config" / "cartpole.yaml", "monitor")
    doc = yaml.safe_load((REPO / p["calibration_file"]).read_text())
    assert doc["model_id"] == load_model(REPO / p["model_file"]).model_id
    det = doc["detectors"][p["detector"]]
    assert p["detector"] == "obs_novelty"
    assert p["raise_threshold"] == det["threshold"] and p["clear_threshold"] == det["clear_threshold"]
    assert (p["raise_steps"], p["clear_steps"]) == (det["raise_steps"], det["clear_steps"])
    held = det["achieved"]["holdout"]
    header = " ".join(line.lstrip("#").strip() for line in (REPO / "config" / "cartpole.yaml").read_text().splitlines()
                      if line.startswith("#"))
    lo, hi = held["per_hour_ci95"]
    assert f"{held['per_hour']:.2f} false alarms per hour [95% {lo:.2f}, {hi:.2f}]" in header


def test_shipped_calibration_file_is_found_from_any_working_directory(tmp_path, monkeypatch):
    """config/cartpole.yaml names its calibration as config/cartpole_calibration.yaml (repository-relative):
    started from another directory (a colcon install's share/, a user's workspace), the monitor must still
    read that file and report the detector as calibrated, not fall back to "not calibrated"; a missing
    path that is not a shipped name stays an error."""
    from salsa_ros.runtime import detectors as D
    from salsa_ros.runtime.detector_choice import CALIBRATED, calibration_state
    p = node_params(REPO / "config" / "cartpole.yaml", "monitor")
    model = load_model(REPO / p["model_file"])
    monkeypatch.chdir(tmp_path)
    assert not Path(p["calibration_file"]).exists()  # the test means something only away from the repo
    cal = D.load_calibration(p["calibration_file"], model_id=model.model_id)
    assert cal["obs_novelty"]["threshold"] == p["raise_threshold"]
    cfg = RiskConfig(p["raise_threshold"], p["clear_threshold"], p["raise_steps"], p["clear_steps"])
    assert calibration_state(model.model_id, p["detector"], cfg, p["calibration_file"])[0] == CALIBRATED
    mon = StabilityMonitor(model, cfg, kreiss_every=0, detector=p["detector"],
                           calibration_file=p["calibration_file"])
    assert isinstance(mon.on_observation(np.zeros(4), 0.0, (0, 0)), Report)
    with pytest.raises(ValueError, match="cannot read detector calibration"):
        D.load_calibration("elsewhere/cartpole_calibration.yaml", model_id=model.model_id)
