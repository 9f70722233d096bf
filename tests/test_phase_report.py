# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""bench/phase_report.py's phase split: Pendulum's θ from (cos, sin), CartPole's pole angle, others refused."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CARTPOLE_MODEL = ROOT / "salsa_ros" / "models" / "cartpole_h3.npz"


def _phase_report():
    spec = importlib.util.spec_from_file_location("phase_report", ROOT / "bench" / "phase_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PR = _phase_report()


def test_pendulum_angle_comes_from_cos_and_sin():
    th = np.array([0.0, 0.5, -2.0, 3.0])
    obs = np.stack([np.cos(th), np.sin(th), 7 * np.ones_like(th)], axis=1)
    np.testing.assert_allclose(PR.pole_angle("salsa/Pendulum-v0", obs), th, atol=1e-12)


def test_cartpole_angle_is_the_third_observation():
    # (x, ẋ, θ, θ̇): reading Pendulum's arctan2(obs[1], obs[0]) here would give arctan2(ẋ, x)
    obs = np.array([[1.0, -1.0, 0.04, 2.0], [-0.5, 0.2, -0.1, -3.0]])
    np.testing.assert_array_equal(PR.pole_angle("salsa/ContinuousCartPole-v0", obs), [0.04, -0.1])


def test_an_environment_without_a_pole_angle_is_refused_before_any_episode():
    with pytest.raises(ValueError, match="no pole angle for 'salsa/LunarLanderHover-v0'"):
        PR.phase_stats(None, "salsa/LunarLanderHover-v0", [0])


def test_cartpole_episodes_are_upright_from_the_reset_and_the_report_shows_no_swing_up():
    from salsa_ros import load_model
    model = load_model(CARTPOLE_MODEL)
    st = PR.phase_stats(model, "salsa/ContinuousCartPole-v0", [0, 1])
    # the shipped model balances both episodes for the env's 1000 steps: every step is upright
    assert st["return_mean"] == 1000.0
    assert st["phases"]["upright"]["steps"] == 2000
    assert st["phases"]["swing-up"]["steps"] == 0
    assert st["phases"]["swing-up"]["rho_IA"]["frac_above_1"] is None
    assert st["episodes_never_upright"] == 0
    frac = st["phases"]["upright"]["rho_IA"]["frac_below_1"]
    assert 0.0 <= frac <= 1.0
    row = {"run": "r", "model": "m", "model_id": model.model_id, "phase": st}
    md = PR.markdown({"shipped": {"runs": [row], "summary": PR.summarise([row])}}, [])
    # the empty swing-up phase reads "–" (it crashed formatting None before)
    assert f"| shipped | r | {model.model_id} | 1000.0 | {100 * frac:.0f}% / –" in md
