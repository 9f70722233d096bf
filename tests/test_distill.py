# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-distill: recover a known SALSA teacher; data loading; the command line."""
import numpy as np
import pytest
import torch

from salsa_ros import load_model
from salsa_ros.tools.distill import (collect_rollouts, distill, load_csv, load_npz, main, save_npz, validate_sequences)
from salsa_ros.tools.model import SalsaConfig, SalsaNet, pretrain_autoencoder

SMALL = dict(encoder=[16, 16], decoder=[32, 32], actor=[64, 64])
RMSE_BOUND = 0.05
"""Held-out RMSE (normalised units) a correct distillation must reach on the teacher below."""


@pytest.fixture(scope="module")
def teacher_data():
    """A SALSA teacher (pretrained AE, random dynamics scaled up so A_t is O(1))
    rolled out on smooth synthetic 3-d states: 60 episodes of 80 steps."""
    torch.manual_seed(1)
    cfg = SalsaConfig(obs_dim=3, action_dim=1, latent_dim=3, action_low=[-2.0], action_high=[2.0],
                      encoder_hidden=[16, 16], decoder_hidden=[32, 32], dynamics_hidden=[32, 32])
    teacher = SalsaNet(cfg)
    pretrain_autoencoder(teacher, steps=600, batch_size=256, seed=1, min_latent_norm=0.3)
    with torch.no_grad():
        teacher.dynamics_net[-1].weight.mul_(3.0)
    rng = np.random.default_rng(0)
    E, L = 60, 80
    obs = np.zeros((E, L, 3))
    obs[:, 0] = rng.normal(size=(E, 3))
    for t in range(1, L):
        obs[:, t] = 0.8 * obs[:, t - 1] + 0.6 * rng.normal(size=(E, 3))
    acts, prev = np.zeros((E, L, 1)), np.zeros((E, 1))
    with torch.no_grad():
        for t in range(L):
            prev = teacher.step(torch.tensor(obs[:, t], dtype=torch.float32),
                                torch.tensor(prev, dtype=torch.float32)).action.double().numpy()
            acts[:, t] = prev
    starts = np.zeros((E, L), bool)
    starts[:, 0] = True
    return obs.reshape(-1, 3), acts.reshape(-1, 1), starts.reshape(-1)


def test_distill_recovers_synthetic_teacher(teacher_data):
    obs, acts, starts = teacher_data
    # the teacher's dynamics are random (its z' leaves its autoencoder's image), so the fit is checked
    # without the readout regularisers here; test_the_manifold_condition_keeps_the_gap_small has them
    net, rep = distill(obs, acts, starts, "Pendulum-v1", [-2.0], [2.0], latent_dim=3, steps=2000,
                       ae_steps=800, seed=0, arch=SMALL, manifold_penalty=0.0, free_penalty=0.0)
    assert rep.copy_prev_rmse > 0.1            # the teacher's actions really move
    assert rep.n_episodes_heldout == 12 and rep.n_heldout == 960
    assert rep.heldout_rmse < RMSE_BOUND, rep
    assert rep.heldout_rmse_env[0] == pytest.approx(2.0 * rep.heldout_rmse, rel=1e-6)
    assert rep.zero_latent_ok
    # the student's actions, recomputed from the net in env units, agree with the report
    hold = slice(48 * 80, None)
    with torch.no_grad():
        prev = np.vstack([[0.0], acts[:-1]])
        prev[starts] = 0.0
        a = net.step(torch.tensor(obs[hold], dtype=torch.float32),
                     torch.tensor(prev[hold], dtype=torch.float32)).action.numpy()
    assert np.sqrt(np.mean(((a - acts[hold]) / 2.0) ** 2)) == pytest.approx(rep.heldout_rmse, rel=1e-3)


def test_untrained_student_fails_the_bound(teacher_data):
    obs, acts, starts = teacher_data
    _, rep = distill(obs, acts, starts, "Pendulum-v1", [-2.0], [2.0], steps=0, ae_steps=300, seed=0, arch=SMALL)
    assert rep.heldout_rmse > 2 * RMSE_BOUND


def test_distill_is_deterministic(teacher_data):
    obs, acts, starts = (x[:800] for x in teacher_data)
    nets = [distill(obs, acts, starts, "Pendulum-v1", [-2.0], [2.0], steps=30, ae_steps=30, seed=4,
                    arch=SMALL)[0] for _ in range(2)]
    for (k, v), w in zip(nets[0].state_dict().items(), nets[1].state_dict().values()):
        assert torch.equal(v, w), k


def test_validation_names_the_argument():
    with pytest.raises(ValueError, match="obs"):
        validate_sequences(np.zeros(5), np.zeros((5, 1)), np.ones(5))
    with pytest.raises(ValueError, match="actions"):
        validate_sequences(np.zeros((5, 3)), np.zeros((4, 1)), np.ones(5))
    with pytest.raises(ValueError, match="NaN"):
        validate_sequences(np.full((5, 3), np.nan), np.zeros((5, 1)), np.ones(5))
    with pytest.raises(ValueError, match="episode_starts"):
        validate_sequences(np.zeros((5, 3)), np.zeros((5, 1)), np.ones(4))
    with pytest.raises(ValueError, match="action_low"):
        distill(np.zeros((5, 3)), np.zeros((5, 1)), np.ones(5), "Pendulum-v1", [1.0], [-1.0], steps=0, ae_steps=0)


def test_npz_and_csv_loading(tmp_path):
    rng = np.random.default_rng(0)
    obs, act = rng.normal(size=(7, 3)), rng.uniform(-2, 2, size=(7, 1))
    episode = np.array([0, 0, 0, 1, 1, 2, 2])
    np.savez(tmp_path / "a.npz", obs=obs, action=act, episode=episode)
    d = load_npz(tmp_path / "a.npz")
    np.testing.assert_array_equal(d.episode_starts, [1, 0, 0, 1, 0, 1, 0])
    np.testing.assert_allclose(d.obs, obs)
    assert d.prev_actions is None
    save_npz(tmp_path / "b.npz", d)
    np.testing.assert_array_equal(load_npz(tmp_path / "b.npz").episode_starts, d.episode_starts)
    lines = ["obs_0,obs_1,obs_2,action_0,episode_start"]
    lines += [",".join(f"{v:.17g}" for v in (*o, *a, s)) for o, a, s in zip(obs, act, d.episode_starts)]
    (tmp_path / "a.csv").write_text("\n".join(lines) + "\n")
    c = load_csv(tmp_path / "a.csv")
    np.testing.assert_allclose(c.obs, obs)
    np.testing.assert_allclose(c.actions, act)
    np.testing.assert_array_equal(c.episode_starts, d.episode_starts)
    np.savez(tmp_path / "bad.npz", obs=obs)
    with pytest.raises(ValueError, match="'action'"):
        load_npz(tmp_path / "bad.npz")


def test_collect_rollouts_logs_clean_actions_and_noisy_prev():
    def policy(obs, prev):
        return np.array([-3.0 * obs[1]])   # clipped to [-2, 2] by the collector
    d = collect_rollouts(policy, "salsa/Pendulum-v0", [0, 1], noise_std=0.2, noise_seed=0)
    assert d.obs.shape == (400, 3) and d.actions.shape == (400, 1)
    np.testing.assert_array_equal(np.flatnonzero(d.episode_starts), [0, 200])
    np.testing.assert_allclose(d.actions[:, 0], np.clip(-3.0 * d.obs[:, 1], -2, 2))
    np.testing.assert_array_equal(d.prev_actions[[0, 200]], 0.0)   # box centre at episode start
    # the executed (noisy) action is clip(a + 0.2 * half-width * N(0, 1)) from default_rng(noise_seed), one
    # draw per step in order: reproduced here exactly
    rng = np.random.default_rng(0)
    executed = np.clip(d.actions[:, 0] + rng.normal(0.0, 0.2, 400) * 2.0, -2.0, 2.0)
    np.testing.assert_array_equal(d.prev_actions[1:200, 0], executed[:199])
    np.testing.assert_array_equal(d.prev_actions[201:400, 0], executed[200:399])


def test_cli_npz_writes_model_with_provenance(tmp_path, teacher_data):
    obs, acts, starts = (x[:1600] for x in teacher_data)
    np.savez(tmp_path / "log.npz", obs=obs, action=acts, episode_start=starts)
    out = tmp_path / "student.npz"
    assert main(["--npz", str(tmp_path / "log.npz"), "--env", "salsa/Pendulum-v0", "--out", str(out),
                 "--steps", "50", "--ae-steps", "50", "--eval-seeds", "0-1", "--no-progress"]) == 0
    model = load_model(out)
    prov = model.metadata["provenance"]
    assert model.obs_dim == 3 and model.action_dim == 1 and model.metadata["env_id"] == "salsa/Pendulum-v0"
    assert prov["source"]["kind"] == "npz" and len(prov["source"]["sha256"]) == 64
    assert prov["seed"] == 0 and "--npz" in prov["command"]
    assert prov["heldout_rmse"] == prov["report"]["heldout_rmse"] > 0
    assert prov["returns"]["seeds"] == [0, 1] and len(prov["returns"]["distilled"]["returns"]) == 2


def test_the_manifold_condition_keeps_the_gap_small(teacher_data):
    """Same data, same seed: the default penalties bring the held-out gap down where λ = 0 leaves it large."""
    obs, acts, starts = teacher_data
    kw = dict(latent_dim=3, steps=1500, ae_steps=600, seed=0, arch=SMALL)
    _, off = distill(obs, acts, starts, "Pendulum-v1", [-2.0], [2.0], manifold_penalty=0.0, free_penalty=0.0, **kw)
    _, on = distill(obs, acts, starts, "Pendulum-v1", [-2.0], [2.0], **kw)
    assert on.manifold_penalty == 10.0 and on.free_penalty == 1.0
    assert on.heldout_gap_median < 0.05 < off.heldout_gap_median, (on.heldout_gap_median, off.heldout_gap_median)
