# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Floquet multipliers/exponents and peak-to-peak period detection."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from salsa_ros.runtime.stability.floquet import detect_period, floquet, floquet_details


def _sorted(z):
    z = np.asarray(z)
    return z[np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))]


def test_matches_direct_product_and_order():
    rng = np.random.default_rng(0)
    A = 0.3 * rng.standard_normal((5, 3, 3))
    Phi = np.eye(3)
    for t in range(5):
        Phi = (np.eye(3) + A[t]) @ Phi
    mult, exps = floquet(A, dt=0.1)
    np.testing.assert_allclose(_sorted(mult), _sorted(np.linalg.eigvals(Phi)), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.exp(exps * 5 * 0.1), mult, rtol=1e-10)


def test_time_order_convention_non_commuting():
    # M0 M1 and M1 M0 have the same spectrum, so use three factors where the
    # cyclic orders differ: Phi = M2 M1 M0 vs the reversed M0 M1 M2.
    M = [np.array([[1.0, 2.0], [0.0, 1.0]]), np.array([[1.0, 0.0], [3.0, 1.0]]),
         np.array([[2.0, 0.0], [0.0, 0.5]])]
    A = np.stack([m - np.eye(2) for m in M])
    fwd = np.linalg.eigvals(M[2] @ M[1] @ M[0])
    rev = np.linalg.eigvals(M[0] @ M[1] @ M[2])
    assert not np.allclose(_sorted(fwd), _sorted(rev))
    mult, _ = floquet(A)
    np.testing.assert_allclose(_sorted(mult), _sorted(fwd), rtol=1e-12)


@pytest.mark.parametrize("a", [0.05, -0.05])
def test_long_period_stays_finite_and_exact(a):
    T, dt = 1000, 0.02
    A = np.tile(np.diag([a, a - 0.1, -0.3]), (T, 1, 1))
    r = floquet_details(A, dt)
    assert np.all(np.isfinite(r.exponents)) and np.all(np.isfinite(r.log_abs_multipliers))
    np.testing.assert_allclose(r.exponents.real[0], np.log1p(a) / dt, rtol=1e-12)
    np.testing.assert_allclose(r.log_abs_multipliers[0], T * np.log1p(a), rtol=1e-12)
    assert np.all(np.isfinite(r.multipliers))
    assert r.period == pytest.approx(T * dt)


def test_exponents_exact_beyond_float_range():
    T = 1000
    A = np.tile(np.array([[2.0]]), (T, 1, 1))  # 3^1000 overflows a float
    r = floquet_details(A, 1.0)
    assert np.isinf(r.multipliers[0].real)
    np.testing.assert_allclose(r.exponents[0].real, np.log(3.0), rtol=1e-12)
    A = np.tile(np.array([[-0.9]]), (T, 1, 1))  # 0.1^1000 underflows
    r = floquet_details(A, 1.0)
    np.testing.assert_allclose(r.exponents[0].real, np.log(0.1), rtol=1e-12)


def test_rotation_exponent_imag_part():
    th = 0.1
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) * 0.99
    A = np.tile(R - np.eye(2), (3, 1, 1))
    _, mu = floquet(A, dt=1.0)
    np.testing.assert_allclose(np.sort(mu.imag), [-th, th], atol=1e-12)
    np.testing.assert_allclose(mu.real, np.log(0.99), rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(0.01, 10.0), st.integers(1, 30))
def test_dt_scaling(a, dt, T):
    A = np.tile(np.array([[a, 0.1], [0.0, a / 3]]), (T, 1, 1))
    _, mu1 = floquet(A, 1.0)
    _, mu = floquet(A, dt)
    np.testing.assert_allclose(mu * dt, mu1, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mu1.real.max(), np.log1p(max(a, a / 3)), rtol=1e-9, atol=1e-12)


def test_singular_factor():
    A = np.stack([np.zeros((2, 2)), -np.eye(2)])
    r = floquet_details(A)
    assert np.all(r.multipliers == 0) and np.all(np.isneginf(r.log_abs_multipliers))


@pytest.mark.parametrize("bad, match", [
    (np.zeros((3, 2)), "shape"), (np.zeros((3, 2, 3)), "shape"), (np.zeros((0, 2, 2)), "shape"),
    (np.full((2, 2, 2), np.nan), "NaN"),
])
def test_bad_inputs(bad, match):
    with pytest.raises(ValueError, match=match):
        floquet(bad)


def test_bad_dt():
    with pytest.raises(ValueError, match="dt"):
        floquet(np.zeros((2, 2, 2)), dt=0.0)


def test_period_sine():
    t = np.arange(1000)
    x = np.sin(2 * np.pi * t / 37.0)
    r = detect_period(x, dt=0.5)
    assert r is not None and r.t1 < r.t2 == r.peaks[-1]
    assert abs((r.t2 - r.t1) - 37) <= 1
    assert r.period == pytest.approx((r.t2 - r.t1) * 0.5)
    # the mean period over all peaks is the true one to subsample accuracy
    assert np.mean(np.diff(r.peaks)) == pytest.approx(37.0, abs=0.05)


def test_period_noisy_sine():
    rng = np.random.default_rng(3)
    t = np.arange(2000)
    x = np.sin(2 * np.pi * t / 50.0) + 0.1 * rng.standard_normal(t.size)
    r = detect_period(x, min_distance=10)
    # crest jitter under noise is a few samples; a noise peak would be < 10
    assert r is not None and abs(r.period - 50) <= 8
    assert np.all(np.abs(np.diff(r.peaks) - 50) <= 10)
    assert np.mean(np.diff(r.peaks)) == pytest.approx(50.0, abs=0.5)
    # without a prominence threshold the noise produces spurious peaks
    raw = detect_period(x, prominence=0.0)
    assert np.min(np.diff(raw.peaks)) < 10


def test_period_too_few_peaks():
    assert detect_period(np.sin(np.linspace(0, 3, 100))) is None  # one hump
    assert detect_period(np.ones(50)) is None
    with pytest.raises(ValueError, match="signal"):
        detect_period(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        detect_period(np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="min_distance"):
        detect_period(np.zeros(10), min_distance=0)


# --- long periods: every mode against a high-precision product ---------------------------------------------------
def _graded_factors(T, scales, seed):
    """I + A_t = U_t diag(scales) V_t^T with random orthogonal U_t, V_t: non-commuting, strongly graded."""
    rng = np.random.default_rng(seed)
    h = len(scales)
    out = []
    for _ in range(T):
        U, _ = np.linalg.qr(rng.normal(size=(h, h)))
        V, _ = np.linalg.qr(rng.normal(size=(h, h)))
        out.append(U @ np.diag(scales) @ V.T)
    return np.array(out)


def _mp_log_moduli(M, dps):
    import mpmath as mp
    mp.mp.dps = dps
    h = M.shape[1]
    P = mp.eye(h)
    for Mt in M:  # Phi = M_{T-1} ... M_0, each float64 factor exactly
        P = mp.matrix([[mp.mpf(float(x)) for x in row] for row in Mt]) * P
    ev = mp.eig(P, left=False, right=False)
    return sorted((float(mp.log(abs(e))) for e in ev), reverse=True)


def _mp_phases(M, dps):
    import mpmath as mp
    mp.mp.dps = dps
    P = mp.eye(M.shape[1])
    for Mt in M:
        P = mp.matrix([[mp.mpf(float(x)) for x in row] for row in Mt]) * P
    ev = sorted(mp.eig(P, left=False, right=False), key=lambda e: -float(mp.log(abs(e))))
    return [float(mp.arg(e)) for e in ev]


@pytest.mark.parametrize("T,scales,seed,dps", [
    (40, (1.2, 0.05, 1e-4), 0, 400),      # ln-moduli spread ~ 380
    (300, (1.1, 0.2, 1e-3), 1, 1200),     # spread ~ 2100 (the case that came back as +232 before)
    (25, (1.05, 1.0, 0.9, 1e-6), 2, 300),
])
def test_every_floquet_modulus_matches_a_high_precision_product(T, scales, seed, dps):
    M = _graded_factors(T, scales, seed)
    ref = _mp_log_moduli(M, dps)
    r = floquet_details(M - np.eye(M.shape[1]))
    assert r.log_abs_resolved.all()
    np.testing.assert_allclose(r.log_abs_multipliers, ref, rtol=1e-8, atol=1e-6)
    assert r.exponents[-1].real == pytest.approx(ref[-1] / T, rel=1e-8)
    # phases: where flagged resolved, equal to the high-precision product's (real modes here: 0 or pi)
    ref_phase = _mp_phases(M, dps)
    for i in np.flatnonzero(r.phase_resolved):  # |arg|: the two members of a conjugate pair may come either way
        assert abs(np.angle(r.multipliers[i])) == pytest.approx(abs(ref_phase[i]), abs=1e-6), i
    assert np.isnan(r.exponents.imag[~r.phase_resolved]).all()


def test_resolvable_modes_keep_their_phase():
    """A rotation times a contraction: both modes resolved directly, phases kept."""
    th = 0.3
    R = 0.97 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    r = floquet_details(np.repeat((R - np.eye(2))[None], 10, axis=0))
    assert r.phase_resolved.all() and r.log_abs_resolved.all()
    np.testing.assert_allclose(sorted(np.abs(np.angle(r.multipliers))), [10 * th - 0, 10 * th], atol=1e-9)
    np.testing.assert_allclose(r.log_abs_multipliers, 10 * np.log(0.97), atol=1e-12)
