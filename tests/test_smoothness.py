# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Smoothness terms on the actor loss (issue 26): CAPS temporal/spatial and the relative latent step."""
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from salsa_ros.tools.model import Smoothness, smoothness_regulariser  # noqa: E402
from salsa_ros.tools.sb3_salsa import PrevActionWrapper  # noqa: E402
from salsa_ros.tools.train import (TrainConfig, build_algo, load_config, make_raw_env,  # noqa: E402
                                   salsa_config_for, seed_everything)

torch.set_num_threads(1)
ALL = Smoothness(temporal=1.0, spatial=1.0, sigma=0.05, latent_step=1.0)


def _batch(n=4096, seed=0):
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(n, 3, generator=g)
    prev = torch.rand(n, 1, generator=g) * 2 - 1
    next_s = s + 0.1 * torch.randn(n, 3, generator=g)
    return s, prev, next_s


def test_constant_policy_has_zero_temporal_and_spatial_penalty():
    s, prev, next_s = _batch()

    def const(s_, p_):
        return torch.full((s_.shape[0], 1), 0.3)
    term, logs = smoothness_regulariser(const, s, prev, next_s, const(s, prev), ALL._replace(latent_step=0.0))
    assert float(term) == 0.0
    assert logs["smooth_temporal"] == 0.0 and logs["smooth_spatial"] == 0.0


def test_alternating_policy_pays_the_temporal_term_twice_its_amplitude():
    # u_t = -u_{t-1}: fed the action it took, the next step returns u_{t-1}, so ||Δu|| = 2|u|.
    s, prev, next_s = _batch()

    def alternate(s_, p_):
        return -p_
    u = alternate(s, prev)
    term, logs = smoothness_regulariser(alternate, s, prev, next_s, u, Smoothness(temporal=0.5))
    expect = 2.0 * float(prev.abs().mean())
    assert logs["smooth_temporal"] == pytest.approx(expect, rel=1e-6)
    assert float(term) == pytest.approx(0.5 * expect, rel=1e-6)
    # it does not depend on the state, so the spatial term is zero for it
    _, logs = smoothness_regulariser(alternate, s, prev, next_s, u, Smoothness(spatial=1.0))
    assert logs["smooth_spatial"] == 0.0


def test_spatial_term_is_the_policys_gain_times_the_mean_perturbation():
    # u = k s_0 with s~ = s + sigma xi: E|u~ - u| = k sigma E|xi| = k sigma sqrt(2/pi)
    s, prev, next_s = _batch(n=200000)
    k, sigma = 3.0, 0.05

    def linear(s_, p_):
        return k * s_[..., :1]
    _, logs = smoothness_regulariser(linear, s, prev, next_s, linear(s, prev), Smoothness(spatial=1.0, sigma=sigma),
                                     generator=torch.Generator().manual_seed(1))
    assert logs["smooth_spatial"] == pytest.approx(k * sigma * np.sqrt(2 / np.pi), rel=0.01)
    # sigma is in units of obs_scale: a scale of 2 on the perturbed coordinate doubles it
    scale = torch.tensor([2.0, 1.0, 1.0])
    _, logs2 = smoothness_regulariser(linear, s, prev, next_s, linear(s, prev), Smoothness(spatial=1.0, sigma=sigma),
                                      obs_scale=scale, generator=torch.Generator().manual_seed(1))
    assert logs2["smooth_spatial"] == pytest.approx(2 * logs["smooth_spatial"], rel=1e-5)


def test_latent_step_is_relative_to_the_latent():
    z = torch.tensor([[0.3, -0.4, 0.0], [0.1, 0.1, 0.1]])
    u = torch.zeros(2, 1)
    s, prev, next_s = torch.zeros(2, 3), torch.zeros(2, 1), torch.zeros(2, 3)
    w = Smoothness(latent_step=2.0)
    term, logs = smoothness_regulariser(None, s, prev, next_s, u, w, z=z, z_next=z.clone())
    assert logs["smooth_latent_step"] == 0.0 and float(term) == 0.0
    _, logs = smoothness_regulariser(None, s, prev, next_s, u, w, z=z, z_next=-z)  # z' - z = -2z
    assert logs["smooth_latent_step"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="z and z'"):
        smoothness_regulariser(None, s, prev, next_s, u, w)


def _model(tmp_path, algo, **kw):
    cfg = TrainConfig.from_dict(dict(env_id="Pendulum-v1", algo=algo, steps=300, seed=0, actor=[16, 16],
                                     critic=[32, 32], encoder=[8], decoder=[16], ae_steps=50, learning_starts=300,
                                     batch_size=32, eval_freq=0, final_eval_seeds=0, progress_bar=False,
                                     out=str(tmp_path / "run"), **kw))
    env = PrevActionWrapper(make_raw_env(cfg.env_id))
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    seed_everything(0, env)
    model = build_algo(cfg, env, scfg, None)
    model.learn(300)  # fills the buffer; learning_starts = steps: no update yet
    return model


def _after_updates(model):
    seed_everything(7)  # the same batches and noise for every variant
    model.train(gradient_steps=2, batch_size=32)
    return torch.cat([p.detach().flatten() for p in model.actor.salsa.dynamics_net.parameters()])


@pytest.mark.parametrize("algo", ["td3", "sac"])
@pytest.mark.parametrize("weights", [Smoothness(temporal=1.0), Smoothness(spatial=1.0),
                                     Smoothness(latent_step=1.0)])
def test_the_option_changes_the_actor_update(tmp_path, algo, weights):
    base = _after_updates(_model(tmp_path, algo))
    same = _after_updates(_model(tmp_path, algo))
    assert torch.equal(base, same)  # the comparison is deterministic
    m = _model(tmp_path, algo)
    m.smoothness = weights
    assert not torch.allclose(_after_updates(m), base)


def test_salsa_train_set_reaches_the_algorithm(tmp_path):
    cfg = load_config("config/train/pendulum.yaml", {"smooth_temporal": 0.5, "smooth_spatial": 2.0,
                                                     "smooth_sigma": 0.1, "out": str(tmp_path / "r")})
    env = PrevActionWrapper(make_raw_env(cfg.env_id))
    model = build_algo(cfg, env, salsa_config_for(cfg, make_raw_env(cfg.env_id)), None)
    assert model.smoothness == Smoothness(temporal=0.5, spatial=2.0, sigma=0.1, latent_step=0.0)
    assert TrainConfig().smooth_temporal == 0.0 and not build_algo(
        TrainConfig(env_id="Pendulum-v1", actor=[8], critic=[8], encoder=[8], decoder=[8]), env,
        salsa_config_for(TrainConfig(env_id="Pendulum-v1", actor=[8], encoder=[8], decoder=[8]),
                         make_raw_env("Pendulum-v1")), None).smoothness.active


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_the_weights_survive_an_sb3_save_and_load(tmp_path, algo):
    # --resume loads the SB3 checkpoint: its JSON data turns the NamedTuple into a list
    from salsa_ros.tools.train import algo_class
    m = _model(tmp_path, algo)
    m.smoothness = Smoothness(temporal=0.25, spatial=0.5, sigma=0.1, latent_step=0.0)
    m.save(str(tmp_path / "ck.zip"))
    back = algo_class(algo).load(str(tmp_path / "ck.zip"), env=PrevActionWrapper(make_raw_env("Pendulum-v1")))
    assert back.smoothness == Smoothness(temporal=0.25, spatial=0.5, sigma=0.1, latent_step=0.0)
