# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The compiled one-row step (salsa_ros/runtime/_ckernel.c) against the numpy kernel, its reference, at 1e-12.

Every KernelStep field, on the shipped models (a recorded closed-loop run and states around each model's
observation normalisation) and on random models at h = 3..16; the public API's one-vector calls on it;
and the fallbacks to numpy (no build, a network that sees a_{t-1}, non-finite weights or inputs,
non-contiguous rows). Skipped where the extension was not built (the numpy kernel's own tests still run).
"""
import glob
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from salsa_ros import load_model
from salsa_ros.runtime import kernel as K

ROOT = Path(__file__).resolve().parents[1]
BUILT = glob.glob(str(ROOT / "salsa_ros" / "runtime" / "_ckernel*.so")) + glob.glob(
    str(ROOT / "salsa_ros" / "runtime" / "_ckernel*.pyd"))
needs_c = pytest.mark.skipif(not K.compiled_available() or os.environ.get("SALSA_ROS_KERNEL", "c") == "numpy",
                             reason="the compiled step is not built here, or SALSA_ROS_KERNEL=numpy")
SHIPPED = sorted(glob.glob(str(ROOT / "salsa_ros" / "models" / "*.npz")))
TOL = 1e-12


def test_a_built_extension_imports():
    """A build that left a module behind which does not import would silently fall back: fail instead."""
    if not BUILT:
        pytest.skip("no _ckernel build in this tree")
    assert K.compiled_available(), f"{BUILT} is there but salsa_ros.runtime._ckernel does not import"


def _assert_same(c, ref, where):
    assert c._fields == ref._fields
    for name, a, b in zip(c._fields, c, ref):
        if b is None:
            assert a is None, f"{where}: {name}"
            continue
        assert a.shape == b.shape and a.dtype == b.dtype, f"{where}: {name} {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
        assert np.array_equal(np.isnan(a), np.isnan(b)), f"{where}: {name} NaN pattern"
        ok = ~np.isnan(b)
        err = np.abs(a[ok] - b[ok]) / np.maximum(1.0, np.abs(b[ok]))
        assert err.size == 0 or err.max() <= TOL, f"{where}: {name} differs by {err.max():.3g} (relative)"


def _pairs(k, rng, count):
    """States around the model's normalisation (as the network saw in training) and actions, some clipped."""
    obs = k.obs_offset + rng.normal(size=(count, k.n)) / k.inv_obs_scale
    prev = k.low + rng.uniform(-0.1, 1.1, size=(count, k.m)) * (k.high - k.low)
    return obs, np.clip(prev, k.low, k.high)


def _compare(k, obs, prev, where):
    """The compiled step against the numpy one, one row (1, n) and one vector (n,), with and without diagnostics."""
    assert k.backend == "c"
    for i in range(len(obs)):
        for diag in (False, True):
            c1 = k.evaluate(obs[i:i + 1], prev[i:i + 1], diag)
            cv = k.evaluate(obs[i], prev[i], diag)
            k.set_backend("numpy")
            try:
                r1 = k.evaluate(obs[i:i + 1], prev[i:i + 1], diag)
                rv = k.evaluate(obs[i], prev[i], diag)
            finally:
                k.set_backend("c")
            _assert_same(c1, r1, f"{where} row {i} diagnostics={diag}")
            _assert_same(cv, rv, f"{where} vector {i} diagnostics={diag}")


@needs_c
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: Path(p).stem)
def test_shipped_models_compiled_equals_numpy(path):
    model = load_model(path)
    k = model.fast
    if k.uses_prev:  # A_t = N(s_t, a_{t-1}) (pendulum_prev_h3): the compiled step does not take it; numpy runs
        assert k.backend == "numpy"
        with pytest.raises(ValueError, match="the dynamics network sees a_"):
            k.set_backend("c", strict=True)
        return
    obs, prev = _pairs(k, np.random.default_rng(7), 40)
    _compare(k, obs, prev, Path(path).stem)
    assert (np.abs(k.evaluate(obs, prev).raw_action_unit) > 1).any() or k.m > 1, "some actions should clip"


@needs_c
def test_recorded_pendulum_run_compiled_equals_numpy():
    """The monitor's own inputs: the recorded closed-loop run of the shipped Pendulum model."""
    d = np.load(ROOT / "tests" / "fixtures" / "pre_lean_run.npz")
    k = load_model(ROOT / "salsa_ros" / "models" / "pendulum_h3.npz").fast
    obs, act = d["obs"][:150], d["act"][:150]
    prev = np.vstack([np.zeros((1, act.shape[1])), act[:-1]])
    _compare(k, obs, prev, "pre_lean_run")


def _random_kernel(n, m, h, seed, hidden=(24, 16)):
    g = np.random.default_rng(seed)

    def net(d_in, widths):
        dims = [d_in, *widths]
        return [(g.normal(scale=1.0 / np.sqrt(a), size=(a, b)), g.normal(scale=0.3, size=b))
                for a, b in zip(dims[:-1], dims[1:])]

    enc, dec, dyn = net(m, [*hidden, h]), net(h, [*hidden, m]), net(n, [*hidden, 2 * h, h * h])
    low, high = -1.0 - g.uniform(size=m), 1.0 + g.uniform(size=m)
    return K.Kernel(enc, dec, dyn, h, m, n, False, low, high, g.normal(size=n), 0.5 + g.uniform(size=n))


@needs_c
@pytest.mark.parametrize("h", [3, 4, 5, 6, 8, 11, 16])
@pytest.mark.parametrize("m", [1, 2, 3])
def test_random_models_compiled_equals_numpy(h, m):
    k = _random_kernel(5, m, h, seed=100 * h + m)
    obs, prev = _pairs(k, np.random.default_rng(h + m), 12)
    _compare(k, obs, prev, f"h={h} m={m}")


@needs_c
def test_results_do_not_share_memory_between_calls():
    """Each call gets fresh arrays: a report kept from one step must not change at the next (scratch is internal)."""
    k = _random_kernel(4, 2, 5, seed=1)
    obs, prev = _pairs(k, np.random.default_rng(0), 2)
    first = k.evaluate(obs[:1], prev[:1])
    kept = [None if a is None else a.copy() for a in first]
    k.evaluate(obs[1:], prev[1:])
    k.evaluate(obs[1], prev[1])
    for name, a, b in zip(first._fields, first, kept):
        assert b is None or np.array_equal(a, b, equal_nan=True), name


@needs_c
def test_what_the_compiled_step_does_not_take_goes_to_numpy():
    k = _random_kernel(4, 2, 3, seed=2)
    obs, prev = _pairs(k, np.random.default_rng(1), 3)
    ref = k.evaluate(obs, prev)  # the batched path (numpy)
    # a non-contiguous row (every other column of a wider array) and float32 inputs
    wide = np.repeat(obs, 2, axis=1)[:, ::2]
    assert not wide[0].flags.c_contiguous
    _assert_same(k.evaluate(wide[0], prev[0]), type(ref)(*(None if a is None else a[0] for a in ref)), "strided")
    assert k.compiled_step(wide[0], prev[0]) is None and k.compiled_step(obs[0].astype(np.float32), prev[0]) is None
    # a non-finite input: the compiled step declines, and the numpy path fails as before (LinAlgError)
    bad = obs[:1].copy()
    bad[0, 1] = np.nan
    assert k.compiled_step(bad[0], prev[0]) is None and k.compiled_action(bad[0], prev[0]) is None
    with pytest.raises(np.linalg.LinAlgError):
        k.evaluate(bad, prev[:1])
    # networks that see a_{t-1}, and non-finite weights, stay on numpy; asking for "c" says why
    enc, dec, dyn = k.enc, k.dec, k.dyn
    prev_net = [(np.vstack([dyn[0][0], np.ones((2, dyn[0][0].shape[1]))]), dyn[0][1])] + dyn[1:]
    kp = K.Kernel(enc, dec, prev_net, 3, 2, 4, True, k.low, k.high, k.obs_offset, 1 / k.inv_obs_scale)
    assert kp.backend == "numpy"
    with pytest.raises(ValueError, match="sees a_"):
        kp.set_backend("c")
    inf_dec = [(dec[0][0].copy(), dec[0][1].copy())] + dec[1:]
    inf_dec[0][0][0, 0] = np.inf
    ki = K.Kernel(enc, inf_dec, dyn, 3, 2, 4, False, k.low, k.high, k.obs_offset, 1 / k.inv_obs_scale)
    assert ki.backend == "numpy"
    with pytest.raises(ValueError, match="finite"):
        ki.set_backend("c")
    with pytest.raises(ValueError, match="backend must be one of"):
        k.set_backend("fortran")


@needs_c
def test_public_one_vector_calls_take_the_compiled_step_and_equal_the_batch():
    model = load_model(ROOT / "salsa_ros" / "models" / "lunarlander_h3.npz")
    assert model.fast.backend == "c"
    obs, prev = _pairs(model.fast, np.random.default_rng(3), 5)
    batch = model.evaluate(obs, prev)
    for i in range(5):
        a = model.act(obs[i], prev[i])
        assert a.shape == (2,)
        np.testing.assert_allclose(a, batch.action[i], rtol=0, atol=TOL)
        one = model.evaluate(obs[i], prev[i])
        assert one.A.shape == (3, 3) and one.spectral_radius.shape == () and one.jacobian.shape == (2, 2)
        for name in batch._fields:
            np.testing.assert_allclose(getattr(one, name), getattr(batch, name)[i], rtol=0, atol=TOL, err_msg=name)
        np.testing.assert_allclose(model.dynamics(obs[i]), batch.A[i], rtol=0, atol=TOL)
    np.testing.assert_allclose(model.act(obs[0]), model.act(obs[:1], model.reset_action[None])[0], atol=TOL)
    with pytest.raises(ValueError, match="obs contains NaN or Inf"):
        model.act(np.array([np.nan] + [0.0] * 7), prev[0])
    with pytest.raises(ValueError, match="prev_action contains NaN or Inf"):
        model.act(obs[0], np.array([0.0, np.inf]))
    with pytest.raises(ValueError, match="last dimension 8"):
        model.act(obs[0, :5], prev[0])


def _backend_in_subprocess(code: str, env_extra: dict) -> str:
    env = dict(os.environ, **env_extra)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_without_the_extension_the_numpy_kernel_runs():
    """A tree where the module is missing (blocked here as an import failure) or switched off by the environment."""
    code = ("import sys\n{block}from salsa_ros import load_model\nfrom salsa_ros.runtime import kernel\n"
            "m = load_model('salsa_ros/models/pendulum_h3.npz')\n"
            "print(kernel.compiled_available(), m.fast.backend, round(float(m.act([1.0, 0.0, 0.0], [0.0])[0]), 9))")
    blocked = _backend_in_subprocess(code.format(block="sys.modules['salsa_ros.runtime._ckernel'] = None\n"), {})
    off = _backend_in_subprocess(code.format(block=""), {"SALSA_ROS_KERNEL": "numpy"})
    assert blocked.split()[:2] == ["False", "numpy"]
    assert off.split()[1] == "numpy"
    if K.compiled_available():  # (the environment's SALSA_ROS_KERNEL is overridden here)
        on = _backend_in_subprocess(code.format(block=""), {"SALSA_ROS_KERNEL": "c"})
        assert on.split()[:2] == ["True", "c"] and on.split()[2] == blocked.split()[2] == off.split()[2]


def test_the_monitor_says_which_kernel_in_its_diagnostics():
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    model = load_model(ROOT / "salsa_ros" / "models" / "pendulum_h3.npz")
    mon = StabilityMonitor(model, kreiss_every=0)
    r = mon.on_observation([1.0, 0.0, 0.0], 0.0)
    assert dict(mon.status(0.1).values)["kernel_backend"] == model.fast.backend
    forced_off = os.environ.get("SALSA_ROS_KERNEL", "c") == "numpy"
    assert model.fast.backend == ("c" if K.compiled_available() and not forced_off else "numpy")
    model.fast.set_backend("numpy")
    r2 = mon.on_observation([1.0, 0.0, 0.0], 0.2)
    assert dict(mon.status(0.3).values)["kernel_backend"] == "numpy"
    assert r2.spectral_radius == pytest.approx(r.spectral_radius, rel=TOL, abs=0)


@needs_c
def test_direct_dgeev_gives_the_gufuncs_eigenvalues_bit_for_bit(monkeypatch):
    """The compiled step calls numpy's dgeev itself (as the gufunc does); the same M gives the same eigenvalues."""
    from salsa_ros.runtime.stability import lapack
    if lapack.address("dgeev") is None:
        pytest.skip("numpy's LAPACK symbols are not found here")
    for h, m in ((3, 1), (6, 2), (16, 3)):
        k = _random_kernel(5, m, h, seed=h)
        obs, prev = _pairs(k, np.random.default_rng(h), 10)
        assert k.compiled_eig == "dgeev"
        direct = [k.evaluate(obs[i:i + 1], prev[i:i + 1]) for i in range(10)]
        monkeypatch.setenv("SALSA_ROS_KERNEL_EIG", "gufunc")
        k.set_backend("c")
        assert k.compiled_eig == "gufunc"
        via = [k.evaluate(obs[i:i + 1], prev[i:i + 1]) for i in range(10)]
        monkeypatch.delenv("SALSA_ROS_KERNEL_EIG")
        for a, b in zip(direct, via):
            assert np.array_equal(a.A, b.A) and np.array_equal(a.eigenvalues, b.eigenvalues), h
            assert a.spectral_radius[0] == b.spectral_radius[0] and a.action_spectral_radius[0] == \
                b.action_spectral_radius[0]
