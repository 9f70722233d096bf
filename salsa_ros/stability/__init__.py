"""Stability analysis of the one-step latent propagator M_t = I + A_t.

Pure numpy/scipy functions batched over leading dimensions, plus the few that
need a model (sweep, action Jacobian, manifold gap).
"""
from .local import IMAG_TOL, LocalStability, classify_regime, local_stability, spectral_radius
from .model_analysis import ActionJacobian, SweepResult, action_jacobian, manifold_gap, sweep

try:  # written in parallel; keep the package importable while they land
    from .kreiss import *  # noqa: F401,F403
    from .floquet import *  # noqa: F401,F403
except ImportError:  # pragma: no cover
    pass
