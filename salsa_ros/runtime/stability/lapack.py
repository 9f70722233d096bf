# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The LAPACK drivers of the Kreiss constant that numpy does not wrap, from the LAPACK numpy itself links.

``kreiss.py`` needs a complex Schur form (zgees), generalized eigenvalues (dggev / zggev) and an SVD
(zgesdd, which ``np.linalg.svd`` wraps). scipy.linalg wraps the first three too, but importing it costs
the monitor process about 18 MB RSS (scipy's array-API layer brings numpy.testing, f2py and unittest
with it) and a third of a second; a Kreiss constant computed in the monitor's thread then put its RSS
over 100 MB. Here the routines are called through ctypes in the library numpy's own linalg module has
loaded (found in /proc/self/maps; the symbol names of numpy's wheels, ``scipy_zgees_64_``, and of a
plain LAPACK, ``zgees_``), with the arguments scipy's wrappers pass, so the values agree with scipy's
to rounding (two builds of OpenBLAS may differ in the last bits; tests/test_kreiss_lapack.py).

``ROUTINES`` is None where the library or a symbol is not found (Windows, macOS, a static numpy), or
with SALSA_ROS_LAPACK=scipy in the environment: kreiss.py then imports scipy.linalg as before.
"""
from __future__ import annotations

import ctypes
import os

import numpy as np

_NAMES = ("zgees", "dggev", "zggev", "dgeev")  # dgeev: for the compiled kernel step (kernel.py), as np's eigvals


def _candidates():
    """Shared libraries mapped into this process after numpy.linalg is imported, LAPACK-looking first."""
    import numpy.linalg  # noqa: F401 - loads the LAPACK numpy uses
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if ".so" in line and "/" in line}
    except OSError:
        return []
    keys = ("openblas", "lapack", "mkl", "flexiblas", "blis")
    return sorted((p for p in paths if any(k in os.path.basename(p).lower() for k in keys) and os.path.exists(p)),
                  key=lambda p: ("numpy" not in p, p))


def _find():
    """(functions by name, the Fortran integer ctype) from the first library that has all of them, or None."""
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix, suffix, integer in (("scipy_", "_64_", ctypes.c_int64), ("", "_64_", ctypes.c_int64),
                                        ("scipy_", "_", ctypes.c_int32), ("", "_", ctypes.c_int32)):
            try:
                fns = {n: getattr(lib, f"{prefix}{n}{suffix}") for n in _NAMES}
            except AttributeError:
                continue
            for fn in fns.values():
                fn.restype = None
            return fns, integer
    return None


try:  # SALSA_ROS_LAPACK=scipy: scipy's wrappers (the comparison in the tests, or a LAPACK that misbehaves)
    ROUTINES = None if os.environ.get("SALSA_ROS_LAPACK", "").strip().lower() == "scipy" else _find()
except Exception:  # noqa: BLE001 - any surprise here only means: use scipy
    ROUTINES = None


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.c_void_p)


class _Call:
    """One routine's arguments: Fortran integers by reference, characters with their hidden lengths last."""

    def __init__(self):
        fns, self.int = ROUTINES
        self.fns = fns
        self._keep = []

    def i(self, v: int):
        x = self.int(int(v))
        self._keep.append(x)
        return ctypes.byref(x)

    def c(self, ch: str):
        x = ctypes.c_char_p(ch.encode())
        self._keep.append(x)
        return x

    def run(self, name: str, *args, n_chars: int) -> int:
        info = self.int(0)
        self.fns[name](*args, ctypes.byref(info), *([ctypes.c_size_t(1)] * n_chars))
        return int(info.value)


def schur_complex(a: np.ndarray) -> tuple[np.ndarray, int]:
    """T of the complex Schur form a = Z T Z^H (zgees, jobvs 'V', no sorting, the optimal workspace), and info.

    What ``scipy.linalg.schur(a, output="complex")`` returns as T.
    """
    n = a.shape[0]
    T = np.array(a, dtype=np.complex128, order="F", copy=True)
    w = np.empty(n, np.complex128)
    vs = np.empty((n, n), np.complex128, order="F")
    rwork = np.empty(max(n, 1))
    bwork = np.empty(max(n, 1), np.int64)  # not referenced without sorting
    call = _Call()
    sdim = call.int(0)

    def gees(work, lwork):
        return call.run("zgees", call.c("V"), call.c("N"), None, call.i(n), _ptr(T), call.i(max(n, 1)),
                        ctypes.byref(sdim), _ptr(w), _ptr(vs), call.i(max(n, 1)), _ptr(work), call.i(lwork),
                        _ptr(rwork), _ptr(bwork), n_chars=2)

    query = np.empty(1, np.complex128)
    info = gees(query, -1)
    if info != 0:
        return T, info
    lwork = max(int(query[0].real), 1)
    return T, gees(np.empty(lwork, np.complex128), lwork)


def dggev(A: np.ndarray, B: np.ndarray, lwork: int):
    """Generalized eigenvalues of the real pencil (A, B) (no vectors): alphar, alphai, beta, info.

    A and B must be float64, Fortran order; both are overwritten (as with scipy's overwrite_a/b=1).
    """
    n = A.shape[0]
    ar, ai, be = np.empty(n), np.empty(n), np.empty(n)
    dummy = np.empty(1)
    call = _Call()
    info = call.run("dggev", call.c("N"), call.c("N"), call.i(n), _ptr(A), call.i(n), _ptr(B), call.i(n), _ptr(ar),
                    _ptr(ai), _ptr(be), _ptr(dummy), call.i(1), _ptr(dummy), call.i(1), _ptr(np.empty(lwork)),
                    call.i(lwork), n_chars=2)
    return ar, ai, be, info


def zggev(A: np.ndarray, B: np.ndarray, lwork: int):
    """Generalized eigenvalues of the complex pencil (A, B) (no vectors): alpha, beta, info.

    A and B must be complex128, Fortran order; both are overwritten.
    """
    n = A.shape[0]
    al, be = np.empty(n, np.complex128), np.empty(n, np.complex128)
    dummy = np.empty(1, np.complex128)
    call = _Call()
    info = call.run("zggev", call.c("N"), call.c("N"), call.i(n), _ptr(A), call.i(n), _ptr(B), call.i(n), _ptr(al),
                    _ptr(be), _ptr(dummy), call.i(1), _ptr(dummy), call.i(1), _ptr(np.empty(lwork, np.complex128)),
                    call.i(lwork), _ptr(np.empty(8 * n)), n_chars=2)
    return al, be, info


def address(name: str):
    """Return (function address, bytes of a Fortran integer) of one routine for C callers, or None."""
    if ROUTINES is None:
        return None
    fns, integer = ROUTINES
    return ctypes.cast(fns[name], ctypes.c_void_p).value, ctypes.sizeof(integer)
