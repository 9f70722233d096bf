# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The Kreiss constant's LAPACK through ctypes (stability/lapack.py) against scipy's wrappers of the same routines.

The Schur form and the generalized eigenvalues agree with scipy's; Kreiss constants computed on each
route (SALSA_ROS_LAPACK=scipy in a second process) agree to 1e-12; and the numpy route loads no scipy.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ros_utils import REPO
from salsa_ros.runtime.stability import lapack as L

pytestmark = pytest.mark.skipif(L.ROUTINES is None, reason="numpy's LAPACK symbols are not found here")


def _rand(rng, shape, cplx):
    return rng.normal(size=shape) + (1j * rng.normal(size=shape) if cplx else 0.0)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 13])
@pytest.mark.parametrize("cplx", [False, True])
def test_schur_and_generalized_eigenvalues_equal_scipy(n, cplx):
    sla = pytest.importorskip("scipy.linalg")
    from scipy.linalg import lapack
    rng = np.random.default_rng(10 * n + cplx)
    a = _rand(rng, (n, n), cplx)
    T, info = L.schur_complex(a)
    assert info == 0
    np.testing.assert_allclose(T, sla.schur(a, output="complex")[0], rtol=0, atol=1e-13)
    same = [np.sort_complex(np.round(v, 9)) for v in (np.diag(T), np.linalg.eigvals(a))]  # rounded: pairs sort alike
    assert np.allclose(np.tril(T, -1), 0) and np.allclose(*same)
    A, B = (np.asfortranarray(_rand(rng, (2 * n, 2 * n), cplx)) for _ in range(2))
    lw = 128 * n
    if cplx:
        al, be, info = L.zggev(A.copy(order="F"), B.copy(order="F"), lw)
        al2, be2, *_, info2 = lapack.zggev(A, B, compute_vl=0, compute_vr=0, lwork=lw)
    else:
        ar, ai, be, info = L.dggev(A.copy(order="F"), B.copy(order="F"), lw)
        ar2, ai2, be2, *_, info2 = lapack.dggev(A, B, compute_vl=0, compute_vr=0, lwork=lw)
        al, al2 = ar + 1j * ai, ar2 + 1j * ai2
    assert info == info2 == 0
    np.testing.assert_allclose(al, al2, rtol=0, atol=1e-13)
    np.testing.assert_allclose(be, be2, rtol=0, atol=1e-13)


KREISS = ("import json, sys, numpy as np\nfrom salsa_ros.runtime.stability import kreiss\n"
          "rng = np.random.default_rng(2)\nout = []\n"
          "for n in (2, 3, 4, 6):\n    for k in range(3):\n"
          "        M = rng.normal(size=(n, n)) + (1j * rng.normal(size=(n, n)) if k == 2 else 0)\n"
          "        M *= (0.5 + 0.45 * k) / np.abs(np.linalg.eigvals(M)).max()\n"
          "        out.append(float(kreiss.kreiss_constant(M)))\n"
          "out.append(float(kreiss.kreiss_constant(np.array([[0.9, 5.0], [0.0, 0.9]]))))\n"
          "print(json.dumps({'lapack': kreiss.LAPACK, 'k': out, "
          "'scipy': sorted({m.split('.')[0] for m in sys.modules} & {'scipy'})}))\n")


def _kreiss_run(route: str) -> dict:
    env = dict(os.environ, SALSA_ROS_LAPACK=route)
    r = subprocess.run([sys.executable, "-c", KREISS], capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_kreiss_constants_equal_on_both_routes_and_numpy_loads_no_scipy():
    ours, ref = _kreiss_run("numpy"), _kreiss_run("scipy")
    assert ours["lapack"] == "numpy" and ref["lapack"] == "scipy"
    assert ours["scipy"] == [] and ref["scipy"] == ["scipy"]
    np.testing.assert_allclose(ours["k"], ref["k"], rtol=1e-12, atol=0)
    assert ours["k"][-1] > 5.0  # the non-normal Jordan-like block: a large constant, not a trivial 1
