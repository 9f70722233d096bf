# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""MuJoCo (the optional [mujoco] extra): a Humanoid-v5 SALSA-PPO run at h = 32 writes a model file that the
monitor core loads and evaluates on Humanoid observations. Skips without MuJoCo."""
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("stable_baselines3")
gym = pytest.importorskip("gymnasium")

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime.monitor_core import StabilityMonitor  # noqa: E402
from salsa_ros.tools.train import load_config, train  # noqa: E402


def test_humanoid_salsa_ppo_smoke_run_is_monitored(tmp_path):
    cfg = load_config("config/train/humanoid_ppo.yaml", dict(
        steps=512, ae_steps=100, eval_freq=256, eval_episodes=1, final_eval_seeds=1, checkpoint_freq=512,
        progress_bar=False, out=str(tmp_path / "run"),
        ppo=dict(n_envs=2, n_steps=128, batch_size=64, n_epochs=1, normalize_obs=True, normalize_reward=True,
                 log_std_init=-1.0)))
    prov = train(cfg, command="pytest")
    m = load_model(tmp_path / "run" / "model.npz", expected_obs_dim=348, expected_action_dim=17,
                   expected_env_id="Humanoid-v5")
    assert m.model_id == prov["model_id"] and m.latent_dim == 32
    assert m.config.dynamics_hidden == [400, 200, 100] and m.config.encoder_hidden == [256, 256]
    assert np.isfinite(prov["evaluation"]["mean"]) and prov["env_steps_per_s"] > 0
    assert not np.allclose(m.config.obs_scale, 1.0)  # the policy's normalisation is in the file
    env = gym.make("Humanoid-v5")
    obs, _ = env.reset(seed=0)
    mon = StabilityMonitor(m, kreiss_every=0)
    prev = m.reset_action
    for t in range(5):
        r = mon.on_observation(obs, 0.015 * t)
        a = m.act(obs, prev)
        lam = np.linalg.eigvals(np.eye(32) + m.dynamics(obs))
        assert r.spectral_radius == pytest.approx(np.abs(lam).max(), rel=1e-9)
        np.testing.assert_allclose(r.predicted_action, a, rtol=0, atol=1e-9)
        mon.on_action(a, 0.015 * t)
        obs, *_ = env.step(a.astype(np.float32))
        prev = a
    env.close()
