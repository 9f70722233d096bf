"""Stability analysis of the one-step latent propagator M_t = I + A_t.

Pure numpy/scipy functions batched over leading dimensions, plus the few that
need a model (sweep, action Jacobian, manifold gap). Every function says
whether it takes A_t or M_t = I + A_t.
"""
from salsa_ros.runtime.stability.floquet import FloquetResult, PeriodResult, detect_period, floquet, floquet_details
from salsa_ros.runtime.stability.kreiss import KreissResult, kreiss_constant, kreiss_constant_details
from salsa_ros.runtime.stability.local import (IMAG_TOL, LocalStability, classify_regime, local_stability,
                                               spectral_radius)
from salsa_ros.runtime.stability.model_analysis import ActionJacobian, SweepResult, action_jacobian, manifold_gap, sweep

__all__ = ["local_stability", "classify_regime", "spectral_radius", "LocalStability", "IMAG_TOL",
           "kreiss_constant", "kreiss_constant_details", "KreissResult",
           "floquet", "floquet_details", "detect_period", "FloquetResult", "PeriodResult",
           "sweep", "SweepResult", "action_jacobian", "ActionJacobian", "manifold_gap"]
