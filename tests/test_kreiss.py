# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Discrete-time Kreiss constant: known values, brute force, Kreiss matrix theorem."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.optimize import minimize

from salsa_ros.runtime.stability.kreiss import kreiss_constant, kreiss_constant_details


def brute_kreiss(M, nr=240, nt=360):
    """Independent estimate: dense (log(r-1), theta) grid + Nelder-Mead polish."""
    M = np.asarray(M, complex)
    n = M.shape[0]
    eye = np.eye(n)

    def g(x):
        r = 1.0 + math.exp(x[0])
        z = r * np.exp(1j * x[1])
        return (r - 1.0) / np.linalg.svd(z * eye - M, compute_uv=False)[-1]

    xs = np.linspace(math.log(1e-5), math.log(1e3), nr)
    th = np.linspace(-np.pi, np.pi, nt, endpoint=False)
    X, TH = np.meshgrid(xs, th, indexing="ij")
    Z = (1.0 + np.exp(X)) * np.exp(1j * TH)
    S = np.linalg.svd(Z[..., None, None] * eye - M, compute_uv=False)[..., -1]
    G = (np.abs(Z) - 1.0) / S
    best = float(G.max())
    for idx in np.argsort(G, axis=None)[-3:]:
        i, j = np.unravel_index(idx, G.shape)
        res = minimize(lambda x: -g(x), [X[i, j], TH[i, j]], method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 2000})
        best = max(best, -res.fun)
    return max(best, 1.0)  # the r -> inf limit


def _check_vs_brute(M):
    K = kreiss_constant(M)
    B = brute_kreiss(M)
    # brute force only ever under-estimates; both must agree to 1e-5
    assert K >= B * (1 - 1e-9)
    assert K == pytest.approx(B, rel=1e-5)
    return K


def test_identity_and_normal():
    assert kreiss_constant(np.eye(4)) == 1.0
    assert kreiss_constant(np.diag([0.1, -0.5, 0.9])) == pytest.approx(1.0, abs=1e-12)
    th = 0.7
    R = 0.9 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    assert kreiss_constant(R) == pytest.approx(1.0, abs=1e-12)
    Q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((5, 5)))
    assert kreiss_constant(Q @ np.diag([0.9, 0.5j, -0.3, 0.2, 0.0]) @ Q.T) == pytest.approx(1.0, abs=1e-9)


def test_marginal_rotation_is_one_and_jordan_at_one_is_inf():
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    assert kreiss_constant(R) == pytest.approx(1.0, abs=1e-9)
    assert kreiss_constant(np.array([[1.0, 1.0], [0.0, 1.0]])) == math.inf
    # semisimple unimodular eigenvalue next to a non-normal stable block: finite
    M = np.zeros((3, 3))
    M[0, 0] = 1.0
    M[1:, 1:] = [[0.5, 1.0], [0.0, 0.5]]
    assert math.isfinite(kreiss_constant(M))


def test_unstable_is_inf():
    K = kreiss_constant(np.diag([1.05, 0.2]))
    assert K == math.inf and isinstance(K, float)
    assert kreiss_constant(np.array([[0.5, 3.0], [0.0, -1.01]])) == math.inf


@pytest.mark.parametrize("lam", [0.5, 0.9, 0.7 * np.exp(1j * 2.0), -0.95])
def test_jordan_block_vs_brute(lam):
    M = np.array([[lam, 1.0], [0.0, lam]])
    K = _check_vs_brute(M)
    if abs(lam) >= 0.9:
        assert K > 2.0  # strongly non-normal near the circle


@pytest.mark.parametrize("a, b, c", [(0.9, 0.3, 5.0), (0.5, -0.5, 2.0), (0.99, 0.95, 0.5), (0.0, 0.0, 3.0)])
def test_upper_triangular_vs_brute(a, b, c):
    _check_vs_brute(np.array([[a, c], [0.0, b]]))


def test_two_competing_maxima_global():
    # block diagonal: ||R|| is the max of the two blocks' resolvents, with
    # maxima at different radii; a local search from the wrong one is wrong.
    J1 = np.array([[0.95, 0.3], [0.0, 0.95]])
    J2 = np.array([[0.2, 8.0], [0.0, 0.2]])
    M = np.zeros((4, 4))
    M[:2, :2], M[2:, 2:] = J1, J2
    K = _check_vs_brute(M)
    assert K == pytest.approx(max(kreiss_constant(J1), kreiss_constant(J2)), rel=1e-6)


def test_random_complex_vs_brute():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    A = np.triu(A) * 0.8
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    _check_vs_brute(A)


def test_details_certificate():
    M = np.array([[0.9, 5.0], [0.0, 0.3]])
    r = kreiss_constant_details(M, rtol=1e-8)
    assert r.lower <= r.upper <= r.lower * (1 + 1e-8)
    assert r.value == r.lower and r.n_evals > 0 and r.n_eigs > 0
    z = r.z_argmax
    g = (abs(z) - 1) / np.linalg.svd(z * np.eye(2) - M, compute_uv=False)[-1]
    assert g == pytest.approx(r.value, rel=1e-12)


def test_batch():
    rng = np.random.default_rng(1)
    Ms = rng.standard_normal((2, 3, 3, 3))
    Ms *= 0.8 / np.max(np.abs(np.linalg.eigvals(Ms)), axis=-1)[..., None, None]
    Ms[1, 2] *= 2.0  # rho = 1.6 -> inf inside a batch
    K = kreiss_constant(Ms)
    assert isinstance(K, np.ndarray) and K.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert K[i, j] == kreiss_constant(Ms[i, j])
    assert K[1, 2] == np.inf


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 3)), "shape"), (np.zeros(3), "shape"), (np.array([[np.nan]]), "NaN"),
    (np.zeros((0, 0)), "shape"),
])
def test_bad_inputs(bad, match):
    with pytest.raises(ValueError, match=match):
        kreiss_constant(bad)


def test_bad_rtol():
    with pytest.raises(ValueError, match="rtol"):
        kreiss_constant(np.eye(2) * 0.5, rtol=0.0)


def _sup_powers(M):
    P = np.eye(M.shape[0], dtype=M.dtype)
    best = 1.0
    for k in range(1, 5000):
        P = P @ M
        v = np.linalg.norm(P, 2)
        best = max(best, v)
        if v < 1e-3 * best and k > 5:
            break
    return best


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 6), rho=st.floats(0.2, 0.97), skew=st.floats(0.0, 3.0),
       seed=st.integers(0, 2**31 - 1), cplx=st.booleans())
def test_kreiss_matrix_theorem(n, rho, skew, seed, cplx):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + (1j * rng.standard_normal((n, n)) if cplx else 0)
    A = A + skew * np.triu(rng.standard_normal((n, n)), 1)  # push non-normality
    A *= rho / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)
    K = kreiss_constant(A)
    S = _sup_powers(A)
    assert 1.0 <= K
    assert K <= S * (1 + 1e-6)
    assert S <= math.e * n * K * (1 + 1e-9)


@pytest.mark.parametrize("n, seed, cplx", [(3, 11, False), (4, 12, True), (5, 13, False), (6, 14, False),
                                           (6, 15, True)])
def test_random_nonnormal_vs_brute_tight(n, seed, cplx):
    # real inputs take the real-QZ level-set path, complex ones the complex
    # one; both must meet the brute-force reference to 1e-6 relative
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + 2.0 * np.triu(rng.standard_normal((n, n)), 1)
    if cplx:
        A = A + 1j * rng.standard_normal((n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    K = kreiss_constant(A)
    B = brute_kreiss(A)
    assert K >= B * (1 - 1e-9)
    assert K == pytest.approx(B, rel=1e-6)


def test_real_and_complex_dtype_agree():
    rng = np.random.default_rng(21)
    A = rng.standard_normal((7, 7)) + 3.0 * np.triu(rng.standard_normal((7, 7)), 1)
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    r1 = kreiss_constant_details(A)
    r2 = kreiss_constant_details(A.astype(complex))
    assert r1.value == pytest.approx(r2.value, rel=1e-9)
    assert r1.lower <= r1.upper <= r1.lower * (1 + 1e-6)
    z = r1.z_argmax
    g = (abs(z) - 1) / np.linalg.svd(z * np.eye(7) - A, compute_uv=False)[-1]
    assert g == pytest.approx(r1.value, rel=1e-12)
