# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ρ(I+A), ρ(A), eigenvalues and the regime rule on matrices with known spectra."""
import numpy as np
import pytest

from salsa_ros.runtime.stability import IMAG_TOL, classify_regime, local_stability, spectral_radius


def rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_diagonal_reports_both_radii():
    A = np.diag([-0.5, -1.5, 0.2])  # I + A = diag(0.5, -0.5, 1.2)
    r = local_stability(A)
    assert r.spectral_radius == pytest.approx(1.2)
    assert r.spectral_radius_A == pytest.approx(1.5)
    assert r.regime == "unstable"
    np.testing.assert_allclose(np.sort(r.eigenvalues.real), [-0.5, 0.5, 1.2])
    assert r["max_imag"] == 0.0


@pytest.mark.parametrize("scale,theta,regime", [(0.9, 0.3, "oscillatory"), (1.1, 0.3, "unstable"),
                                                (0.9, 0.0, "stable"), (1.0, 0.5, "oscillatory")])
def test_scaled_rotation(scale, theta, regime):
    M = scale * rot(theta)
    r = local_stability(M - np.eye(2))
    assert r.spectral_radius == pytest.approx(scale)
    assert r.max_imag == pytest.approx(scale * np.sin(theta), abs=1e-12)
    assert r.regime == regime
    assert r.spectral_radius_A == pytest.approx(abs(scale * np.exp(1j * theta) - 1.0))


def test_jordan_block_and_non_normal():
    J = np.array([[0.7, 5.0], [0.0, 0.7]])  # ρ = 0.7 however large the coupling
    r = local_stability(J - np.eye(2))
    assert r.spectral_radius == pytest.approx(0.7)
    assert r.regime == "stable"
    N = np.array([[0.2, 3.0], [-0.01, 0.5]])
    lam = np.linalg.eigvals(N)
    assert local_stability(N - np.eye(2)).spectral_radius == pytest.approx(np.abs(lam).max())


def test_batched_over_leading_dims(rng):
    A = rng.normal(scale=0.5, size=(4, 5, 3, 3))
    r = local_stability(A)
    assert r.spectral_radius.shape == (4, 5) and r.eigenvalues.shape == (4, 5, 3)
    assert r.regime.shape == (4, 5)
    for i, j in [(0, 0), (3, 4), (2, 1)]:
        one = local_stability(A[i, j])
        assert one.spectral_radius == pytest.approx(r.spectral_radius[i, j])
        assert one.regime == r.regime[i, j]
    np.testing.assert_allclose(r.spectral_radius, spectral_radius(A + np.eye(3)))
    # Eigenvalues sorted by descending modulus; the first has modulus ρ.
    np.testing.assert_allclose(np.abs(r.eigenvalues[..., 0]), r.spectral_radius)


def test_regime_tolerance():
    assert classify_regime(0.9, 0.5 * IMAG_TOL) == "stable"
    assert classify_regime(0.9, 2 * IMAG_TOL) == "oscillatory"
    assert classify_regime(1.0, 0.0) == "stable"  # the paper's rule is rho <= 1
    assert classify_regime(1.0 + 1e-12, 0.0) == "unstable"
    out = classify_regime(np.array([0.5, 1.5]), np.array([0.1, 0.0]))
    assert list(out) == ["oscillatory", "unstable"]


def test_size_one_and_errors():
    r = local_stability(np.array([[-0.25]]))
    assert r.spectral_radius == pytest.approx(0.75) and r.regime == "stable"
    with pytest.raises(ValueError, match=r"\(\.\.\., n, n\)"):
        local_stability(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        local_stability(np.array([[np.nan]]))


def test_batched_radii_and_imaginary_parts_per_matrix(rng):
    """rho(A), max |Im| and the regime per matrix of a batch (not over the whole batch)."""
    A = rng.normal(scale=0.6, size=(3, 4, 3, 3))
    r = local_stability(A)
    for i in range(3):
        for j in range(4):
            lam = np.linalg.eigvals(A[i, j])
            assert r.spectral_radius_A[i, j] == pytest.approx(np.abs(lam).max(), abs=1e-12)
            assert r.max_imag[i, j] == pytest.approx(np.abs(lam.imag).max(), abs=1e-12)
            assert r.spectral_radius[i, j] == pytest.approx(np.abs(lam + 1.0).max(), abs=1e-12)
    assert len(set(np.round(r.spectral_radius_A.ravel(), 9))) == 12  # the case has distinct values


def test_regime_boundaries_and_tolerances():
    assert classify_regime(0.5, IMAG_TOL) == "stable"  # |Im| equal to the tolerance: not oscillatory
    assert isinstance(classify_regime(0.5, 0.0), str)
    # rho_tol: inside the tolerance band above 1 is not unstable
    assert classify_regime(1.0 + 0.5e-3, 0.0, rho_tol=1e-3) == "stable"
    assert classify_regime(1.0 + 2e-3, 0.0, rho_tol=1e-3) == "unstable"
    # the Im tolerance scales with rho above 1: 1.2 tol is below tol * 1.4
    assert classify_regime(1.4, 1.2e-3, imag_tol=1e-3, rho_tol=0.5) == "stable"
    assert classify_regime(1.4, 1.5e-3, imag_tol=1e-3, rho_tol=0.5) == "oscillatory"
    # local_stability passes its imag_tol through: a rotation by 0.01 rad is oscillatory at 1e-6, not at 0.1
    c, s = 0.9 * np.cos(0.01), 0.9 * np.sin(0.01)
    A = np.array([[c, -s], [s, c]]) - np.eye(2)
    assert local_stability(A).regime == "oscillatory"
    assert local_stability(A, imag_tol=0.1).regime == "stable"


def test_zero_size_matrices_have_zero_radii():
    r = local_stability(np.zeros((2, 0, 0)))
    assert r.spectral_radius.shape == (2,) and (r.spectral_radius == 0).all() and (r.spectral_radius_A == 0).all()
    assert (r.max_imag == 0).all() and r.eigenvalues.shape == (2, 0) and list(r.regime) == ["stable", "stable"]


def test_complex_and_non_numeric_input():
    """A complex A keeps its imaginary parts (eig(I + A) of a triangular A is 1 + its diagonal); text is refused."""
    A = np.array([[0.5j, 0.3], [0.0, -0.2]])
    r = local_stability(A)
    np.testing.assert_allclose(r.eigenvalues, [1.0 + 0.5j, 0.8], rtol=0, atol=1e-15)
    assert r.spectral_radius == pytest.approx(np.sqrt(1.25), abs=1e-15) and r.spectral_radius_A == pytest.approx(0.5)
    assert r.max_imag == pytest.approx(0.5, abs=1e-15) and r.regime == "unstable"
    with pytest.raises(ValueError, match="must be numeric"):
        local_stability(np.array([["0.5", "0"], ["0", "0.5"]]))
    with pytest.raises(ValueError, match=r"^M must have shape"):  # the error names spectral_radius's argument
        spectral_radius(np.zeros((2, 3)))


def test_zero_size_matrices_keep_every_leading_dimension():
    r = local_stability(np.zeros((2, 3, 0, 0)))
    for name in ("spectral_radius", "spectral_radius_A", "max_imag", "regime"):
        assert r[name].shape == (2, 3), name
    assert (r.spectral_radius == 0).all() and (r.regime == "stable").all() and r.eigenvalues.shape == (2, 3, 0)
    one = local_stability(np.zeros((0, 0)))  # a single empty matrix: scalars and a str, like any single matrix
    assert one.spectral_radius.shape == () and one.spectral_radius_A.shape == () and one.max_imag.shape == ()
    assert one.regime == "stable" and isinstance(one.regime, str)


def test_float32_radius_is_compared_in_float64():
    """rho from a float32 source (a ROS message field) one float32 step above 1: it exceeds 1 + 1e-7.

    float32(1 + 1e-7) is that same float32 number, so a comparison made in float32 would call it stable.
    """
    rho32 = np.nextafter(np.float32(1.0), np.float32(2.0))  # 1 + 2**-23
    assert float(rho32) > 1.0 + 1e-7 and np.float32(1.0 + 1e-7) == rho32  # the premise of the case
    assert classify_regime(rho32, 0.0, rho_tol=1e-7) == "unstable"
    assert classify_regime(np.array([rho32, 1.0], np.float32), np.zeros(2, np.float32), rho_tol=1e-7).tolist() == \
        ["unstable", "stable"]


def test_result_reads_as_a_mapping_with_every_field():
    """``dict(result)`` (keys() + [key], the "attributes or keys" promise) holds each field under its own name."""
    import dataclasses
    from salsa_ros.runtime.stability.local import LocalStability
    A = np.array([[[0.1, -0.5], [0.5, 0.1]], [[-0.2, 0.0], [0.0, -0.3]]])
    res = local_stability(A)
    d = dict(res)
    assert list(d) == [f.name for f in dataclasses.fields(LocalStability)]
    for name, value in d.items():
        assert value is getattr(res, name), name
    np.testing.assert_allclose(d["spectral_radius"], [abs(1.1 + 0.5j), 0.8], atol=1e-12)
    np.testing.assert_allclose(d["spectral_radius_A"], [abs(0.1 + 0.5j), 0.3], atol=1e-12)
