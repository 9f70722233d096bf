# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Every shipped model loads through load_model with its provenance intact and consistent."""
from pathlib import Path

import numpy as np
import pytest

from salsa_ros import load_model

MODELS = sorted((Path(__file__).resolve().parents[1] / "salsa_ros" / "models").glob("*.npz"))
REQUIRED = ("command", "seed", "steps", "algorithm", "hyperparameters", "ae_recon_mse", "zero_latent",
            "evaluation", "wall_s", "train_wall_s")


def test_required_models_are_shipped():
    names = {p.name for p in MODELS}
    assert {"pendulum_h3.npz", "cartpole_h3.npz"} <= names, names


@pytest.mark.parametrize("path", MODELS, ids=[p.name for p in MODELS])
def test_shipped_model_metadata(path):
    m = load_model(path)
    meta, prov = m.metadata, m.metadata["provenance"]
    for k in REQUIRED:
        assert k in prov, f"{path.name}: provenance lacks {k!r}"
    hp = prov["hyperparameters"]
    assert meta["env_id"] == hp["env_id"]
    assert prov["seed"] == hp["seed"] and prov["steps"] == hp["steps"] and prov["algorithm"] == hp["algo"]
    assert prov["command"].startswith("salsa-train ")
    # The file name states the latent size.
    assert path.stem.endswith(f"_h{m.latent_dim}") and m.latent_dim == hp["latent_dim"]
    # Dimensions agree with the environment.
    from salsa_ros.tools.envs import make_env
    env = make_env(meta["env_id"], **(hp.get("env_kwargs") or {}))
    assert m.obs_dim == env.observation_space.shape[0]
    assert m.action_dim == env.action_space.shape[0]
    np.testing.assert_allclose(m.action_low, env.action_space.low)
    np.testing.assert_allclose(m.action_high, env.action_space.high)
    assert m.config.dynamics_hidden == hp["actor"]
    # The evaluation figures are consistent with the returns they summarise.
    ev = prov["evaluation"]
    assert ev["seeds"] == list(range(100))
    assert len(ev["returns"]) == len(ev["seeds"])
    assert ev["mean"] == pytest.approx(np.mean(ev["returns"]))
    assert ev["std"] == pytest.approx(np.std(ev["returns"]))
    # the action autoencoder's grid reconstruction; BipedalWalker's 4 action dimensions reconstruct less well
    # (the paper reports the same): 1.0e-05 at h = 6 (MODELS.md)
    assert prov["ae_recon_mse"] < (2e-5 if path.name.startswith("bipedalwalker") else 1e-5)
    assert prov["zero_latent"]["enc_reset_norm"] > 0.05


@pytest.mark.parametrize("path", MODELS, ids=[p.name for p in MODELS])
def test_shipped_model_reproduces_its_first_evaluation_episode(path):
    from salsa_ros.tools.evaluate import evaluate_model
    m = load_model(path)
    ev = m.metadata["provenance"]["evaluation"]
    hp = m.metadata["provenance"]["hyperparameters"]
    r = evaluate_model(m, m.metadata["env_id"], [0], env_kwargs=hp.get("env_kwargs") or None)
    assert r["returns"][0] == pytest.approx(ev["returns"][0], rel=1e-6, abs=1e-6)
