# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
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


# --- hand-built kernels (tests issue: boundaries, ties and shapes the torch-trained cases never hit) -----------------
def _np_mlp(layers, x):
    """Reference ReLU MLP with a linear last layer, written out here."""
    for i, (wt, b) in enumerate(layers):
        x = x @ np.asarray(wt, np.float64) + np.asarray(b, np.float64)
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def _designed_kernel():
    """n = 1, m = 2, h = 2, weights set by hand and given as float32 arrays (as a torch state dict holds them).

    At a_{t-1} = (0, 0) (the middle of [-1, 1] x [-2, 2], so u = 0 exactly): the encoder's hidden
    pre-activations are (1, 1, 1, 0), the 4th unit exactly at its ReLU kink; its output is exactly 0, so
    z = z' = 0 and raw = Dec(0) = (-1.25, 1.0): the first component beyond the limit, the second exactly
    on it. Every value is exact in float32 except 1 / obs_scale = 1 / 3.
    """
    from salsa_ros.runtime.kernel import Kernel
    f32 = lambda a: np.array(a, dtype=np.float32)  # noqa: E731
    enc = [(f32([[1, 0, 2, 1], [0, 1, 1, -1]]), f32([1, 1, 1, 0])),
           (f32([[1, 0], [0, 1], [-1, -1], [2, 1]]), f32([0, 0]))]
    dec = [(f32([[1, 0, -1], [0.5, 1, 1]]), f32([1, 0.5, 0.25])),
           (f32([[1, 0.5], [-1, 1], [0.5, 2]]), f32([-1.875, -0.5]))]
    dyn = [(f32([[0.2, -0.4, 0.6, 0.1]]), f32([0.1, 0.3, -0.2, -0.1]))]
    K = Kernel(enc, dec, dyn, 2, 2, 1, False, f32([-1, -2]), f32([1, 2]), f32([0.5]), f32([3.0]))
    return K, enc, dec, dyn


def test_jacobian_at_a_relu_kink_and_an_action_exactly_at_its_limit():
    """d a_t / d a_{t-1} by the chain rule written out by hand, on the one-row and the batched path.

    ReLU'(0) = 0 (torch's convention, which the kernel is held to): the encoder unit sitting exactly at its
    kink contributes nothing. A raw action exactly at the limit (|raw| = 1) is not clipped: its row of J
    is kept; only the component beyond the limit gets a zero row. With m = 2, rho(J) is an eigenvalue
    modulus, not |J_00|.
    """
    K, enc, dec, dyn = _designed_kernel()
    obs = np.array([[2.0], [-1.0]])
    prev = np.zeros((1, 2))
    half = np.array([1.0, 2.0])
    dz_du = np.array([[-1.0, -1.0], [-2.0, 0.0]])     # tanh'(0) = 1 times enc's Jacobian, kink unit off
    ddec = np.array([[0.5, 0.0], [-1.5, 3.25]])       # d raw / d z' (decoder hidden units all active)
    x = (obs - 0.5) / 3.0
    np.testing.assert_allclose(K.dynamics_input(obs), x, rtol=1e-15, atol=0)
    batch = K.evaluate(obs, prev)
    for i in range(2):
        one = K.evaluate(obs[i:i + 1], prev)  # the one-row path
        A = 2.0 * np.tanh(x[i] @ np.asarray(dyn[0][0], np.float64) + np.asarray(dyn[0][1], np.float64))
        A = A.reshape(2, 2)
        J_raw = half[:, None] * (ddec @ (np.eye(2) + A) @ dz_du) / half[None, :]
        J = J_raw * np.array([[0.0], [1.0]])  # row 0 beyond the limit (raw -1.25), row 1 on it (raw 1.0)
        rho_raw, rho_j = np.abs(np.linalg.eigvals(J_raw)).max(), abs(J[1, 1])
        assert abs(rho_raw - abs(J_raw[0, 0])) > 0.1 and rho_j > 0.1  # the case tells rho from |J_00|
        back = np.tanh(_np_mlp(enc, np.array([-1.25, 1.0])))
        for k, r in ((one, 0), (batch, i)):
            np.testing.assert_allclose(k.A[r], A, rtol=0, atol=1e-12)
            assert k.z[r].tolist() == [0.0, 0.0] and k.z_next[r].tolist() == [0.0, 0.0]
            assert k.raw_action_unit[r].tolist() == [-1.25, 1.0] and k.action[r].tolist() == [-1.0, 2.0]
            np.testing.assert_allclose(k.jacobian[r], J, rtol=0, atol=1e-12)
            assert k.raw_action_spectral_radius[r] == pytest.approx(rho_raw, rel=1e-12)
            assert k.action_spectral_radius[r] == pytest.approx(rho_j, rel=1e-12)
            assert k.manifold_gap[r] == pytest.approx(np.linalg.norm(back), rel=1e-12)
            assert k.eigenvalues.dtype == np.complex128


def _random_kernel(n, m, h, seed):
    """A kernel built directly from float64 arrays (uses_prev False), and its layers for the reference."""
    from salsa_ros.runtime.kernel import Kernel
    g = np.random.default_rng(seed)

    def net(d_in, widths):
        return [(g.normal(size=(a, b)), g.normal(scale=0.3, size=b)) for a, b in zip([d_in] + widths[:-1], widths)]

    enc, dec, dyn = net(m, [8, h]), net(h, [8, m]), net(n, [8, h * h])
    low, high = -1.0 - g.uniform(size=m), 1.0 + g.uniform(size=m)
    off, scale = g.normal(size=n), 0.5 + g.uniform(size=n)
    return Kernel(enc, dec, dyn, h, m, n, False, low, high, off, scale), (enc, dec, dyn, low, high, off, scale)


def _reference_step(parts, obs, prev):
    """A_t, rho(I + A), rho(A), max |Im|, z, z', raw, a_t of one (s, a_prev) pair, in plain numpy."""
    enc, dec, dyn, low, high, off, scale = parts
    h = dec[0][0].shape[0]
    A = 2.0 * np.tanh(_np_mlp(dyn, (obs - off) / scale)).reshape(h, h)
    lam = np.linalg.eigvals(A)
    z = np.tanh(_np_mlp(enc, 2.0 * (prev - low) / (high - low) - 1.0))
    zn = (np.eye(h) + A) @ z
    raw = _np_mlp(dec, zn)
    action = low + (np.clip(raw, -1, 1) + 1.0) * (high - low) / 2.0
    return {"A": A, "spectral_radius": np.abs(lam + 1.0).max(), "spectral_radius_a": np.abs(lam).max(),
            "max_imag": np.abs(lam.imag).max(), "z": z, "z_next": zn, "raw_action_unit": raw, "action": action}


def test_broadcast_leading_shapes_of_every_field():
    """obs and prev broadcast against each other, whichever has the leading dimensions; every field keeps them.

    n = m = 1 so that a row count of 1 and a feature count of 1 cannot be confused; (1, n) against (1, 1, m)
    is not the one-row case.
    """
    K, parts = _random_kernel(1, 1, 2, seed=7)
    g = np.random.default_rng(8)
    o6, p6 = g.normal(scale=2.0, size=(6, 1)), g.uniform(-1.0, 1.0, size=(6, 1))
    cases = [(o6[:2], p6[:1]), (o6[:1], p6[:2]), (o6[:1, None], p6[:1]), (o6[:1], p6[:1, None]),
             (o6.reshape(2, 3, 1), p6.reshape(2, 3, 1)), (o6[0], p6[0])]
    for obs, prev in cases:
        lead = np.broadcast_shapes(obs.shape[:-1], prev.shape[:-1])
        ob, pb = np.broadcast_to(obs, lead + (1,)), np.broadcast_to(prev, lead + (1,))
        for diagnostics in (True, False):
            k = K.evaluate(obs, prev, diagnostics=diagnostics)
            for name, tail in (("A", (2, 2)), ("eigenvalues", (2,)), ("spectral_radius", ()),
                               ("spectral_radius_a", ()), ("max_imag", ()), ("z", (2,)), ("z_next", (2,)),
                               ("raw_action_unit", (1,)), ("action", (1,)), ("action_spectral_radius", ()),
                               ("manifold_gap", ()), ("raw_action_spectral_radius", ())):
                assert getattr(k, name).shape == lead + tail, (name, obs.shape, prev.shape)
            assert k.jacobian is None if not diagnostics else k.jacobian.shape == lead + (1, 1)
            for idx in np.ndindex(*lead):
                ref = _reference_step(parts, ob[idx], pb[idx])
                for name, want in ref.items():
                    np.testing.assert_allclose(getattr(k, name)[idx], want, rtol=1e-12, atol=1e-12,
                                               err_msg=f"{name} {obs.shape} {prev.shape}")


def test_dynamics_input_broadcasts_one_observation_over_many_actions(tmp_path, rng):
    net, _ = _small_net(action_dim=2, latent_dim=3, uses_prev=True, ae_steps=0, low=(-2.0, 0.0), high=(2.0, 3.0),
                        obs_norm=True)
    save_model(tmp_path / "m.npz", net, "test")
    K = load_model(tmp_path / "m.npz").fast
    obs = rng.normal(size=3)
    prev = np.array([[-2.0, 0.0], [0.0, 1.5], [2.0, 3.0]])
    x = K.dynamics_input(obs, prev)
    assert x.shape == (3, 5)
    off, scale = np.float32([0.1, -0.2, 0.3]), np.float32([1.5, 0.5, 2.0])  # as the model file stores them
    np.testing.assert_allclose(x[:, :3], np.broadcast_to((obs - off.astype(float)) / scale.astype(float), (3, 3)),
                               rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(x[:, 3:], [[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0]])


def test_sorted_eigenvalues_shapes_dtypes_and_precision():
    from salsa_ros.runtime.kernel import _sorted_eigenvalues_one, sorted_eigenvalues
    # a real batch with a leading 1 of more than three dimensions, a single 2-D matrix, B single 1 x 1 matrices
    M = np.stack([np.diag([0.5, -2.0, 1.0]), np.diag([0.1, 0.3, -0.2])])[None]
    np.testing.assert_array_equal(sorted_eigenvalues(M), [[[-2.0, 1.0, 0.5], [0.3, -0.2, 0.1]]])
    np.testing.assert_array_equal(sorted_eigenvalues(np.array([[3.0]])), [3.0])
    np.testing.assert_array_equal(sorted_eigenvalues(np.array([[[2.0]], [[-3.0]]])), [[2.0], [-3.0]])
    # one complex matrix (the one-row fast path is for real matrices only)
    Z = np.array([[1j, 0.5, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.5]])[None]
    np.testing.assert_allclose(sorted_eigenvalues(Z)[0], [2.0, 1j, 0.5], rtol=0, atol=1e-15)
    # a real spectrum still comes back complex, on both paths
    eig, mod = _sorted_eigenvalues_one(np.diag([0.5, -2.0, 1.0]))
    assert eig.dtype == np.complex128 and eig.real.tolist() == [-2.0, 1.0, 0.5] and mod.tolist() == [2.0, 1.0, 0.5]
    assert sorted_eigenvalues(np.diag([0.5, -2.0, 1.0])[None]).dtype == np.complex128
    # a float32 matrix is solved in float64 (a float32 solve is off by ~1e-7)
    M32 = np.array([[0.3, 0.7, 0.1], [0.2, 0.4, 0.9], [0.5, 0.6, 0.8]], dtype=np.float32)
    ref = np.linalg.eigvals(M32.astype(np.float64))
    ref = ref[np.argsort(-np.abs(ref), kind="stable")]
    e32 = sorted_eigenvalues(M32[None])[0]
    assert e32.dtype == np.complex128
    np.testing.assert_allclose(e32, ref, rtol=0, atol=1e-13)
    # a NaN matrix: numpy's own complaint about the matrix, not about some other argument
    with pytest.raises(np.linalg.LinAlgError, match="infs or NaNs"), np.errstate(invalid="ignore"):
        _sorted_eigenvalues_one(np.full((3, 3), np.nan))
