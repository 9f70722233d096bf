# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Benchmark kreiss_constant on random non-normal matrices with rho < 1.

Usage: OMP_NUM_THREADS=1 python bench/bench_kreiss.py [--reps 30] [--json out.json]
       [--module path/to/other/kreiss.py]   (e.g. a baseline from
       `git show HEAD~:salsa_ros/runtime/stability/kreiss.py > /tmp/k0.py`)
Baselines measured in the same run: one complex n x n SVD, one 2n x 2n
generalized eigensolve (the level-set certificate), and a naive dense-grid
estimate (64 radii x 128 angles of batched SVDs, not certified).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pathlib
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

_P = pathlib.Path(__file__).resolve().parents[1] / "salsa_ros" / "stability" / "kreiss.py"


def _load(path):
    spec = importlib.util.spec_from_file_location("_kreiss", path)  # no torch import needed
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_m = _load(_P)


def _matrix(rng, n):
    # Gaussian plus a strictly upper triangular push, scaled to rho = 0.9
    A = rng.standard_normal((n, n)) + 2.0 * np.triu(rng.standard_normal((n, n)), 1)
    return A * (0.9 / np.max(np.abs(np.linalg.eigvals(A))))


def _time(f, reps):
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return np.array(ts) * 1e3


def _grid(M, nr=64, nt=128):
    n = M.shape[0]
    r = 1.0 + np.logspace(-3, 2, nr)
    z = (r[:, None] * np.exp(1j * np.linspace(0, 2 * np.pi, nt, endpoint=False))).ravel()
    s = np.linalg.svd(z[:, None, None] * np.eye(n) - M, compute_uv=False)[:, -1]
    return float(np.max((np.abs(z) - 1) / s))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 8, 16])
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--module", type=str, default=None,
                    help="benchmark this kreiss.py file instead of the package's")
    a = ap.parse_args()
    global _m
    if a.module:
        _m = _load(a.module)
        print(f"module: {a.module}")
    rng = np.random.default_rng(0)
    rows = []
    hdr = (f"{'n':>3} {'median ms':>10} {'p90 ms':>8} {'evals med':>9} {'eigs med':>8} "
           f"{'svd us':>7} {'qz us':>7} {'grid ms':>8} {'K med':>8} {'grid/K-1':>9}")
    print(hdr)
    for n in a.sizes:
        mats = [_matrix(rng, n) for _ in range(a.reps)]
        ts, ev, eg, ks, gr = [], [], [], [], []
        for M in mats:
            t0 = time.perf_counter()
            r = _m.kreiss_constant_details(M)
            ts.append((time.perf_counter() - t0) * 1e3)
            ev.append(r.n_evals)
            eg.append(r.n_eigs)
            ks.append(r.value)
        C = mats[0].astype(complex)
        svd_us = np.median(_time(lambda: np.linalg.svd(C, compute_uv=False), 200)) * 1e3
        A2 = np.random.default_rng(1).standard_normal((2 * n, 2 * n)) + 0j
        B2 = np.random.default_rng(2).standard_normal((2 * n, 2 * n)) + 0j
        qz_us = np.median(_time(lambda: sla.eigvals(A2, B2), 50)) * 1e3
        gts = []
        for M, k in zip(mats[:10], ks[:10]):
            t0 = time.perf_counter()
            gv = _grid(M)
            gts.append((time.perf_counter() - t0) * 1e3)
            gr.append((gv - 1) / (k - 1) if k > 1 else 1.0)
        row = dict(n=n, median_ms=float(np.median(ts)), p90_ms=float(np.percentile(ts, 90)),
                   evals_median=float(np.median(ev)), eigs_median=float(np.median(eg)),
                   svd_us=float(svd_us), qz_us=float(qz_us), grid_ms=float(np.median(gts)),
                   K_median=float(np.median(ks)), grid_excess_ratio_min=float(np.min(gr)))
        rows.append(row)
        print(f"{n:>3} {row['median_ms']:>10.2f} {row['p90_ms']:>8.2f} {row['evals_median']:>9.0f} "
              f"{row['eigs_median']:>8.0f} {svd_us:>7.1f} {qz_us:>7.1f} {row['grid_ms']:>8.2f} "
              f"{row['K_median']:>8.4f} {row['grid_excess_ratio_min']:>9.4f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(rows=rows, omp_threads=os.environ.get("OMP_NUM_THREADS"),
                           module=str(a.module or _P)), f, indent=1)


if __name__ == "__main__":
    main()
