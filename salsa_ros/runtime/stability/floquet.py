# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Floquet analysis of a periodic latent propagator and period detection.

Over one period of T steps the latent state is propagated by the monodromy
matrix Phi = M_{T-1} ... M_1 M_0 with M_t = I + A_t. Its eigenvalues are the
Floquet multipliers; mu = ln(lambda) / (T dt) are the Floquet exponents.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np

from salsa_ros.runtime.stability.local import as_square_batch

__all__ = ["FloquetResult", "PeriodResult", "floquet", "floquet_details", "detect_period"]


class FloquetResult(NamedTuple):
    """Monodromy spectrum, exact in log scale.

    multipliers : (h,) complex       eig(Phi); may be inf/0 only where
                                      |lambda| is not representable as float
    exponents : (h,) complex         ln(lambda) / (T dt), principal branch
    log_abs_multipliers : (h,) float ln|lambda| (finite even when |lambda|
                                      over/underflows)
    period : float                   T * dt
    log_abs_resolved, phase_resolved : (h,) bool, see below
    """

    multipliers: np.ndarray
    exponents: np.ndarray
    log_abs_multipliers: np.ndarray
    period: float
    log_abs_resolved: Optional[np.ndarray] = None
    """(h,) bool: ln|lambda_i| is accurate (from eig of the product, or a converged QR iteration)."""
    phase_resolved: Optional[np.ndarray] = None
    """(h,) bool: arg(lambda_i) is accurate too (only where eig of the rescaled product resolves the mode);
    where False the multiplier's phase and the exponent's imaginary part are NaN."""


class PeriodResult(NamedTuple):
    """Last full peak-to-peak period of a signal.

    t1, t2 : int          sample indices of the last two peaks (t1 < t2)
    period : float        (t2 - t1) * dt
    peaks : ndarray[int]  all detected peak indices
    """

    t1: int
    t2: int
    period: float
    peaks: np.ndarray


def _validate_seq(A_seq, dt):
    a = np.asarray(A_seq)
    if a.ndim != 3 or a.shape[1] != a.shape[2] or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"A_seq must have shape (T, h, h) with T, h >= 1, got {a.shape}")
    a = as_square_batch(a, "A_seq")  # numeric and finite, float64 or complex
    if not (np.isscalar(dt) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite scalar, got {dt!r}")
    return a


SUBDOMINANT_RATIO = 1e-8
"""Modes with |lambda_i / lambda_max| below this are not taken from eig of the rescaled product (its
absolute error is ~1e-16 |lambda_max|, so their relative error would exceed ~1e-8)."""


def _qr_log_moduli(M: np.ndarray, max_periods: int = 200, tol: float = 1e-10):
    """ln|lambda_i(Phi)| for every mode by QR accumulation over repeated periods.

    Returns (ln-moduli desc, converged, phase): phase is 0 or pi for a real mode whose Schur vector has
    settled (real factors: the sign of the mode is the product of the signs along the period), NaN
    otherwise (a complex pair's vectors keep rotating).
    """
    T, h = M.shape[0], M.shape[1]
    Q = np.eye(h, dtype=M.dtype)
    per = []
    est = prev = None
    conv = np.zeros(h, bool)
    phase = np.full(h, np.nan)
    for k in range(max_periods):
        logs = np.zeros(h)
        Q0 = Q
        sign = np.ones(h)
        for t in range(T):
            Q, R = np.linalg.qr(M[t] @ Q)
            d = np.diagonal(R)
            sign = sign * np.sign(d.real) if not np.iscomplexobj(d) else sign
            with np.errstate(divide="ignore"):
                logs += np.log(np.abs(d))
        per.append(logs)
        if k >= 3:
            # Cesaro mean over the second half: converges for real modes and complex pairs alike
            est = np.mean(per[len(per) // 2:], axis=0)
            if prev is not None:
                with np.errstate(invalid="ignore"):
                    conv = ((np.abs(est - prev) <= tol * np.maximum(1.0, np.abs(est)))
                            | (np.isneginf(est) & np.isneginf(prev)))
                if conv.all() and k >= 8:
                    break
            prev = est
    if est is None:
        est = np.mean(per, axis=0)
    if not np.iscomplexobj(M):
        align = np.einsum("ij,ij->j", Q0, Q)  # column i before and after the last period
        settled = np.abs(np.abs(align) - 1.0) < 1e-6
        phase = np.where(settled, np.where(sign * np.sign(align) > 0, 0.0, np.pi), np.nan)
    order = np.argsort(-est, kind="stable")
    return est[order], conv[order], phase[order]


def floquet_details(A_seq, dt: float = 1.0, max_periods: int = 200) -> FloquetResult:
    """Floquet multipliers/exponents of Phi = (I + A_{T-1}) ... (I + A_0).

    Parameters
    ----------
    A_seq : array_like, shape (T, h, h)
        The per-step A_t (not I + A_t), in time order.
    dt : float
        Time step; the period is T * dt.
    max_periods : int
        Most periods of the QR accumulation for subdominant modes (see Notes); a mode whose
        estimate has not settled by then is flagged.

    Returns
    -------
    FloquetResult
        multipliers, exponents, log_abs_multipliers, period.

    Notes
    -----
    The product is accumulated left-multiplying in time order and divided by
    its max-abs entry after every step, keeping the log of the scale: the
    normalised product P and log-scale c satisfy Phi = e^c P exactly (up to
    rounding), so products of 1000 steps at rho = 1.05 (1.05^1000 ~ 1e21) or
    0.95 never over/underflow, and ln|lambda| = c + ln|eig(P)| is exact even
    when lambda itself is not representable.

    Subdominant modes. eig(P) has absolute accuracy ~ eps ||P||, so a mode
    far below the dominant one (|lambda_i / lambda_max| < SUBDOMINANT_RATIO)
    comes out of it as rounding noise (a mode with ln|lambda| = -2107 read as
    +232). Those moduli come from a QR accumulation instead: Q_{t+1} R_t =
    M_t Q_t over repeated periods is orthogonal iteration on Phi, and the mean
    of sum_t ln|diag R_t| per period converges to ln|lambda_i| for every mode
    (a complex pair shares one modulus), without ever forming the product. A
    mode whose QR estimate has not settled after ``max_periods`` periods is
    flagged (``log_abs_resolved`` False). A subdominant real mode of real
    factors gets its sign (phase 0 or pi) from the settled QR vectors; a
    subdominant complex pair's phase is resolved by neither method and is NaN
    (``phase_resolved`` False).
    A singular factor I + A_t makes Phi = 0: multipliers 0, ln|lambda| = -inf.

    """
    a = _validate_seq(A_seq, dt)
    T, h = a.shape[0], a.shape[1]
    eye = np.eye(h, dtype=a.dtype)
    P = np.eye(h, dtype=a.dtype)
    log_scale = 0.0
    for t in range(T):
        P = (eye + a[t]) @ P  # Phi = M_{T-1} ... M_0: later steps on the left
        s = float(np.max(np.abs(P)))
        if s == 0.0:
            break
        P = P / s
        log_scale += math.log(s)
    nu = np.linalg.eigvals(P).astype(np.complex128)
    with np.errstate(divide="ignore"):
        log_abs = np.log(np.abs(nu)) + log_scale
    ang = np.angle(nu)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        mult = np.exp(log_abs) * np.exp(1j * ang)
    mult = np.where(np.abs(nu) == 0, 0.0 + 0.0j, mult)
    period = float(T * dt)
    exps = np.empty(nu.shape, np.complex128)  # built by parts: -inf + 0j stays clean
    exps.real = log_abs / period
    exps.imag = ang / period
    order = np.argsort(-log_abs, kind="stable")  # dominant first
    mult, exps, log_abs = mult[order], exps[order], log_abs[order]
    h_res = np.ones(h, bool)
    p_res = np.ones(h, bool)
    top = log_abs[0]
    if np.isfinite(top):
        sub = ~(log_abs - top > math.log(SUBDOMINANT_RATIO))
        if sub.any():
            qr_log, qr_conv, qr_phase = _qr_log_moduli(eye + a, max_periods=max_periods)
            log_abs = np.where(sub, qr_log, log_abs)
            h_res = np.where(sub, qr_conv, True)
            p_res = ~sub | ~np.isnan(qr_phase)
            ph = np.where(sub, qr_phase, np.angle(mult))
            with np.errstate(over="ignore", under="ignore", invalid="ignore"):
                mult = np.where(sub, np.exp(log_abs) * np.exp(1j * ph), mult)
            exps = exps.copy()
            exps.real = np.where(sub, log_abs / period, exps.real)
            exps.imag = np.where(sub, ph / period, exps.imag)
    return FloquetResult(mult, exps, log_abs, period, h_res, p_res)


def floquet(A_seq, dt: float = 1.0):
    """Floquet multipliers and exponents of one period of latent steps.

    Parameters
    ----------
    A_seq : array_like, shape (T, h, h)
        The per-step A_t (not I + A_t), in time order; the monodromy matrix
        is Phi = (I + A_{T-1}) ... (I + A_1)(I + A_0).
    dt : float
        Time step in seconds (exponents are per unit time).

    Returns
    -------
    multipliers : ndarray, shape (h,), complex
        Eigenvalues of Phi, largest modulus first.
    exponents : ndarray, shape (h,), complex
        ln(multipliers) / (T dt) (principal branch), from the log-scaled
        product so they stay exact when multipliers over/underflow.

    Notes
    -----
    See :func:`floquet_details` (which also returns ln|lambda| and the
    period) for the rescaled accumulation and its accuracy limits.

    """
    r = floquet_details(A_seq, dt)
    return r.multipliers, r.exponents


def detect_period(signal, min_distance: int = 1, prominence: Optional[float] = None,
                  rel_prominence: float = 0.25, dt: float = 1.0) -> Optional[PeriodResult]:
    """Last full period of a 1-D signal, peak to peak (the paper's Algorithm 3).

    Parameters
    ----------
    signal : array_like, shape (N,)
        One latent coordinate (or any scalar state signal) over time.
    min_distance : int
        Minimum number of samples between peaks (``find_peaks`` distance).
    prominence : float, optional
        Absolute peak prominence threshold. Default: ``rel_prominence`` times
        the peak-to-peak range of the signal, so that noise ripples on a
        slow oscillation are not taken as peaks.
    rel_prominence : float
        Relative prominence used when ``prominence`` is None.
    dt : float
        Sample period, to report ``period`` in time units.

    Returns
    -------
    PeriodResult or None
        (t1, t2, period, peaks) for the last two peaks, or None when fewer
        than two peaks are found (no period to analyse yet; not an error in
        an online monitor).

    """
    x = np.asarray(signal)
    if x.ndim != 1:
        raise ValueError(f"signal must have shape (N,), got {x.shape}")
    if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
        raise ValueError(f"signal must be real numeric, got dtype {x.dtype}")
    x = x.astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError("signal contains NaN or Inf")
    if int(min_distance) != min_distance or min_distance < 1:
        raise ValueError(f"min_distance must be an integer >= 1, got {min_distance!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite scalar, got {dt!r}")
    if x.size < 3:
        return None
    if prominence is None:
        if not (np.isfinite(rel_prominence) and rel_prominence >= 0):
            raise ValueError(f"rel_prominence must be >= 0, got {rel_prominence!r}")
        prominence = rel_prominence * float(np.ptp(x))
    elif not (np.isfinite(prominence) and prominence >= 0):
        raise ValueError(f"prominence must be finite and >= 0, got {prominence!r}")
    if prominence == 0.0 and np.ptp(x) == 0.0:
        return None  # constant signal: no peaks
    from scipy.signal import find_peaks  # here, not at import: scipy.signal costs the monitor ~45 MB
    peaks, _ = find_peaks(x, distance=int(min_distance), prominence=prominence)
    if peaks.size < 2:
        return None
    t1, t2 = int(peaks[-2]), int(peaks[-1])
    return PeriodResult(t1, t2, float((t2 - t1) * dt), peaks)
