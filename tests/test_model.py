# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The SALSA latent step, action normalisation, clipping and the z = 0 check."""
import numpy as np
import pytest
import torch

from salsa_ros.tools.model import (SalsaConfig, SalsaNet, action_grid, check_zero_latent, clamp_unit,
                                   paper_architecture)
from conftest import _small_net


def test_step_is_encode_propagate_decode_clip(small_net, rng):
    net, _ = small_net
    obs = torch.tensor(rng.normal(size=(7, 3)), dtype=torch.float32)
    prev = torch.tensor(rng.uniform(-2, 2, size=(7, 1)), dtype=torch.float32)
    r = net.step(obs, prev)
    with torch.no_grad():
        z = net.encoder(2.0 * (prev + 2.0) / 4.0 - 1.0)  # normalised from [-2, 2]
        A = 2.0 * torch.tanh(net.dynamics_net(obs)).reshape(7, 3, 3)
        z_next = torch.einsum("bij,bj->bi", torch.eye(3) + A, z)
        a = -2.0 + (net.decoder(z_next).clamp(-1, 1) + 1.0) * 2.0
    torch.testing.assert_close(r.z, z)
    torch.testing.assert_close(r.A, A)
    torch.testing.assert_close(r.z_next, z_next)
    torch.testing.assert_close(r.action, a)
    assert r.A.abs().max() < 2.0


def test_step_batched_over_leading_dims(small_model, rng):
    obs = rng.normal(size=(2, 4, 3))
    prev = rng.uniform(-2, 2, size=(2, 4, 1))
    batched = small_model.step(obs, prev)
    assert batched.action.shape == (2, 4, 1) and batched.A.shape == (2, 4, 3, 3)
    one = small_model.step(obs[1, 2], prev[1, 2])
    np.testing.assert_allclose(one.action, batched.action[1, 2], atol=1e-6)
    np.testing.assert_allclose(one.A, batched.A[1, 2], atol=1e-6)
    # A broadcast previous action gives the same as the explicit one.
    b2 = small_model.act(obs, prev[0, 0])
    np.testing.assert_allclose(b2[0, 0], batched.action[0, 0], atol=1e-6)


def test_normalisation_maps_bounds_to_unit_box():
    cfg = SalsaConfig(obs_dim=2, action_dim=2, latent_dim=3, action_low=[-2.0, 0.0], action_high=[2.0, 10.0])
    net = SalsaNet(cfg)
    lo, hi = torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 10.0])
    torch.testing.assert_close(net.to_unit(lo), -torch.ones(2))
    torch.testing.assert_close(net.to_unit(hi), torch.ones(2))
    x = torch.tensor([0.5, 7.0])
    torch.testing.assert_close(net.from_unit(net.to_unit(x)), x)
    assert cfg.reset_action == [0.0, 5.0]  # default a_{-1}: the box centre


def test_executed_action_is_clipped_to_bounds(rng):
    net, _ = _small_net(ae_steps=0)
    with torch.no_grad():
        net.decoder[-1].bias.fill_(5.0)  # decoder far past the upper bound
    from salsa_ros import load_model, save_model
    import tempfile
    import os
    with tempfile.TemporaryDirectory() as d:
        save_model(os.path.join(d, "m.npz"), net, "Pendulum-v1")
        m = load_model(os.path.join(d, "m.npz"))
    r = m.step(rng.normal(size=(5, 3)), np.zeros((5, 1)))
    np.testing.assert_allclose(r.action, 2.0)
    assert np.all(r.raw_action_unit > 1.0)


def test_one_sided_straight_through_clamp_gradient():
    x = torch.tensor([1.5, 1.5, -1.5, -1.5, 0.2], requires_grad=True)
    y = clamp_unit(x)
    assert torch.equal(y.detach(), torch.tensor([1.0, 1.0, -1.0, -1.0, 0.2]))
    # dL/dy: descent moves x by -g. Entry 0: outward (g<0 above 1) -> blocked; 1: inward -> passes.
    g = torch.tensor([-1.0, 1.0, 1.0, -1.0, 3.0])
    y.backward(g)
    assert torch.equal(x.grad, torch.tensor([0.0, 1.0, 0.0, -1.0, 3.0]))


def test_dynamics_with_previous_action_needs_it(rng):
    net, _ = _small_net(uses_prev=True, ae_steps=0)
    with pytest.raises(ValueError, match="prev_action"):
        net.dynamics_matrix(torch.zeros(3))
    A0 = net.dynamics_matrix(torch.zeros(3), torch.tensor([-1.0]))
    A1 = net.dynamics_matrix(torch.zeros(3), torch.tensor([1.0]))
    assert not torch.allclose(A0, A1)


def test_zero_latent_check_catches_an_encoder_that_maps_to_zero():
    net, info = _small_net(ae_steps=800)
    good = check_zero_latent(net)
    assert good.ok and good.min_norm > 0.05
    with torch.no_grad():
        last = net.encoder[-2]  # the Linear before tanh
        last.weight.zero_()
        last.bias.zero_()
    bad = check_zero_latent(net)
    assert not bad.ok and bad.min_norm < 1e-6


def test_zero_latent_check_sees_a_single_bad_action():
    # An encoder that is exactly zero at u = 0.3 only: z = tanh(relu(u - 0.3) - relu(0.3 - u)).
    cfg = SalsaConfig(obs_dim=1, action_dim=1, latent_dim=1, encoder_hidden=[2])
    net = SalsaNet(cfg)
    with torch.no_grad():
        net.encoder[0].weight.copy_(torch.tensor([[1.0], [-1.0]]))
        net.encoder[0].bias.copy_(torch.tensor([-0.3, 0.3]))
        net.encoder[2].weight.copy_(torch.tensor([[1.0, -1.0]]))
        net.encoder[2].bias.zero_()
    r = check_zero_latent(net, points_per_dim=201)
    assert not r.ok
    assert abs(float(r.argmin_action[0]) - 0.3) < 0.011


def test_autoencoder_pretraining_reaches_low_mse(small_net):
    _, info = small_net
    assert info["recon_mse"] < 1e-4


def test_paper_architectures_and_grid():
    assert paper_architecture("Pendulum-v1")["actor"] == [100, 100, 100]
    assert paper_architecture("salsa/LunarLanderHover-v0")["decoder"] == [100, 100]
    assert paper_architecture("salsa/ContinuousCartPole-v0")["actor"] == [100, 100]
    g = action_grid(2, 5)
    assert g.shape == (25, 2) and g.min() == -1 and g.max() == 1


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="latent_dim"):
        SalsaConfig(obs_dim=3, action_dim=1, latent_dim=0)
    with pytest.raises(ValueError, match="action_low"):
        SalsaConfig(obs_dim=3, action_dim=2, action_low=[0.0], action_high=[1.0, 1.0])


def test_apply_mlp_is_the_sequential_call():
    from torch import nn
    from salsa_ros.tools.model import apply_mlp, mlp
    torch.manual_seed(0)
    x = torch.randn(5, 4, dtype=torch.float64)
    for seq in (mlp([4, 7, 7, 3], nn.Tanh()), mlp([4, 6, 2]), nn.Sequential(nn.Linear(4, 3), nn.LeakyReLU(0.3))):
        seq = seq.double()
        torch.testing.assert_close(apply_mlp(seq, x), seq(x), rtol=0, atol=0)
    seq = mlp([4, 6, 2])
    xg = torch.randn(3, 4, requires_grad=True)
    apply_mlp(seq, xg).sum().backward()
    g = xg.grad.clone()
    xg.grad = None
    seq(xg).sum().backward()
    torch.testing.assert_close(g, xg.grad, rtol=0, atol=0)
