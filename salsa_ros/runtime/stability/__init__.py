# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Stability analysis of the one-step latent propagator M_t = I + A_t.

Pure numpy/scipy functions batched over leading dimensions, plus the few that
need a model (sweep, action Jacobian, manifold gap). Every function says
whether it takes A_t or M_t = I + A_t.

The Kreiss-constant names are loaded on first use (PEP 562): the monitor process
imports this package on its per-step path and must not pay for scipy, which only
the Kreiss constant needs at import (lean-runtime issue). The other modules import
numpy only (Floquet's period detection imports scipy.signal when called).
"""
from __future__ import annotations

import importlib

from salsa_ros.runtime.stability.floquet import FloquetResult, PeriodResult, detect_period, floquet, floquet_details
from salsa_ros.runtime.stability.local import (IMAG_TOL, LocalStability, classify_regime, local_stability,
                                               spectral_radius)
from salsa_ros.runtime.stability.model_analysis import ActionJacobian, SweepResult, action_jacobian, manifold_gap, sweep

_LAZY = ("KreissResult", "kreiss_constant", "kreiss_constant_details")  # from stability.kreiss (scipy)

__all__ = ["local_stability", "classify_regime", "spectral_radius", "LocalStability", "IMAG_TOL",
           "kreiss_constant", "kreiss_constant_details", "KreissResult",
           "floquet", "floquet_details", "detect_period", "FloquetResult", "PeriodResult",
           "sweep", "SweepResult", "action_jacobian", "ActionJacobian", "manifold_gap"]


def __getattr__(name: str):
    """Import stability.kreiss (and scipy) on first access to one of its names."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.kreiss"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
