# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
import os

import numpy as np
import pytest
import torch

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # DDS stays on loopback
torch.set_num_threads(1)


OBS_NORM = {"obs_offset": [0.1, -0.2, 0.3], "obs_scale": [1.5, 0.5, 2.0]}
"""A non-trivial observation normalisation (the default is 0 / 1, under which a dropped or inverted
normalisation is invisible)."""


def _small_net(obs_dim=3, action_dim=1, latent_dim=3, uses_prev=False, seed=0, ae_steps=600,
               low=(-2.0,), high=(2.0,), obs_norm=False):
    from salsa_ros.tools.model import SalsaConfig, SalsaNet, pretrain_autoencoder
    torch.manual_seed(seed)
    low = list(low)[:action_dim] + [-1.0] * (action_dim - len(low))
    high = list(high)[:action_dim] + [1.0] * (action_dim - len(high))
    cfg = SalsaConfig(obs_dim=obs_dim, action_dim=action_dim, latent_dim=latent_dim,
                      action_low=low, action_high=high, encoder_hidden=[16, 16],
                      decoder_hidden=[32, 32], dynamics_hidden=[32, 32], dynamics_uses_prev_action=uses_prev,
                      **({k: v[:obs_dim] for k, v in OBS_NORM.items()} if obs_norm else {}))
    net = SalsaNet(cfg)
    info = pretrain_autoencoder(net, steps=ae_steps, batch_size=256, seed=seed) if ae_steps else {}
    return net, info


@pytest.fixture(scope="session")
def small_net():
    return _small_net()


@pytest.fixture(scope="session")
def small_model_path(tmp_path_factory, small_net):
    from salsa_ros import save_model
    net, info = small_net
    p = tmp_path_factory.mktemp("models") / "small.npz"
    save_model(p, net, "Pendulum-v1", provenance={"command": "tests", "seed": 0, "steps": 0,
                                                  "recon_mse": info["recon_mse"]})
    return p


@pytest.fixture(scope="session")
def small_model(small_model_path):
    from salsa_ros import load_model
    return load_model(small_model_path)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# --- monitor-core test models (tests/test_monitor_core*.py) --------------------------------------------------------
@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """The small test model (tests/ros_utils.make_small_model)."""
    from ros_utils import make_small_model
    from salsa_ros import load_model
    return load_model(make_small_model(tmp_path_factory.mktemp("core") / "m.npz"))


@pytest.fixture(scope="module")
def model_prev(tmp_path_factory):
    """A model whose dynamics network also sees a_{t-1}."""
    import torch

    from salsa_ros import load_model, save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet, pretrain_autoencoder
    torch.manual_seed(1)
    net = SalsaNet(SalsaConfig(obs_dim=4, action_dim=2, latent_dim=3, encoder_hidden=[16], decoder_hidden=[16],
                               dynamics_hidden=[16, 16], dynamics_uses_prev_action=True,
                               # not 0 / 1: the reference below must see the normalisation applied
                               obs_offset=[0.1, -0.2, 0.3, 0.0], obs_scale=[1.5, 0.5, 2.0, 1.0]))
    pretrain_autoencoder(net, steps=100, batch_size=128)
    p = tmp_path_factory.mktemp("core") / "mp.npz"
    save_model(p, net, "test")
    return load_model(p)


# I + A_t of this model: non-normal with rho 0.5 < 1 (a finite Kreiss constant above 1), while I - A_t has
# rho 1.7: a Kreiss constant of the wrong matrix (A, I - A) is told apart from the right one.
STABLE_M = np.array([[0.5, 1.0, 0.0], [0.0, 0.5, 0.2], [0.0, 0.0, 0.3]])


@pytest.fixture(scope="module")
def stable_model(tmp_path_factory):
    """A model whose A_t is the same for every state: I + A = STABLE_M (the dynamics net's last layer is a bias)."""
    import torch

    from salsa_ros import load_model, save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet
    torch.manual_seed(3)
    net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, latent_dim=3, encoder_hidden=[8], decoder_hidden=[8],
                               dynamics_hidden=[8]))
    last = net.dynamics_net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.atanh(torch.tensor((STABLE_M - np.eye(3)) / 2.0).flatten()))
    p = tmp_path_factory.mktemp("core") / "stable.npz"
    save_model(p, net, "test")
    m = load_model(p)
    np.testing.assert_allclose(np.eye(3) + m.fast.dynamics(np.zeros(3)), STABLE_M, atol=1e-6)
    return m
