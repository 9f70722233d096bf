"""The per-step kernel (numpy) against the torch model, the training-time definition, at 1e-9 in float64.

The reference for the action Jacobian is torch autograd through SalsaNet.step_unit; for the gap,
Enc(Dec(z')) computed by the torch networks; for the eigenvalues, numpy's eigvals of I + A from torch.
"""
import numpy as np
import pytest
import torch

from conftest import _small_net
from salsa_ros import load_model, save_model

CASES = [(False, 1, 3), (True, 2, 4), (False, 3, 8), (True, 1, 3)]


def _torch_reference(net, obs, prev):
    """Every kernel field from the torch model in float64 (autograd for the Jacobians)."""
    net = net.double()
    ot, pt = torch.tensor(obs), torch.tensor(prev)

    def raw_of(o, p):
        return net.step_unit(o, net.to_unit(p), straight_through=False)[4]

    with torch.no_grad():
        u, A, z, z_next, raw = net.step_unit(ot, net.to_unit(pt), straight_through=False)
        back = net.encode(net.decode(z_next))
    jac_raw = torch.func.vmap(torch.func.jacrev(raw_of, argnums=1))(ot, pt).detach().numpy()
    half = 0.5 * (net.action_high - net.action_low).numpy()
    jac_raw = jac_raw * half[None, :, None]  # d a_env / d raw_unit on the output side
    jac = np.where((np.abs(raw.numpy()) > 1.0)[:, :, None], 0.0, jac_raw)
    M = np.eye(A.shape[-1]) + A.numpy()
    eig = np.linalg.eigvals(M)
    net.float()
    return {"A": A.numpy(), "z": z.numpy(), "z_next": z_next.numpy(), "raw": raw.numpy(),
            "action": net.double().from_unit(u).detach().numpy(), "gap": (back - z_next).norm(dim=-1).numpy(),
            "jac": jac, "jac_raw": jac_raw, "eig": eig}


@pytest.mark.parametrize("uses_prev,m,h", CASES)
def test_kernel_equals_the_torch_model(tmp_path, rng, uses_prev, m, h):
    net, _ = _small_net(action_dim=m, latent_dim=h, uses_prev=uses_prev, ae_steps=200,
                        low=(-2.0, 0.0, -1.0), high=(2.0, 3.0, 1.0), obs_norm=True)
    save_model(tmp_path / "m.npz", net, "test")
    model = load_model(tmp_path / "m.npz")
    n = 60
    obs = rng.normal(scale=2.0, size=(n, 3))
    prev = model.action_low + rng.uniform(-0.1, 1.1, size=(n, m)) * (model.action_high - model.action_low)
    prev = np.clip(prev, model.action_low, model.action_high)
    ref = _torch_reference(net, obs, prev)
    net.float()
    k = model.evaluate(obs, prev)
    tol = dict(rtol=0, atol=1e-9)
    np.testing.assert_allclose(k.A, ref["A"], **tol)
    np.testing.assert_allclose(k.z, ref["z"], **tol)
    np.testing.assert_allclose(k.z_next, ref["z_next"], **tol)
    np.testing.assert_allclose(k.raw_action_unit, ref["raw"], **tol)
    np.testing.assert_allclose(k.action, ref["action"], **tol)
    np.testing.assert_allclose(k.manifold_gap, ref["gap"], **tol)
    np.testing.assert_allclose(k.jacobian, ref["jac"], **tol)
    rho_j = np.abs(np.linalg.eigvals(ref["jac"])).max(-1)
    rho_jraw = np.abs(np.linalg.eigvals(ref["jac_raw"])).max(-1)
    np.testing.assert_allclose(k.action_spectral_radius, rho_j, **tol)
    np.testing.assert_allclose(k.raw_action_spectral_radius, rho_jraw, **tol)
    # eigenvalues of I + A: as a multiset, and sorted by descending modulus
    mods = np.sort(np.abs(ref["eig"]), axis=-1)[:, ::-1]
    np.testing.assert_allclose(np.abs(k.eigenvalues), mods, **tol)
    np.testing.assert_allclose(k.spectral_radius, mods[:, 0], **tol)
    np.testing.assert_allclose(k.spectral_radius_a, np.abs(ref["eig"] - 1.0).max(-1), atol=1e-9)
    np.testing.assert_allclose(k.max_imag, np.abs(ref["eig"].imag).max(-1), **tol)
    assert (np.abs(k.raw_action_unit) > 1).any(), "the case should include clipped actions"


@pytest.mark.parametrize("uses_prev,m,h", CASES)
def test_one_row_path_equals_the_batched_path(tmp_path, rng, uses_prev, m, h):
    """The monitor calls the kernel with one row (a separate, leaner code path); it must give the batch's values."""
    net, _ = _small_net(action_dim=m, latent_dim=h, uses_prev=uses_prev, ae_steps=100, low=(-2.0, 0.0, -1.0),
                        high=(2.0, 3.0, 1.0), obs_norm=True)
    save_model(tmp_path / "m.npz", net, "test")
    model = load_model(tmp_path / "m.npz")
    obs = rng.normal(scale=2.0, size=(20, 3))
    prev = np.clip(model.action_low + rng.uniform(size=(20, m)) * (model.action_high - model.action_low),
                   model.action_low, model.action_high)
    batch = model.evaluate(obs, prev)
    for i in range(20):
        one = model.fast.evaluate(obs[i:i + 1], prev[i:i + 1])
        for name in batch._fields:
            np.testing.assert_allclose(getattr(one, name)[0], getattr(batch, name)[i], rtol=0, atol=1e-12,
                                       err_msg=name)
    nod = model.fast.evaluate(obs[:1], prev[:1], diagnostics=False)
    assert nod.jacobian is None and np.isnan(nod.manifold_gap[0]) and np.isnan(nod.action_spectral_radius[0])
    np.testing.assert_allclose(nod.action[0], batch.action[0], atol=1e-12)


def test_leading_dimensions_are_kept(small_model, rng):
    obs = rng.normal(size=(2, 5, 3))
    prev = rng.uniform(-2, 2, size=(2, 5, 1))
    k = small_model.evaluate(obs, prev)
    assert k.A.shape == (2, 5, 3, 3) and k.eigenvalues.shape == (2, 5, 3) and k.jacobian.shape == (2, 5, 1, 1)
    assert k.spectral_radius.shape == (2, 5) and k.action.shape == (2, 5, 1)
    flat = small_model.evaluate(obs.reshape(10, 3), prev.reshape(10, 1))
    np.testing.assert_allclose(k.spectral_radius.reshape(10), flat.spectral_radius, atol=1e-12)


@pytest.mark.parametrize("uses_prev,m,h", [(False, 1, 3), (True, 2, 4)])
def test_pieces_equal_the_torch_networks(tmp_path, rng, uses_prev, m, h):
    """to_unit/from_unit, encode, decode_unit, dynamics(_input), propagator and step, each against SalsaNet."""
    net, _ = _small_net(action_dim=m, latent_dim=h, uses_prev=uses_prev, ae_steps=0, low=(-2.0, 0.0), high=(2.0, 3.0),
                        obs_norm=True)
    save_model(tmp_path / "m.npz", net, "test")
    K = load_model(tmp_path / "m.npz").fast
    net = net.double()
    lo, hi = np.array([-2.0, 0.0][:m]), np.array([2.0, 3.0][:m])
    obs = rng.normal(scale=2.0, size=(7, 3))
    prev = lo + rng.uniform(size=(7, m)) * (hi - lo)
    with torch.no_grad():
        u_ref = net.to_unit(torch.tensor(prev)).numpy()
        z_ref = net.encode(torch.tensor(u_ref)).numpy()
        zq = rng.uniform(-1, 1, size=(7, h))
        dec_ref = net.decode(torch.tensor(zq)).numpy()
        x_ref = net.dynamics_input(torch.tensor(obs), torch.tensor(u_ref)).numpy()
        A_ref = net.dynamics_matrix(torch.tensor(obs), torch.tensor(u_ref)).numpy()
    tol = dict(rtol=0, atol=1e-12)
    assert (K.h, K.m, K.n, K.uses_prev) == (h, m, 3, uses_prev)
    np.testing.assert_allclose(K.to_unit(prev), u_ref, **tol)
    np.testing.assert_allclose(K.from_unit(u_ref), prev, **tol)
    np.testing.assert_allclose(K.from_unit(-np.ones(m)), lo, **tol)
    np.testing.assert_allclose(K.from_unit(np.ones(m)), hi, **tol)
    np.testing.assert_allclose(K.encode(prev), z_ref, **tol)
    np.testing.assert_allclose(K.decode_unit(zq), dec_ref, **tol)
    np.testing.assert_allclose(K.dynamics_input(obs, prev), x_ref, **tol)
    np.testing.assert_allclose(K.dynamics(obs, prev), A_ref, **tol)
    np.testing.assert_allclose(K.propagator(obs, prev), np.eye(h) + A_ref, **tol)
    if uses_prev:
        with pytest.raises(ValueError, match="needs prev_action"):
            K.dynamics(obs)
        # one prev for many observations broadcasts
        np.testing.assert_allclose(K.dynamics_input(obs, prev[0])[:, 3:], np.broadcast_to(u_ref[0], (7, m)), **tol)
    else:
        assert K.dynamics_input(obs).shape == (7, 3)
    s, full = K.step(obs, prev), K.evaluate(obs, prev, diagnostics=True)
    assert s.jacobian is None and np.isnan(s.manifold_gap).all() and np.isnan(s.action_spectral_radius).all()
    assert np.isnan(s.raw_action_spectral_radius).all()
    for name in ("A", "eigenvalues", "spectral_radius", "z", "z_next", "raw_action_unit", "action"):
        np.testing.assert_allclose(getattr(s, name), getattr(full, name), err_msg=name, **tol)


def test_sorted_eigenvalues_known_orders_ties_and_failures():
    from salsa_ros.runtime.kernel import _sorted_eigenvalues_one, sorted_eigenvalues
    # distinct moduli: descending
    e = sorted_eigenvalues(np.diag([0.5, -2.0, 1.0])[None])[0]
    np.testing.assert_allclose(e, [-2.0, 1.0, 0.5], rtol=0, atol=1e-15)
    # equal moduli keep LAPACK's (diagonal) order: stable
    np.testing.assert_array_equal(sorted_eigenvalues(np.diag([1.0, -1.0, 0.2])[None])[0].real, [1.0, -1.0, 0.2])
    np.testing.assert_array_equal(sorted_eigenvalues(np.diag([-1.0, 1.0, 0.2])[None])[0].real, [-1.0, 1.0, 0.2])
    # a rotation pair of modulus 0.9 below a real 1.2; the one-row and batched paths agree exactly
    c, s = 0.9 * np.cos(0.4), 0.9 * np.sin(0.4)
    M = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.2]])
    one = sorted_eigenvalues(M[None])[0]
    batch = sorted_eigenvalues(np.stack([M, np.diag([0.1, 0.2, 0.3])]))
    assert one[0] == pytest.approx(1.2, abs=1e-14) and np.abs(one[1:]) == pytest.approx([0.9, 0.9], abs=1e-14)
    assert sorted(one[1:].imag) == pytest.approx([-s, s], abs=1e-14)
    np.testing.assert_allclose(batch[0], one, rtol=0, atol=1e-14)
    np.testing.assert_allclose(batch[1], [0.3, 0.2, 0.1], rtol=0, atol=1e-15)
    eig, mod = _sorted_eigenvalues_one(M)
    np.testing.assert_allclose(mod, np.abs(eig), rtol=0, atol=0)
    assert eig.dtype == np.complex128 and batch.dtype == np.complex128
    # leading dimensions, complex input
    Z = (np.diag([1j, 2.0, 0.5]) + 0.0j)[None, None]
    np.testing.assert_allclose(sorted_eigenvalues(Z)[0, 0], [2.0, 1j, 0.5], atol=1e-15)
    # LAPACK cannot run on NaN: the same LinAlgError as numpy's eigvals
    with pytest.raises(np.linalg.LinAlgError):
        _sorted_eigenvalues_one(np.full((3, 3), np.nan))
