# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""SALSA-PPO: the Gaussian mean is the model file's action, the previous executed action is in the
observation, the observation normalisation travels with the model, and a tiny salsa-train run ships."""
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools.sb3_salsa_ppo import PPOConfig, SalsaPPOPolicy, build_ppo, make_vec_env  # noqa: E402
from salsa_ros.tools.train import TrainConfig, make_raw_env, make_wrapped_env, salsa_config_for, train  # noqa: E402

torch.set_num_threads(1)


def _cfg(tmp_path, **kw):
    base = dict(env_id="Pendulum-v1", algo="ppo", steps=512, seed=0, actor=[32, 32], critic=[32, 32],
                encoder=[16, 16], decoder=[32, 32], ae_steps=200, ae_batch_size=256, eval_freq=0,
                final_eval_seeds=2, checkpoint_freq=256, progress_bar=False, out=str(tmp_path / "run"),
                reset_action=[0.5], manifold_penalty=1.0, spectral_penalty=0.1,
                ppo=dict(n_envs=2, n_steps=128, batch_size=64, n_epochs=2, normalize_obs=True))
    base.update(kw)
    return TrainConfig.from_dict(base)


def _wrapped_batch(rng, n=64):
    """Wrapped Pendulum observations [cos, sin, thetadot, u_prev] away from the trivial ones."""
    th = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, n), rng.uniform(-1, 1, n)], 1).astype(np.float32)


def test_tiny_run_writes_a_model_whose_kernel_reproduces_the_policy_mean(tmp_path):
    cfg = _cfg(tmp_path)
    prov = train(cfg, command="pytest")
    run = tmp_path / "run"
    m = load_model(run / "model.npz")
    assert m.model_id == prov["model_id"]
    p = m.metadata["provenance"]
    assert p["algorithm"] == "ppo" and p["ppo"]["n_envs"] == 2 and p["evaluation"]["seeds"] == [0, 1]
    assert sorted(x.name for x in run.glob("monitor_*.csv")) == ["monitor_0.monitor.csv",
                                                                 "monitor_1.monitor.csv"]
    # the normalisation learned in the policy is in the file (not the identity), config and weights agree
    assert not np.allclose(m.config.obs_scale, 1.0) and not np.allclose(m.config.obs_offset, 0.0)
    from salsa_ros.tools.sb3_salsa_ppo import SalsaPPO
    model = SalsaPPO.load(str(run / "sb3_final.zip"), device="cpu")
    obs = _wrapped_batch(np.random.default_rng(3))
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(obs)).mode().numpy()
    prev = m.fast.from_unit(obs[:, 3:].astype(np.float64))
    np.testing.assert_allclose(m.act(obs[:, :3], prev), mean, rtol=0, atol=2e-5)  # float32 torch vs float64
    # predict (what SB3 executes deterministically) is that mean, clipped to the box
    act, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(act, np.clip(mean, -2, 2), atol=1e-6)


def test_std_is_state_independent_and_scaled_to_the_box(tmp_path):
    cfg = _cfg(tmp_path, env_id="salsa/Pendulum-v0")
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    venv = make_vec_env(lambda i: make_wrapped_env(cfg, scfg.reset_action), 2, cfg.seed)
    model = build_ppo(cfg, venv, scfg, None, PPOConfig(log_std_init=-1.0))
    obs = torch.as_tensor(_wrapped_batch(np.random.default_rng(0), 8))
    std = model.policy.get_distribution(obs).distribution.stddev.detach().numpy()
    np.testing.assert_allclose(std, 2.0 * np.exp(-1.0), rtol=1e-6)  # Pendulum's half range is 2 N m


def test_vec_env_observations_carry_each_envs_own_executed_action(tmp_path):
    cfg = _cfg(tmp_path)
    venv = make_vec_env(lambda i: make_wrapped_env(cfg, np.array([0.5])), 2, cfg.seed)
    obs = venv.reset()
    np.testing.assert_allclose(obs[:, 3], [0.25, 0.25])  # 0.5 N m of [-2, 2]
    obs, *_ = venv.step(np.array([[3.0], [-1.0]]))      # the first is clipped to 2 before it runs
    np.testing.assert_allclose(obs[:, 3], [1.0, -0.5])


def test_running_normalisation_is_the_batch_moments_and_waits_for_the_next_rollout(tmp_path):
    cfg = _cfg(tmp_path)
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    venv = make_vec_env(lambda i: make_wrapped_env(cfg, scfg.reset_action), 2, cfg.seed)
    pol = build_ppo(cfg, venv, scfg, None, PPOConfig()).policy
    rng = np.random.default_rng(1)
    a, b = rng.normal(2.0, 3.0, (50, 3)), rng.normal(-1.0, 0.5, (70, 3))
    pol.accumulate_obs_stats(a)
    pol.accumulate_obs_stats(b)
    assert torch.equal(pol.salsa.obs_offset, torch.zeros(3))  # accumulated, not applied
    pol.apply_obs_stats()
    both = np.concatenate([a, b])
    np.testing.assert_allclose(pol.salsa.obs_offset.numpy(), both.mean(0), rtol=1e-6)
    np.testing.assert_allclose(pol.salsa.obs_scale.numpy(), both.std(0), rtol=1e-5)
    assert pol.salsa.config.obs_scale == [float(x) for x in pol.salsa.obs_scale.tolist()]


def test_bad_ppo_settings_are_refused_with_their_name(tmp_path):
    with pytest.raises(ValueError, match="unknown ppo config keys"):
        PPOConfig.from_dict({"n_env": 4})
    with pytest.raises(ValueError, match="multiples of ppo.n_envs"):
        train(_cfg(tmp_path, eval_freq=1001, ppo=dict(n_envs=4)), command="pytest")
    with pytest.raises(ValueError, match="gSDE"):
        SalsaPPOPolicy(None, None, None, salsa_config={}, use_sde=True)


def test_resume_continues_from_the_checkpoint_with_its_normalisation(tmp_path):
    """Statistics are applied when a rollout starts: two rollouts (the second normalised), then a resume to three."""
    import csv
    train(_cfg(tmp_path, steps=512, final_eval_seeds=0), command="first")
    run = tmp_path / "run"
    assert (run / "checkpoints" / "sb3_512_steps.zip").exists()
    first = load_model(run / "model.npz").config.obs_scale
    assert first != [1.0, 1.0, 1.0]
    prov = train(_cfg(tmp_path, steps=768, final_eval_seeds=0), command="second", resume=True)
    m = load_model(run / "model.npz")  # loads: the config's normalisation equals the weights'
    assert prov["command"] == "first" and prov["resumed_with"] == ["second"]
    with open(run / "progress.csv") as f:
        assert max(float(r["time/total_timesteps"]) for r in csv.DictReader(f)) == 768
    assert m.config.obs_scale != first  # the checkpoint's statistics went on accumulating after the resume
