# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""sweep, action Jacobian and manifold gap against independent pointwise computations."""
import numpy as np
import pytest
import torch

from salsa_ros import load_model, save_model
from salsa_ros.runtime.stability import action_jacobian, local_stability, manifold_gap, sweep
from conftest import _small_net


def test_sweep_1d_matches_pointwise(small_model):
    obs = np.array([0.3, -0.2, 1.0])
    r = sweep(small_model, obs, 2, (-4.0, 4.0), 11)
    assert r.spectral_radius.shape == (11,)
    for k in (0, 5, 10):
        s = obs.copy()
        s[2] = r.grid[0][k]
        p = local_stability(small_model.dynamics(s))
        assert r.spectral_radius[k] == pytest.approx(float(p.spectral_radius), abs=1e-9)
        assert r.max_imag[k] == pytest.approx(float(p.max_imag), abs=1e-9)
        assert r.spectral_radius_A[k] == pytest.approx(float(p.spectral_radius_A), abs=1e-9)
    assert r.states[3, 0] == 0.3 and r.states[3, 1] == -0.2  # other coordinates untouched


def test_sweep_2d_and_relative(small_model, rng):
    obs = np.array([0.3, -0.2, 1.0])
    r = sweep(small_model, obs, [0, 2], [(-1.0, 1.0), (-2.0, 2.0)], [5, 7], relative=True)
    assert r.spectral_radius.shape == (5, 7)
    np.testing.assert_allclose(r.grid[0], np.linspace(-0.7, 1.3, 5))
    for i, j in [(0, 0), (4, 6), (2, 3)]:
        s = obs.copy()
        s[0], s[2] = r.grid[0][i], r.grid[1][j]
        assert r.spectral_radius[i, j] == pytest.approx(float(local_stability(small_model.dynamics(s)).spectral_radius),
                                                        abs=1e-9)


def test_sweep_rejects_bad_arguments(small_model):
    with pytest.raises(ValueError, match="dims"):
        sweep(small_model, np.zeros(3), [0, 1, 2], (-1, 1), 3)
    with pytest.raises(ValueError, match="dims"):
        sweep(small_model, np.zeros(3), 5, (-1, 1), 3)
    with pytest.raises(ValueError, match="obs"):
        sweep(small_model, np.zeros(4), 0, (-1, 1), 3)
    with pytest.raises(ValueError, match="ranges"):
        sweep(small_model, np.zeros(3), [0, 1], [(-1, 1)] * 3, 3)


def _fd_jacobian(model, obs, prev, eps=1e-6):  # small: the ReLU nets are piecewise smooth
    m = model.action_dim
    J = np.zeros((m, m))
    for j in range(m):
        d = np.zeros(m)
        d[j] = eps
        J[:, j] = (model.act(obs, prev + d) - model.act(obs, prev - d)) / (2 * eps)
    return J


@pytest.mark.parametrize("uses_prev", [False, True])
def test_action_jacobian_matches_finite_differences(tmp_path, rng, uses_prev):
    net, _ = _small_net(action_dim=2, latent_dim=3, uses_prev=uses_prev, low=(-2.0, 0.0), high=(2.0, 3.0),
                        ae_steps=300, seed=1)
    save_model(tmp_path / "m.npz", net, "test")
    model = load_model(tmp_path / "m.npz")
    obs = rng.normal(size=(6, 3))
    prev = np.stack([rng.uniform(-1.5, 1.5, 6), rng.uniform(0.5, 2.5, 6)], axis=-1)
    r = action_jacobian(model, obs, prev)
    assert r.jacobian.shape == (6, 2, 2) and r.spectral_radius.shape == (6,)
    checked = 0
    for i in range(6):
        if r.clipped[i].any():
            continue
        np.testing.assert_allclose(r.jacobian[i], _fd_jacobian(model, obs[i], prev[i]), atol=1e-6)
        assert r.spectral_radius[i] == pytest.approx(np.abs(np.linalg.eigvals(r.jacobian[i])).max())
        checked += 1
    assert checked >= 3


def test_action_jacobian_zero_rows_where_clipped(tmp_path, rng):
    net, _ = _small_net(action_dim=2, ae_steps=0, low=(-1.0, -1.0), high=(1.0, 1.0))
    with torch.no_grad():
        net.decoder[-1].bias.copy_(torch.tensor([6.0, 0.0]))  # first component always clipped
    save_model(tmp_path / "m.npz", net, "test")
    model = load_model(tmp_path / "m.npz")
    r = action_jacobian(model, rng.normal(size=(4, 3)), np.zeros((4, 2)))
    assert r.clipped[:, 0].all() and not r.clipped[:, 1].any()
    np.testing.assert_array_equal(r.jacobian[:, 0, :], 0.0)
    assert np.abs(r.jacobian[:, 1, :]).max() > 0


def test_manifold_gap_is_reencoding_error(small_model, rng):
    obs = rng.normal(size=(5, 3))
    prev = rng.uniform(-2, 2, (5, 1))
    gap = manifold_gap(small_model, obs, prev)
    st = small_model.step(obs, prev)
    expected = np.linalg.norm(small_model.encode(small_model.decode(st.z_next)) - st.z_next, axis=-1)
    np.testing.assert_allclose(gap, expected, atol=1e-5)
    assert gap.shape == (5,) and np.all(gap >= 0)
