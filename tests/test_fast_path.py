"""The numpy fast path agrees with torch to 1e-5."""
import numpy as np
import pytest

from salsa_ros import load_model, save_model
from salsa_ros.stability import local_stability
from conftest import _small_net


@pytest.mark.parametrize("uses_prev,m,h", [(False, 1, 3), (True, 2, 4), (False, 3, 8)])
def test_fast_path_matches_torch(tmp_path, rng, uses_prev, m, h):
    net, _ = _small_net(action_dim=m, latent_dim=h, uses_prev=uses_prev, ae_steps=200,
                        low=(-2.0, 0.0, -1.0), high=(2.0, 3.0, 1.0))
    save_model(tmp_path / "m.pt", net, "test")
    model = load_model(tmp_path / "m.pt")
    fast = model.fast
    obs = rng.normal(scale=2.0, size=(50, 3))
    prev = model.action_low + rng.uniform(size=(50, m)) * (model.action_high - model.action_low)
    ref = model.step(obs, prev)
    got = fast.step(obs, prev)
    for name in ("action", "A", "z", "z_next", "raw_action_unit"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), atol=1e-5, err_msg=name)
    for i in (0, 17, 49):
        A, lam = fast.eig_step(obs[i], prev[i])
        np.testing.assert_allclose(A, ref.A[i], atol=1e-5)
        ls = local_stability(ref.A[i])
        assert np.abs(lam).max() == pytest.approx(float(ls.spectral_radius), abs=1e-5)
    np.testing.assert_allclose(fast.dynamics(obs, prev), model.dynamics(obs, prev), atol=1e-5)
