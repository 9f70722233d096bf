# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Robot scale: model files up to the paper's Humanoid row (h = 128) load, oversized ones are refused before
anything is allocated, and the tracked exterior eigenvalues (runtime/stability/dominant_eig.py) agree with
the full solve or fall back to it."""
import json
import tracemalloc

import numpy as np
import pytest

from salsa_ros import ModelFileError, load_model
from salsa_ros.runtime.model_file import LIMITS, SalsaConfig, write_model_file
from salsa_ros.runtime.stability.dominant_eig import DominantEig, exterior_indices

HUMANOID = dict(obs_dim=348, action_dim=17, action_low=[-0.4] * 17, action_high=[0.4] * 17,
                encoder_hidden=[256, 256], decoder_hidden=[256, 256], dynamics_hidden=[400, 200, 100])


def _random_arrays(cfg: SalsaConfig, rng) -> dict:
    arrays = {k: (rng.normal(size=s) / np.sqrt(s[-1])).astype(np.float32) for k, s in cfg.weight_shapes().items()
              if len(s) == 2}
    arrays.update({k: np.zeros(s, np.float32) for k, s in cfg.weight_shapes().items() if k.endswith(".bias")})
    for k in ("action_low", "action_high", "obs_offset", "obs_scale"):
        arrays[k] = np.asarray(getattr(cfg, k), np.float32)
    return arrays


def test_the_papers_humanoid_h128_model_loads_and_its_kernel_runs(tmp_path):
    cfg = SalsaConfig(latent_dim=128, **HUMANOID)
    # dynamics 348-400-200-100-16384: 1,894,684; encoder 17-256-256-128: 103,296; decoder 128-256-256-17: 103,185
    assert cfg.n_parameters() == 2_101_165
    rng = np.random.default_rng(0)
    meta = {"env_id": "Humanoid-v5", "library_version": "t", "provenance": {}}
    write_model_file(tmp_path / "h128.npz", cfg, _random_arrays(cfg, rng), meta)
    m = load_model(tmp_path / "h128.npz")
    k = m.evaluate(rng.normal(size=348), rng.uniform(-0.4, 0.4, 17))
    M = np.eye(128) + k.A[0] if k.A.ndim == 3 else np.eye(128) + k.A
    assert k.eigenvalues.shape[-1] == 128
    np.testing.assert_allclose(float(np.ravel(k.spectral_radius)[0]), np.abs(np.linalg.eigvals(M)).max(), rtol=1e-12)


@pytest.mark.parametrize("change,fragment", [
    (dict(latent_dim=129), "'latent_dim' = 129 exceeds the limit 128"),
    (dict(latent_dim=128, dynamics_hidden=[4096, 4096]), "parameters, more than the limit"),  # 4096 x 128^2 = 67M
    (dict(latent_dim=128, obs_dim=4097), "'obs_dim' = 4097 exceeds the limit"),
])
def test_an_oversized_config_is_refused_in_one_line_before_allocation(tmp_path, change, fragment):
    """The file declares a model the limits refuse; it carries the h = 32 weights only (a few MB), and the
    reader must refuse from the metadata alone: it allocates far less than the declared model would need."""
    cfg = SalsaConfig(latent_dim=32, **HUMANOID)
    path = tmp_path / "big.npz"
    write_model_file(path, cfg, _random_arrays(cfg, np.random.default_rng(1)),
                     {"env_id": "Humanoid-v5", "library_version": "t", "provenance": {}})
    with np.load(path, allow_pickle=False) as z:
        entries = {k: z[k] for k in z.files}
    meta = json.loads(entries["__metadata__"].tobytes())
    meta["config"].update(change)
    entries["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **entries)
    tracemalloc.start()
    try:
        with pytest.raises(ModelFileError) as e:
            load_model(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "\n" not in str(e.value) and fragment in str(e.value), str(e.value)
    assert peak < 2 * 2 ** 20  # not one weight array was read (h = 32's dynamics output layer alone is 400 kB)


def test_limits_admit_the_paper_and_bound_the_reader():
    assert LIMITS["latent_dim"] == 128
    assert LIMITS["parameters"] * 8 <= 200 * 2 ** 20


# --- tracked exterior eigenvalues --------------------------------------------------------------------------
def _exact(M):
    lam = np.linalg.eigvals(M)
    return np.abs(lam).max(), np.abs(lam - 1).max(), np.abs(lam.imag).max()


@pytest.mark.parametrize("n", [40, 64, 128])
def test_tracked_values_agree_with_the_full_solve_along_a_slow_drift(n):
    rng = np.random.default_rng(n)
    M0 = np.eye(n) + rng.normal(size=(n, n)) * 0.5 / np.sqrt(n)
    D = rng.normal(size=(n, n)) / np.sqrt(n)
    d = DominantEig(n, max_iter=8)
    tracked = 0
    for t in range(12):
        M = M0 + 1e-6 * t * D
        r = d(M)
        tracked += not r.full
        np.testing.assert_allclose([r.spectral_radius, r.spectral_radius_a, r.max_imag], _exact(M), rtol=0, atol=1e-9)
        assert r.bound <= 1e-10 and (r.bound == 0.0) == r.full
    assert tracked >= 10  # the first call is a full solve; a 1e-6 drift is tracked, not re-solved


def test_a_jump_the_basis_cannot_follow_falls_back_to_the_full_solve():
    rng = np.random.default_rng(7)
    n = 64
    d = DominantEig(n, max_iter=2)
    d(np.eye(n) + 0.05 * rng.normal(size=(n, n)))
    M = np.eye(n) + 0.08 * rng.normal(size=(n, n))  # an unrelated matrix
    r = d(M)
    assert r.full and d.counts["fallback"] == 1
    np.testing.assert_allclose([r.spectral_radius, r.spectral_radius_a, r.max_imag], _exact(M), rtol=1e-12)
    assert r.eigenvalues.shape == (n,)


def test_exterior_indices_pick_each_maximum_and_its_conjugate():
    theta = np.array([1.2 + 0j, 0.1 + 0.3j, 0.1 - 0.3j, -0.5 + 0j, 0.9 + 0.05j, 0.9 - 0.05j])
    # |theta| max: 1.2; |theta - 1| max: -0.5; |Im| max: 0.1 +- 0.3j
    assert exterior_indices(theta).tolist() == [0, 1, 2, 3]


def test_kernel_hook_uses_the_route_on_the_one_row_path(small_model, rng):
    k = small_model.fast
    calls = []

    def route(M):
        calls.append(M.copy())
        return np.array([2.0 + 0j]), 2.0, 1.0, 0.0
    obs, prev = rng.normal(size=(1, 3)), rng.uniform(-2, 2, (1, 1))
    ref = k.evaluate(obs, prev, True)
    backend = k.backend
    k.eig_route = route
    try:
        got = k.evaluate(obs, prev, True)
    finally:
        k.eig_route = None
    np.testing.assert_allclose(calls[0], np.eye(3) + ref.A[0], rtol=0, atol=1e-12)  # ref: maybe the compiled step
    assert float(got.spectral_radius[0]) == 2.0 and float(got.spectral_radius_a[0]) == 1.0
    np.testing.assert_allclose(got.action, ref.action, rtol=0, atol=1e-12)  # only the spectrum comes from the route
    assert k.backend == backend  # clearing the route restores the backend


@pytest.mark.parametrize("kw,fragment", [(dict(n=0), "n must"), (dict(n=8, tol=0.0), "tol"),
                                         (dict(n=8, max_iter=0), "max_iter")])
def test_bad_settings_are_refused(kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        DominantEig(**kw)
    with pytest.raises(ValueError, match=r"\(8, 8\)"):
        DominantEig(8)(np.eye(7))
