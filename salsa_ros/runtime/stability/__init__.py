"""Stability analysis of the one-step latent propagator M_t = I + A_t.

Pure numpy/scipy functions batched over leading dimensions, plus the few that
need a model (sweep, action Jacobian, manifold gap). Every function says
whether it takes A_t or M_t = I + A_t.

The names are loaded on first use (PEP 562): the monitor process imports
``stability.local`` on its per-step path and must not pay for scipy, which only
the Kreiss constant and the Floquet period detection need (lean-runtime issue).
"""
from __future__ import annotations

import importlib

_WHERE = {
    "floquet": ("FloquetResult", "PeriodResult", "detect_period", "floquet", "floquet_details"),
    "kreiss": ("KreissResult", "kreiss_constant", "kreiss_constant_details"),
    "local": ("IMAG_TOL", "LocalStability", "classify_regime", "local_stability", "spectral_radius"),
    "model_analysis": ("ActionJacobian", "SweepResult", "action_jacobian", "manifold_gap", "sweep"),
}
_MODULE_OF = {name: mod for mod, names in _WHERE.items() for name in names}

__all__ = ["local_stability", "classify_regime", "spectral_radius", "LocalStability", "IMAG_TOL",
           "kreiss_constant", "kreiss_constant_details", "KreissResult",
           "floquet", "floquet_details", "detect_period", "FloquetResult", "PeriodResult",
           "sweep", "SweepResult", "action_jacobian", "ActionJacobian", "manifold_gap"]


def __getattr__(name: str):
    """Import the submodule that defines ``name`` on first access."""
    mod = _MODULE_OF.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
