# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The danger forecast: roll the exact policy and a plant model ahead and see whether it leaves the safe set.

From the current observation s_t and the executed a_{t-1}, ``Forecaster.forecast``
rolls the controller's own policy (the model's kernel, ``policy_action``) in closed
loop with a plant model for H steps, for K members at once:

    a_{t+k}   = policy(s_{t+k}, a_{t+k-1})                     (the kernel, batched over members)
    s_{t+k+1} = plant(s_{t+k}, actuator(a_{t+k})) + sigma * eps_{k, member}

and reports

* ``time_to_exit``: seconds until the members leave the safe set (the ``exit_quantile``
  order statistic of the members' first exit times, 0.5: the median member), Inf when
  that share stays inside for the whole horizon;
* ``exit_probability``: the share of members that leave within the horizon.

A forecast is made only from inside the safe set: it answers "will it leave?". From
outside (a pendulum still swinging up) both are NaN and ``inside`` is False; the
danger detector scores that 0 (``salsa_ros.runtime.detectors.DangerDetector``).

The noise eps is a fixed table drawn once from ``seed`` (common random numbers), so a
forecast is a deterministic function of (s_t, a_{t-1}): the online path and the
batched benchmark give the same numbers, and two members differ only by their noise.

The safe set (``SafeSet``, ``parse_safe_set``) is a conjunction of interval constraints
on a small documented set of functions of the observation (``SAFE_SET_GRAMMAR``); the
plant models are ``PolynomialPlant`` (a ridge regression fitted on nominal recordings,
``fit_polynomial_plant``; ``salsa-fit-plant`` writes one) or any object with the same
``step``/``noise_std``/``dt`` (the benchmark passes the simulator itself as a ceiling).

numpy only: the monitor runs this on its per-step path (or every ``forecast_every``-th
observation).
"""
from __future__ import annotations

import json
import math
import re
from itertools import combinations_with_replacement
from pathlib import Path
from typing import NamedTuple, Optional, Sequence

import numpy as np

from salsa_ros.runtime import held_readings as HR
from salsa_ros.runtime.detectors import inside_run
from salsa_ros.runtime.kernel import mlp_forward

# =========================================================================================================
# the policy
# =========================================================================================================


def policy_action(kernel, obs: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """Compute the controller's a_t = clip(Dec((I + A(s_t[, a_{t-1}])) Enc(a_{t-1}))), batched, from kernel pieces.

    The same numbers as ``kernel.step(obs, prev_action).action`` without the eigenvalues the monitor
    needs and a rollout does not (they are most of a batched step's cost).
    """
    A = kernel.dynamics(obs, prev_action if kernel.uses_prev else None)
    z = kernel.encode(prev_action)
    z_next = z + (A @ z[..., None])[..., 0]
    return kernel.from_unit(np.clip(kernel.decode_unit(z_next), -1.0, 1.0))


class RolloutPolicy:
    """``policy_action`` for rows of (s, u_{t-1}) with the unit-range action u carried from step to step.

    The kernel's input normalisations are folded into the first layers once (obs offset and
    scale into N's, the unit map into nothing: the clipped Dec output *is* the next step's
    u_{t-1}), so one closed-loop step is the three MLPs and a 3 x 3 product. Tests hold it to
    ``kernel.step(...).action``.
    """

    def __init__(self, kernel):
        self.kernel = kernel
        self.h, self.n, self.m, self.uses_prev = kernel.h, kernel.n, kernel.m, kernel.uses_prev
        (w0, b0), rest = kernel.dyn[0], list(kernel.dyn[1:])
        inv = np.concatenate([kernel.inv_obs_scale, np.ones(w0.shape[0] - kernel.n)])
        off = np.concatenate([kernel.obs_offset, np.zeros(w0.shape[0] - kernel.n)])
        w0f = inv[:, None] * w0
        self.dyn = [(np.ascontiguousarray(w0f), b0 - off @ w0f)] + rest
        self.enc, self.dec = kernel.enc, kernel.dec
        self.low, self.half = kernel.low, kernel._half_range

    def to_unit(self, a: np.ndarray) -> np.ndarray:
        return self.kernel.to_unit(a)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        return self.low + (u + 1.0) * self.half

    def step_unit(self, obs: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """u_t (B, m) in [-1, 1] from s_t (B, n) and u_{t-1} (B, m)."""
        x = np.concatenate([obs, u_prev], axis=1) if self.uses_prev else obs
        A = np.tanh(mlp_forward(self.dyn, x)).reshape(-1, self.h, self.h)
        z = np.tanh(mlp_forward(self.enc, u_prev))
        z_next = z + 2.0 * (A @ z[:, :, None])[:, :, 0]  # A_t = 2 tanh(N): the 2 on the h-vector, not the h x h
        raw = mlp_forward(self.dec, z_next)
        np.minimum(raw, 1.0, out=raw)
        return np.maximum(raw, -1.0, out=raw)


# =========================================================================================================
# the safe set
# =========================================================================================================
SAFE_SET_GRAMMAR = """\
A safe set is one or more constraints joined by ';' (or a list of them), each FUNCTION in [LOW, HIGH]
(LOW/HIGH numbers, -inf or inf):
  obs[i]              observation component i
  angle(c, s)         atan2(obs[s], obs[c]) in rad: an angle observed as its cosine (index c) and sine (index s)
  linear(w0, ..., wn-1)  w . obs (one weight per observation component)
or a preset name: {presets}."""

SAFE_SET_PRESETS = {
    "pendulum": "angle(0, 1) in [-1, 1]",
    "cartpole": "obs[0] in [-2.4, 2.4]; obs[2] in [-0.20943951, 0.20943951]",
}
"""The environments' own failure conditions: Pendulum's balanced-then-fallen angle (the early-warning
benchmark's FAIL_ANGLE, 1 rad) and CartPole-v1's termination (|x| > 2.4 m, |theta| > 12 deg)."""

_NUM = r"\s*([-+]?(?:inf|\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?))\s*"
_CONSTRAINT = re.compile(r"^\s*(obs\s*\[\s*(\d+)\s*\]|angle\s*\(\s*(\d+)\s*,\s*(\d+)\s*\)|linear\s*\(([^)]*)\))"
                         r"\s+in\s+\[" + _NUM + "," + _NUM + r"\]\s*$", re.IGNORECASE)


class Constraint(NamedTuple):
    """LOW <= f(obs) <= HIGH for one documented function f (see SAFE_SET_GRAMMAR)."""

    kind: str
    """'obs', 'angle' or 'linear'."""
    args: tuple
    """obs: (i,); angle: (c, s); linear: the weights."""
    low: float
    high: float

    def text(self) -> str:
        f = {"obs": lambda a: f"obs[{a[0]}]", "angle": lambda a: f"angle({a[0]}, {a[1]})",
             "linear": lambda a: "linear(" + ", ".join(f"{w:g}" for w in a) + ")"}[self.kind](self.args)
        return f"{f} in [{self.low:g}, {self.high:g}]"


class SafeSet:
    """The conjunction of interval constraints on the observation; ``inside(obs)`` batched over leading dims."""

    def __init__(self, constraints: Sequence[Constraint]):
        self.constraints = tuple(constraints)
        if not self.constraints:
            raise ValueError("a safe set needs at least one constraint")
        for c in self.constraints:
            if not c.low <= c.high:
                raise ValueError(f"safe-set constraint {c.text()}: low must be <= high")
        self._lin = [np.asarray(c.args, dtype=np.float64) for c in self.constraints]

    def check_dim(self, n: int) -> "SafeSet":
        """Refuse, in one line, a constraint that reads past an n-component observation."""
        for c in self.constraints:
            idx = c.args if c.kind in ("obs", "angle") else ()
            if any(i >= n for i in idx) or (c.kind == "linear" and len(c.args) != n):
                raise ValueError(f"safe-set constraint {c.text()} does not fit a {n}-component observation")
        return self

    def values(self, obs) -> np.ndarray:
        """f(obs) of every constraint, (..., C)."""
        o = np.asarray(obs, dtype=np.float64)
        cols = []
        for c, w in zip(self.constraints, self._lin):
            if c.kind == "obs":
                cols.append(o[..., c.args[0]])
            elif c.kind == "angle":
                cols.append(np.arctan2(o[..., c.args[1]], o[..., c.args[0]]))
            else:
                cols.append(o @ w)
        return np.stack(cols, axis=-1)

    def inside(self, obs) -> np.ndarray:
        """Tell where every constraint holds (NaN: outside), (...)."""
        ok = None
        o = np.asarray(obs, dtype=np.float64)
        for c, w in zip(self.constraints, self._lin):
            if c.kind == "obs":
                v = o[..., c.args[0]]
            elif c.kind == "angle":
                v = np.arctan2(o[..., c.args[1]], o[..., c.args[0]])
            else:
                v = o @ w
            here = (v >= c.low) & (v <= c.high)
            ok = here if ok is None else ok & here
        return ok

    def text(self) -> str:
        return "; ".join(c.text() for c in self.constraints)


def _grammar_line() -> str:
    return " ".join(SAFE_SET_GRAMMAR.format(presets=", ".join(SAFE_SET_PRESETS)).split())


def parse_safe_set(spec) -> SafeSet:
    """Build a SafeSet from its text form, a list of constraint strings, or a preset name (see SAFE_SET_GRAMMAR)."""
    if isinstance(spec, SafeSet):
        return spec
    if isinstance(spec, str):
        key = spec.strip().lower()
        if key in SAFE_SET_PRESETS:
            spec = SAFE_SET_PRESETS[key]
        parts = [p for p in spec.split(";") if p.strip()]
    else:
        parts = [str(p) for p in spec if str(p).strip()]
    if not parts:
        raise ValueError("empty safe set; " + _grammar_line())
    out = []
    for p in parts:
        m = _CONSTRAINT.match(p)
        if m is None:
            raise ValueError(f"cannot read safe-set constraint {p.strip()!r}; " + _grammar_line())
        low, high = float(m.group(6)), float(m.group(7))
        if m.group(2) is not None:
            out.append(Constraint("obs", (int(m.group(2)),), low, high))
        elif m.group(3) is not None:
            out.append(Constraint("angle", (int(m.group(3)), int(m.group(4))), low, high))
        else:
            try:
                w = tuple(float(x) for x in m.group(5).split(",") if x.strip())
            except ValueError:
                raise ValueError(f"linear(...) takes numbers, got {m.group(5)!r} in {p.strip()!r}") from None
            if not w or not all(math.isfinite(x) for x in w):
                raise ValueError(f"linear(...) needs finite weights, got {m.group(5)!r}")
            out.append(Constraint("linear", w, low, high))
    return SafeSet(out)


# =========================================================================================================
# plant models
# =========================================================================================================
class PlantFileError(ValueError):
    """A plant model file is missing, unreadable or inconsistent."""


PLANT_FORMAT = "salsa_ros.plant"
PLANT_SCHEMA = 1


def _monomials(d: int, degree: int) -> list[tuple]:
    """Every monomial of d variables up to ``degree`` as ``degree`` indices into (1, x_1, .., x_d), sorted.

    Index 0 is the constant, so (0, 0, 0) is 1, (0, 0, 2) is x_2 and (1, 2, 2) is x_1 x_2^2: the
    constant comes first, and each feature is a product of ``degree`` columns of the augmented input.
    """
    return list(combinations_with_replacement(range(d + 1), degree))


def resolve_plant_path(path) -> Path:
    """``path`` itself if it exists, else a shipped plant model of that name (``salsa_ros/models/plants/``).

    As ``model_file`` (runtime.model_file.shipped_fallback): only a bare file name or the repository-relative
    ``salsa_ros/models/plants/<name>`` of config/*.yaml falls back; any other missing path stays an error.
    """
    from salsa_ros.runtime.model_file import SHIPPED_MODELS_DIR, shipped_fallback
    return shipped_fallback(path, (".", "plants", "salsa_ros/models/plants"),
                            lambda name: SHIPPED_MODELS_DIR / "plants" / name)


class PolynomialPlant:
    """s_{t+1} = s_t + W^T phi(((s_t, a_t) - mean) / scale) + noise: a ridge regression on monomials.

    ``phi`` holds every monomial of the standardised (s, a) up to ``degree`` (the constant
    first). ``noise_std`` (n,) is the residual standard deviation of the fit (the
    forecast's member noise). ``unit_pairs``: observation components (c, s) that are a
    cosine and a sine, put back on the unit circle after each step. Arrays only: the file
    (``save``/``load``) is an npz read with allow_pickle=False.
    """

    def __init__(self, degree: int, in_mean, in_scale, W, noise_std, obs_dim: int, action_dim: int, dt: float,
                 unit_pairs=(), info: Optional[dict] = None):
        self.degree, self.obs_dim, self.action_dim = int(degree), int(obs_dim), int(action_dim)
        self.in_mean = np.asarray(in_mean, dtype=np.float64).reshape(-1)
        self.in_scale = np.asarray(in_scale, dtype=np.float64).reshape(-1)
        self.W = np.asarray(W, dtype=np.float64)
        self.noise_std = np.asarray(noise_std, dtype=np.float64).reshape(-1)
        self.dt = float(dt)
        self.unit_pairs = np.asarray(unit_pairs, dtype=np.int64).reshape(-1, 2)
        self._pairs = [(int(c), int(s)) for c, s in self.unit_pairs]
        self.info = dict(info or {})
        d = self.obs_dim + self.action_dim
        self._mono = _monomials(d, self.degree)
        self._check()
        self._factors = [np.array(col, dtype=np.int64) for col in zip(*self._mono)]  # degree index columns
        self._inv_scale = 1.0 / self.in_scale

    def _check(self) -> None:
        d = self.obs_dim + self.action_dim
        what = []
        if not 1 <= self.degree <= 4:
            what.append(f"degree {self.degree} (1..4)")
        if self.in_mean.shape != (d,) or self.in_scale.shape != (d,):
            what.append(f"input mean/scale of shape {self.in_mean.shape}/{self.in_scale.shape}, expected ({d},)")
        if self.W.shape != (len(self._mono), self.obs_dim):
            what.append(f"weights of shape {self.W.shape}, expected ({len(self._mono)}, {self.obs_dim})")
        if self.noise_std.shape != (self.obs_dim,):
            what.append(f"noise_std of shape {self.noise_std.shape}, expected ({self.obs_dim},)")
        if not (math.isfinite(self.dt) and self.dt > 0):
            what.append(f"dt {self.dt!r} (seconds > 0)")
        if self.unit_pairs.size and (self.unit_pairs.min() < 0 or self.unit_pairs.max() >= self.obs_dim):
            what.append(f"unit_pairs {self.unit_pairs.tolist()} outside the observation")
        arrs = (self.in_mean, self.in_scale, self.W, self.noise_std)
        if not what and not all(np.isfinite(a).all() for a in arrs):
            what.append("non-finite values")
        if not what and ((self.in_scale <= 0).any() or (self.noise_std < 0).any()):
            what.append("scale <= 0 or noise_std < 0")
        if what:
            raise PlantFileError("polynomial plant: " + "; ".join(what))

    def features(self, obs, action) -> np.ndarray:
        """Compute phi of the standardised (s, a), (..., F); batched over leading dims."""
        obs = np.asarray(obs, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        lead = np.broadcast_shapes(obs.shape[:-1], action.shape[:-1])
        n = self.obs_dim
        xa = np.empty(lead + (n + self.action_dim + 1,))
        xa[..., 0] = 1.0
        np.multiply(obs - self.in_mean[:n], self._inv_scale[:n], out=xa[..., 1:n + 1])
        np.multiply(action - self.in_mean[n:], self._inv_scale[n:], out=xa[..., n + 1:])
        phi = xa[..., self._factors[0]]
        for f in self._factors[1:]:
            phi *= xa[..., f]
        return phi

    def step(self, obs, action) -> np.ndarray:
        """Predict the mean next observation, (..., n)."""
        obs = np.asarray(obs, dtype=np.float64)
        nxt = self.features(obs, action) @ self.W
        nxt += obs
        return self.project(nxt)

    def project(self, obs: np.ndarray) -> np.ndarray:
        """Put the (cos, sin) pairs back on the unit circle (in place where possible)."""
        for c, s in self._pairs:
            r = np.hypot(obs[..., c], obs[..., s])
            r[r == 0.0] = 1.0
            obs[..., c] /= r
            obs[..., s] /= r
        return obs

    # --- the file -------------------------------------------------------------------------------------
    def save(self, path) -> Path:
        p = Path(path)
        meta = {"format": PLANT_FORMAT, "schema_version": PLANT_SCHEMA, "kind": "polynomial",
                "degree": self.degree, "obs_dim": self.obs_dim, "action_dim": self.action_dim, "dt": self.dt,
                "info": self.info}
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "wb") as fh:
            np.savez(fh, __metadata__=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8),
                     in_mean=self.in_mean, in_scale=self.in_scale, W=self.W, noise_std=self.noise_std,
                     unit_pairs=self.unit_pairs)
        return p

    @classmethod
    def load(cls, path) -> "PolynomialPlant":
        p = resolve_plant_path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise PlantFileError(f"plant model file not found: {p}") from None
        except (OSError, ValueError) as e:
            raise PlantFileError(f"cannot read plant model file {p}: {str(e).splitlines()[0]}") from None
        missing = [k for k in ("__metadata__", "in_mean", "in_scale", "W", "noise_std", "unit_pairs")
                   if k not in arrays]
        if missing:
            raise PlantFileError(f"{p} is not a salsa_ros plant model file (missing {missing}); "
                                 f"write one with salsa-fit-plant")
        try:
            meta = json.loads(arrays["__metadata__"].astype(np.uint8).tobytes().decode())
        except (ValueError, UnicodeDecodeError):
            raise PlantFileError(f"{p}: unreadable metadata") from None
        if not isinstance(meta, dict) or meta.get("format") != PLANT_FORMAT or meta.get("kind") != "polynomial":
            raise PlantFileError(f"{p} is not a salsa_ros polynomial plant model file")
        if meta.get("schema_version") != PLANT_SCHEMA:
            raise PlantFileError(f"{p}: plant schema {meta.get('schema_version')!r}, this version reads {PLANT_SCHEMA}")
        try:
            return cls(int(meta["degree"]), arrays["in_mean"], arrays["in_scale"], arrays["W"], arrays["noise_std"],
                       int(meta["obs_dim"]), int(meta["action_dim"]), float(meta["dt"]), arrays["unit_pairs"],
                       meta.get("info"))
        except PlantFileError as e:
            raise PlantFileError(f"{p}: {e}") from None
        except (KeyError, TypeError, ValueError) as e:
            raise PlantFileError(f"{p}: bad plant metadata ({e})") from None


PLANT_FITS = ("ls", "iv")


def fit_polynomial_plant(obs, action, next_obs, dt: float, degree: int = 3, ridge: float = 1e-4,
                         unit_pairs=(), holdout=None, info: Optional[dict] = None, follows=None,
                         fit: str = "ls", process_noise: bool = True) -> PolynomialPlant:
    """Fit s' - s = W^T phi((s, a)) by ridge regression on transitions (rows of obs, action, next_obs).

    ``fit``: 'ls', least squares; 'iv', instrumental variables (needs ``follows``): the features of the
    previous transition of the same episode instrument this one's, W = (Z^T Phi + ridge)^-1 Z^T dS. Why:
    the observed s_t carries sensor noise v_t and the controller turns it into action (its local gain
    on Pendulum's angle is tens of N m per rad), so least squares attributes part of v_t's effect to
    a_t and learns a wrong actuator (on Pendulum an action gain 0.07-0.18 where the physics has 0.15,
    depending on the state). phi(s_{t-1}, a_{t-1}) predicts phi(s_t, a_t) well and is uncorrelated
    with v_t, v_{t+1} and the process noise w_t, so the IV fit is consistent.

    ``ridge`` multiplies the identity added to the normal equations of the standardised
    features (the constant is not penalised). ``holdout`` (bool mask of rows, optional):
    the noise is measured on those rows (fitted on the others), else on the fit's own
    residuals.

    ``noise_std`` (the forecast's member noise) is the residual std, unless ``follows``
    (bool per row: row i + 1 is the transition right after row i, same episode) is given:
    then it is the process noise alone. Errors in variables: sensor noise v enters each
    residual twice, e_t = w_t + v_{t+1} - v_t (to first order), so consecutive residuals
    covary by -var(v) and var(w) = var(e) + 2 cov(e_t, e_{t+1}). The residual std counts
    the sensor noise as if it drove the plant, which over a horizon of H steps spreads the
    members sqrt(H) times the sensor noise apart for nothing. Both go to ``info``.
    ``process_noise`` False keeps the residual std even where ``follows`` is given (for the iv fit).
    """
    S = np.asarray(obs, dtype=np.float64)
    U = np.asarray(action, dtype=np.float64)
    S1 = np.asarray(next_obs, dtype=np.float64)
    if S.ndim != 2 or U.ndim != 2 or S1.shape != S.shape or U.shape[0] != S.shape[0]:
        raise ValueError(f"transitions must be obs (N, n), action (N, m), next_obs (N, n); got {S.shape}, "
                         f"{U.shape}, {S1.shape}")
    if not (np.isfinite(S).all() and np.isfinite(U).all() and np.isfinite(S1).all()):
        raise ValueError("transitions contain NaN or Inf")
    n, m = S.shape[1], U.shape[1]
    if fit not in PLANT_FITS:
        raise ValueError(f"plant fit must be one of {PLANT_FITS}, got {fit!r}")
    if fit == "iv" and follows is None:
        raise ValueError("the iv fit needs follows (which transition follows which) for its instruments")
    X = np.concatenate([S, U], axis=1)
    hold = np.zeros(len(S), bool) if holdout is None else np.asarray(holdout, bool)
    fit_rows = ~hold
    if fit == "iv":  # rows with a predecessor in the same episode (its features are the instruments)
        has_prev = np.zeros(len(S), bool)
        has_prev[1:] = np.asarray(follows, bool)[:-1]
        fit_rows = fit_rows & has_prev
    F = len(_monomials(n + m, degree))
    if fit_rows.sum() < 2 * F:
        raise ValueError(f"{int(fit_rows.sum())} transitions are too few for a degree-{degree} plant with {F} "
                         f"features (need at least {2 * F})")
    mean = X[fit_rows].mean(0)
    scale = X[fit_rows].std(0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    proto = PolynomialPlant(degree, mean, scale, np.zeros((F, n)), np.zeros(n), n, m, dt, unit_pairs)
    Phi = proto.features(S, U)
    Y = S1 - S
    P = Phi[fit_rows]
    reg = ridge * len(P) * np.eye(F)
    reg[0, 0] = 0.0
    Z = P if fit == "ls" else Phi[np.flatnonzero(fit_rows) - 1]
    W = np.linalg.solve(Z.T @ P + reg, Z.T @ Y[fit_rows])
    rows = hold if hold.any() else fit_rows
    plant = PolynomialPlant(degree, mean, scale, W, np.zeros(n), n, m, dt, unit_pairs, info)
    resid_all = S1 - plant.step(S.copy(), U)
    resid = resid_all[rows]
    plant.noise_std = resid.std(0)
    plant.info.setdefault("transitions", int(len(S)))
    plant.info["fit"] = fit
    plant.info.setdefault("residual_rms", [float(v) for v in np.sqrt((resid ** 2).mean(0))])
    if follows is not None and process_noise:
        nxt = np.asarray(follows, bool)[:-1] & rows[:-1] & rows[1:]
        if nxt.sum() < 2 * F:
            raise ValueError(f"{int(nxt.sum())} consecutive transition pairs are too few to separate process and "
                             f"sensor noise")
        e0 = resid_all[:-1][nxt] - resid.mean(0)
        e1 = resid_all[1:][nxt] - resid.mean(0)
        var_w = (e0 * e0).mean(0) + 2.0 * (e0 * e1).mean(0)
        plant.noise_std = np.sqrt(np.maximum(var_w, 0.0))
        plant.info["noise"] = "process (errors in variables: var(e) + 2 cov(e_t, e_t+1))"
        plant.info["sensor_noise_std_estimate"] = [float(v) for v in np.sqrt(np.maximum(-(e0 * e1).mean(0), 0.0))]
    else:
        plant.info["noise"] = "residual"
    plant.info["noise_std"] = [float(v) for v in plant.noise_std]
    return plant


# =========================================================================================================
# the forecast
# =========================================================================================================
class Forecast(NamedTuple):
    """One forecast per leading index of the observations passed."""

    time_to_exit: np.ndarray
    """Seconds until the ``exit_quantile`` share of members has left (Inf: not within the horizon; NaN: s_t outside)."""
    exit_probability: np.ndarray
    """Share of members leaving within the horizon (NaN: s_t outside the safe set)."""
    inside: np.ndarray
    """Whether s_t itself is inside the safe set."""
    exit_steps: np.ndarray
    """(..., K) each member's first step outside (1..H), horizon + 1 if it stays inside, 0 if s_t is outside."""


class Forecaster:
    """Roll the exact policy and a plant model H steps ahead from each observation (see the module docstring).

    Parameters
    ----------
    kernel : salsa_ros.runtime.kernel.Kernel
        The policy (``model.fast``).
    plant
        ``step(obs, action) -> next obs`` batched, with ``noise_std`` (n,) and ``dt`` (s).
    safe_set : SafeSet or its text (see SAFE_SET_GRAMMAR)
    horizon : int
        H, steps ahead.
    members : int
        K, noise samples (member 0 is noise-free); 1: the plant's mean alone.
    exit_quantile : float
        ``time_to_exit`` is when this share of the members has left (0.5: the median member).
    noise_scale : float
        Multiplies the plant's noise_std.
    actuator_gain, actuator_offset : float or (m,) or (K, m)
        The executed action the plant receives, gain * a + offset, clipped to the action box
        (a grey-box correction; 1 and 0: the command as given).
    seed : int
        Seed of the fixed noise table.

    """

    def __init__(self, kernel, plant, safe_set, horizon: int = 25, members: int = 16, exit_quantile: float = 0.5,
                 noise_scale: float = 1.0, actuator_gain=1.0, actuator_offset=0.0, seed: int = 0):
        if isinstance(horizon, bool) or int(horizon) != horizon or not 1 <= int(horizon) <= 1000:
            raise ValueError(f"forecast horizon must be an int in [1, 1000] steps, got {horizon!r}")
        if isinstance(members, bool) or int(members) != members or not 1 <= int(members) <= 4096:
            raise ValueError(f"forecast members must be an int in [1, 4096], got {members!r}")
        if not 0.0 < float(exit_quantile) <= 1.0:
            raise ValueError(f"exit_quantile must be in (0, 1], got {exit_quantile!r}")
        if not (math.isfinite(float(noise_scale)) and float(noise_scale) >= 0):
            raise ValueError(f"noise_scale must be finite and >= 0, got {noise_scale!r}")
        n, m = int(kernel.n), int(kernel.m)
        if getattr(plant, "obs_dim", n) != n or getattr(plant, "action_dim", m) != m:
            raise ValueError(f"the plant model is for obs_dim {plant.obs_dim} / action_dim {plant.action_dim}, "
                             f"the policy has {n} / {m}")
        self.kernel, self.plant = kernel, plant
        self.policy = RolloutPolicy(kernel)
        self.safe_set = parse_safe_set(safe_set).check_dim(n)
        self.horizon, self.members = int(horizon), int(members)
        self.exit_quantile, self.noise_scale = float(exit_quantile), float(noise_scale)
        self.dt = float(plant.dt)
        arm = getattr(plant, "info", {}).get("arm_steps")
        self.arm_steps = None if arm is None else int(arm)
        """The danger detector's arm_steps calibrated with the plant (salsa-fit-plant --safe-set), if any."""
        self.arm_rule = str(getattr(plant, "info", {}).get("arm_rule", "inside"))
        """Which rule those arm_steps are for (detectors.ARM_RULES); "inside" for plant files that do not say."""
        self.seed = int(seed)
        self.set_actuator(actuator_gain, actuator_offset)
        std = np.asarray(getattr(plant, "noise_std", np.zeros(n)), dtype=np.float64) * self.noise_scale
        eps = np.random.default_rng([self.seed, 2718]).standard_normal((self.horizon, self.members, n))
        eps[:, 0] = 0.0  # member 0: the plant's mean
        self._noise = eps * std
        self._rank = max(1, math.ceil(self.exit_quantile * self.members)) - 1  # order statistic of the exit time

    def set_actuator(self, gain=1.0, offset=0.0) -> None:
        """Set the executed action to gain * a + offset, per member (K, m) or shared (m,) / scalar."""
        m = self.kernel.m
        g = np.broadcast_to(np.asarray(gain, dtype=np.float64), np.broadcast_shapes(np.shape(gain), (m,)))
        b = np.broadcast_to(np.asarray(offset, dtype=np.float64), np.broadcast_shapes(np.shape(offset), (m,)))
        if not (np.isfinite(g).all() and np.isfinite(b).all()):
            raise ValueError("actuator gain and offset must be finite")
        self._gain, self._offset = g, b
        self._identity = bool((g == 1.0).all() and (b == 0.0).all())

    def forecast(self, obs, prev_action, plant_params=None, hold: Optional[HR.HoldContext] = None) -> Forecast:
        """Forecast from s_t (..., n) and the executed a_{t-1} (..., m), broadcast against each other.

        ``plant_params`` (..., K, P), optional: per row and member, the extra argument of the plant's
        ``step(obs, action, params)`` (a ``GreyBoxPlant``'s identified gain and offset draws).
        ``hold`` (``held_readings.HoldContext``), optional: s_t is the reading the controller acts on, the
        plant is rolled from ``hold.start`` and the policy sees readings held on ``hold.history``'s pattern
        (a start already outside the safe set: every member has left, at step 0).
        """
        k = self.kernel
        obs = np.asarray(obs, dtype=np.float64)
        prev = np.asarray(prev_action, dtype=np.float64)
        lead = np.broadcast_shapes(obs.shape[:-1], prev.shape[:-1])
        B = int(np.prod(lead, dtype=np.int64))
        K, H = self.members, self.horizon
        o = np.broadcast_to(obs, lead + (k.n,)).reshape(B, k.n)
        p = np.broadcast_to(prev, lead + (k.m,)).reshape(B, k.m)
        pp = None
        if plant_params is not None:
            pp = np.asarray(plant_params, dtype=np.float64)
            pp = np.broadcast_to(pp, lead + (K, pp.shape[-1])).reshape(B, K, pp.shape[-1])
        inside0 = self.safe_set.inside(o)
        exit_steps = np.zeros((B, K), dtype=np.int64)
        start = fresh = None
        if hold is not None:
            start = np.broadcast_to(np.asarray(hold.start, dtype=np.float64), lead + (k.n,)).reshape(B, k.n)
            hist = np.asarray(hold.history, dtype=bool)
            hist = np.broadcast_to(hist, lead + hist.shape[-1:]).reshape(B, -1)
            fresh = HR.replay(hist, H)
            rows = np.flatnonzero(inside0 & self.safe_set.inside(start))
        else:
            rows = np.flatnonzero(inside0)
        if rows.size:
            exit_steps[rows] = self._roll(o[rows], p[rows], None if pp is None else pp[rows],
                                          None if start is None else start[rows],
                                          None if fresh is None else fresh[rows])
        hit = exit_steps <= H
        prob = hit.mean(axis=1)
        t_rank = np.sort(exit_steps, axis=1)[:, self._rank]
        tte = np.where(t_rank <= H, t_rank * self.dt, np.inf)
        prob = np.where(inside0, prob, np.nan)
        tte = np.where(inside0, tte, np.nan)
        return Forecast(tte.reshape(lead), prob.reshape(lead), inside0.reshape(lead), exit_steps.reshape(lead + (K,)))

    def _roll(self, o: np.ndarray, p: np.ndarray, pp: Optional[np.ndarray] = None, start=None,
              fresh=None) -> np.ndarray:
        """First exit step (1..H, H + 1: none) of each of K members from each of the B rows, (B, K).

        ``start`` (B, n): the plant's state where it is not the reading o; ``fresh`` (B, H): whether the
        policy's reading is refreshed before step k + 1 (column k - 1), else it keeps the one it had.
        """
        k, pol, K, H = self.kernel, self.policy, self.members, self.horizon
        B = o.shape[0]
        s = np.repeat(o if start is None else start, K, axis=0)  # row b * K + j: member j of row b
        seen = None if fresh is None else np.repeat(o, K, axis=0)  # what the policy reads, where it is not s
        fresh = None if fresh is None else np.repeat(fresh, K, axis=0)
        pp = None if pp is None else pp.reshape(B * K, -1)
        u_prev = np.repeat(pol.to_unit(p), K, axis=0)
        if not self._identity:
            gain = np.tile(np.broadcast_to(self._gain, (K, k.m)), (B, 1))
            offset = np.tile(np.broadcast_to(self._offset, (K, k.m)), (B, 1))
        first = np.full(B * K, H + 1, dtype=np.int64)
        live = np.arange(B * K)           # members still inside: only they are rolled on
        member = live % K
        for step in range(1, H + 1):
            u = pol.step_unit(s if seen is None else seen, u_prev)
            a = pol.from_unit(u)
            if not self._identity:  # the executed action (the policy's memory is the executed one, as in training)
                a = np.minimum(np.maximum(gain[live] * a + offset[live], k.low), k.high)
                u = pol.to_unit(a)
            with np.errstate(all="ignore"):
                s = (self.plant.step(s, a) if pp is None else self.plant.step(s, a, pp[live])) \
                    + self._noise[step - 1][member]
                out = ~self.safe_set.inside(s) | ~np.isfinite(s).all(axis=1)  # a diverged plant has left too
            if seen is not None:
                seen = np.where(fresh[live, step - 1][:, None], s, seen)
            if out.any():
                first[live[out]] = step
                keep = ~out
                live, member, s, u = live[keep], member[keep], s[keep], u[keep]
                if seen is not None:
                    seen = seen[keep]
                if not live.size:
                    break
            u_prev = u
        return first.reshape(B, K)


# =========================================================================================================
# grey-box correction: the nominal plant with the torque gain and offset identified online
# =========================================================================================================
GREYBOX_WINDOW = 40
"""Transitions (steps) in the identification window: 2 s at Pendulum's 20 Hz."""
GREYBOX_PRIOR_GAIN_SD = 0.5
"""Prior sd of the gain deviation (1 + g is the gain): the estimate shrinks to the nominal plant when the window
carries little information (upright, the torque hardly varies)."""
GREYBOX_PRIOR_OFFSET_SD = 0.5
"""Prior sd of the offset, as a share of the action's half-range (1 N m for Pendulum's +-2)."""
GREYBOX_MIN_EXPLAINED = 0.5
"""The forecast uses the correction only where it explains at least this share of the nominal plant's one-step
error over its window (1 - corrected / nominal weighted squared residual); elsewhere it runs the nominal plant.
Why: a gain and an offset fitted to an error they cannot explain is a model-structure mismatch, and extrapolated
it forecasts falls that do not come (a 0.1 s sensing delay: the share stays at 0.17-0.32 while the fitted gain
reads -0.46, and 73% of the harmless delay-2 episodes alarmed without this rule). Exploration seeds, 20
episodes per family, IV plant: nominal operation 0.05-0.44 (10th percentile to maximum), delays of 1 and 2
steps 0.06-0.32, the angle-bias ramp 0.43-0.89 and the 2.5x mass 0.39-0.83, which the correction models."""


class GreyBoxPlant:
    """A fitted nominal plant whose action input is corrected to (1 + g) a + c (per action component).

        s_{t+1} = f(s_t, a_t) + J_a(s_t, a_t) (g * a_t + c)

    f is the nominal plant (a ``PolynomialPlant``), J_a its action Jacobian (a forward difference):
    the correction is linear in (g, c), which is what makes it identifiable by least squares from the
    one-step residual of f, and it extrapolates linearly where a polynomial fitted on nominal actions
    would not be trusted (an offset of 1 N m moves the plant's input outside the torque box). On
    Pendulum a mass change is a gain (g = 1/m - 1) and an angle bias an offset (c = -(m g l / 2) sin b
    per unit of gain: the controller holds the observed angle at 0, gravity pulls at the true one).
    ``step(obs, action, params)`` with params (B, 2m) = (g, c); without params it is f itself.
    """

    def __init__(self, base: PolynomialPlant):
        self.base = base
        self.obs_dim, self.action_dim, self.dt = base.obs_dim, base.action_dim, base.dt
        self.noise_std, self.info = base.noise_std, base.info
        self.n_params = 2 * base.action_dim
        self._h = 0.01 * base.in_scale[base.obs_dim:]  # difference step: 1% of the nominal action's spread
        self.half_range = None
        """The action's half-range, set by the Forecaster's kernel (scales the offset's prior)."""

    def jacobian(self, obs, action):
        """J_a (..., n, m) by forward differences, and f(s, a) (..., n): one stacked call of the base plant."""
        obs = np.asarray(obs, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        m = self.action_dim
        if obs.ndim == 2 and action.shape == (obs.shape[0], m):  # the forecast's rows: no broadcasting
            B = obs.shape[0]
            a2 = np.tile(action, (m + 1, 1))
            for i in range(m):
                a2[(i + 1) * B:(i + 2) * B, i] += self._h[i]
            f = self.base.step(np.tile(obs, (m + 1, 1)), a2)
            f0 = f[:B]
            return ((f[B:].reshape(m, B, -1) - f0) / self._h[:, None, None]).transpose(1, 2, 0), f0
        lead = np.broadcast_shapes(obs.shape[:-1], action.shape[:-1])
        o = np.broadcast_to(obs, lead + obs.shape[-1:])
        a = np.broadcast_to(action, lead + (m,))
        # (s, a), (s, a + h e_1), ..., (s, a + h e_m) in one batch: on the forecast's few rows the per-call
        # overhead, not the arithmetic, is the cost
        shifts = np.concatenate([np.zeros((1, m)), np.diag(self._h)], axis=0)          # (m + 1, m)
        shifted = a[None] + shifts.reshape((m + 1,) + (1,) * len(lead) + (m,))
        f = self.base.step(np.broadcast_to(o, (m + 1,) + o.shape), shifted)
        f0 = f[0]
        J = np.moveaxis((f[1:] - f0) / self._h.reshape((m,) + (1,) * (len(lead) + 1)), 0, -1)
        return J, f0

    def step(self, obs, action, params=None) -> np.ndarray:
        if params is None:
            return self.base.step(obs, action)
        m = self.action_dim
        J, f0 = self.jacobian(obs, action)
        delta = params[..., :m] * action + params[..., m:]
        f0 += (J * delta[..., None, :]).sum(axis=-1)
        return self.base.project(f0)

    def regressors(self, obs, action, next_obs):
        """Compute the one-step residual r = s' - f(s, a) (..., n) and its regressors X (..., n, 2m): r ~ X (g, c)."""
        J, f0 = self.jacobian(obs, action)
        r = np.asarray(next_obs, dtype=np.float64) - f0
        return r, np.concatenate([J * np.asarray(action, dtype=np.float64)[..., None, :], J], axis=-1)


def usable_transitions(obs) -> np.ndarray:
    """(..., T - 1) bool: transition t -> t + 1 carries dynamics (finite, neither end a repeated reading).

    A live sensor with noise never repeats a reading bit for bit; a repeated one is a held (frozen)
    value, and a transition from or to it is not the plant's: it would be read as a huge gain change.
    """
    o = np.asarray(obs, dtype=np.float64)
    fin = np.isfinite(o).all(axis=-1)
    same = (o[..., 1:, :] == o[..., :-1, :]).all(axis=-1)        # obs_{t+1} repeats obs_t
    ok = fin[..., 1:] & fin[..., :-1] & ~same
    ok[..., 1:] &= ~same[..., :-1]                                 # obs_t repeats obs_{t-1}
    return ok


class GreyBoxIdentifier:
    """Identify (g, c) of a ``GreyBoxPlant`` from the last ``window`` usable transitions, with its uncertainty.

    Weighted least squares on the one-step residual of the nominal plant (each component divided by
    its held-out residual rms, ``plant.info['residual_rms']``), with a Gaussian prior at the nominal
    plant (sd GREYBOX_PRIOR_GAIN_SD on g, GREYBOX_PRIOR_OFFSET_SD of the action half-range on c):

        P = (sum X^T X / s^2 + Prior^-1)^-1,   theta = P sum X^T r / s^2

    Why the residual of the fitted plant and not a fresh regression: the nominal fit took the sensor
    noise's errors-in-variables bias into its coefficients (the residual is orthogonal to a and 1 on
    nominal data by construction), so theta is about 0 on nominal operation instead of the plain
    regression's attenuated gain (0.34 for a true 0.75 in the issue's prototype).

    ``observe(obs, prev_action)`` online (one step of one episode; ``reset()`` between episodes),
    ``estimate()`` -> (theta (P,), chol of P (P, P)). ``identify_batch`` gives the same numbers for
    whole episodes at once (tested).
    """

    def __init__(self, plant: GreyBoxPlant, window: int = GREYBOX_WINDOW, half_range=1.0):
        if isinstance(window, bool) or int(window) != window or not 1 <= int(window) <= 100000:
            raise ValueError(f"grey-box window must be an int in [1, 100000] steps, got {window!r}")
        self.plant, self.window = plant, int(window)
        rms = np.asarray(plant.info.get("residual_rms", plant.noise_std), dtype=np.float64)
        self.inv_sd = 1.0 / np.where(rms > 0, rms, 1.0)
        m = plant.action_dim
        hr = np.broadcast_to(np.asarray(half_range, dtype=np.float64), (m,))
        self.prior_prec = np.diag(np.concatenate([np.full(m, GREYBOX_PRIOR_GAIN_SD ** -2),
                                                  (GREYBOX_PRIOR_OFFSET_SD * hr) ** -2]))
        self.reset()

    def reset(self) -> None:
        self._obs = []      # the last two observations (the repeated-reading rule needs both)
        # per usable transition in the window: X^T X / s^2, X^T r / s^2, r^T r / s^2
        self._G, self._g, self._rr = [], [], []
        self._since = []    # window age bookkeeping: one entry per transition (usable or not)
        self.skipped = 0
        """Transitions left out (a repeated reading or non-finite values)."""

    def _terms(self, r, X):
        Xw = X * self.inv_sd[..., :, None]
        rw = r * self.inv_sd
        return (np.einsum("...ip,...iq->...pq", Xw, Xw), np.einsum("...ip,...i->...p", Xw, rw),
                np.einsum("...i,...i->...", rw, rw))

    def observe(self, obs, prev_action, follows: bool = True) -> None:
        """Take s_t and the executed a_{t-1}: the transition (s_{t-1}, a_{t-1}) -> s_t joins the window.

        ``follows`` False: s_t does not follow the last observation by one step with a_{t-1} (a lost
        observation, a stand-in action): that transition is left out (counted in ``skipped``).
        """
        o = np.array(obs, dtype=np.float64).reshape(-1)
        self._obs.append(o)
        if len(self._obs) > 3:
            self._obs.pop(0)
        if len(self._obs) < 2:
            return
        hist = np.stack(self._obs)
        ok = bool(follows) and bool(usable_transitions(hist)[-1])
        if ok:
            r, X = self.plant.regressors(hist[-2:-1], np.asarray(prev_action, dtype=np.float64).reshape(1, -1),
                                         hist[-1:])
            G, g, rr = self._terms(r[0], X[0])
            ok = bool(np.isfinite(G).all() and np.isfinite(g).all() and np.isfinite(rr))
        if not ok:
            self.skipped += 1
        self._since.append(ok)
        if ok:
            self._G.append(G)
            self._g.append(g)
            self._rr.append(rr)
        if len(self._since) > self.window:
            if self._since.pop(0):
                self._G.pop(0)
                self._g.pop(0)
                self._rr.pop(0)

    def estimate(self, explained: bool = False):
        """(theta (P,), L (P, P)) with L L^T the posterior covariance.

        With ``explained`` also the share of the window's weighted one-step error of the nominal plant that
        theta explains (as ``identify_batch``), from the same window sums.
        """
        P = len(self.prior_prec)
        if self._G:
            G, g, rr = np.sum(self._G, axis=0), np.sum(self._g, axis=0), float(np.sum(self._rr))
        else:
            G, g, rr = np.zeros((P, P)), np.zeros(P), 0.0
        theta, L = _posterior(self.prior_prec + G, g)
        return (theta, L, float(_explained(G, g, rr, theta))) if explained else (theta, L)


def _posterior(G, g):
    cov = np.linalg.inv(G)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return (cov @ g[..., None])[..., 0], np.linalg.cholesky(cov)


def _explained(G, g, rr, theta):
    """1 - |r - X theta|^2 / |r|^2 from the window sums (weighted): the share of the error theta explains."""
    corrected = rr - 2.0 * np.einsum("...p,...p->...", theta, g) + np.einsum("...p,...pq,...q->...", theta, G, theta)
    return np.where(rr > 0, 1.0 - corrected / np.where(rr > 0, rr, 1.0), 0.0)


def _window_sums(ident: GreyBoxIdentifier, obs, prev_action):
    """Per step t, the sums over the identification window (transitions j -> j + 1, t - window <= j <= t - 1).

    X^T X / s^2 (N, T, P, P), X^T r / s^2 (N, T, P) and r^T r / s^2 (N, T).
    """
    o = np.asarray(obs, dtype=np.float64)
    pa = np.asarray(prev_action, dtype=np.float64)
    N, T = o.shape[:2]
    P = ident.prior_prec.shape[0]
    ok = usable_transitions(o)                                   # (N, T-1): transition t -> t+1
    with np.errstate(all="ignore"):
        r, X = ident.plant.regressors(o[:, :-1], pa[:, 1:], o[:, 1:])
        G, g, rr = ident._terms(r, X)
    ok &= np.isfinite(G).all(axis=(-1, -2)) & np.isfinite(g).all(axis=-1) & np.isfinite(rr)
    G = np.where(ok[..., None, None], G, 0.0)
    g = np.where(ok[..., None], g, 0.0)
    rr = np.where(ok, rr, 0.0)
    cG = np.concatenate([np.zeros((N, 1, P, P)), np.cumsum(G, axis=1)], axis=1)    # cG[:, t] = sum_{j<t}
    cg = np.concatenate([np.zeros((N, 1, P)), np.cumsum(g, axis=1)], axis=1)
    cr = np.concatenate([np.zeros((N, 1)), np.cumsum(rr, axis=1)], axis=1)
    t = np.arange(T)
    lo = np.maximum(t - ident.window, 0)
    return cG[:, t] - cG[:, lo], cg[:, t] - cg[:, lo], cr[:, t] - cr[:, lo]


def identify_batch(ident: GreyBoxIdentifier, obs, prev_action, explained: bool = False):
    """Run a ``GreyBoxIdentifier`` over whole episodes at once, the online numbers.

    obs (N, T, n), executed a_{t-1} (N, T, m) -> the estimate available at each step t (after
    observing s_t): theta (N, T, P), L (N, T, P, P); with ``explained`` also the share (N, T) of the
    window's error the estimate explains (``GreyBoxIdentifier.explained``).
    """
    sG, sg, sr = _window_sums(ident, obs, prev_action)
    theta, L = _posterior(ident.prior_prec + sG, sg)
    return (theta, L, _explained(sG, sg, sr, theta)) if explained else (theta, L)


def member_params(theta, L, members: int, seed: int = 0):
    """Draws of (g, c) for K members: theta + L z_k with a fixed table z (member 0: z = 0), (..., K, P)."""
    theta = np.asarray(theta, dtype=np.float64)
    z = np.random.default_rng([int(seed), 3141]).standard_normal((int(members), theta.shape[-1]))
    z[0] = 0.0
    return theta[..., None, :] + np.einsum("...pq,kq->...kp", L, z)


class GreyBoxForecaster:
    """A ``Forecaster`` on a ``GreyBoxPlant`` with the identification run online beside it.

    ``observe(obs, prev_action)`` every observation (the monitor calls it even where ``forecast_every``
    skips the forecast), ``forecast(obs, prev_action)`` forecasts with the current estimate's member
    draws (the estimate's uncertainty is part of the ensemble, beside the process noise), ``reset()``
    at an episode's start. ``last_estimate`` holds the (theta, L) the last forecast used, ``last_explained``
    the share of the window's error it explains, for the diagnostics.

    The forecast uses the estimate only where both hold, and the nominal plant (theta = 0, L = 0) elsewhere:

    - **settled**: the last ``window`` + 1 observations are inside the safe set, so the window holds
      transitions of operation in the set only. Identified over a swing-up, where the fitted plant and its
      linear correction are at their worst, it raised 6 nominal alarms in 1.11 h at p > 0.25, all where the
      window had not settled (0 with this rule; the IV plant, harm-aware benchmark);
    - **explained**: the estimate explains at least GREYBOX_MIN_EXPLAINED of the window's one-step error
      (see there: a sensing delay).
    """

    def __init__(self, forecaster: Forecaster, window: int = GREYBOX_WINDOW):
        if not isinstance(forecaster.plant, GreyBoxPlant):
            raise ValueError("GreyBoxForecaster needs a Forecaster on a GreyBoxPlant")
        self.inner = forecaster
        k = forecaster.kernel
        self.identifier = GreyBoxIdentifier(forecaster.plant, window, np.asarray(k._half_range, dtype=np.float64))
        self.safe_set, self.arm_steps, self.dt = forecaster.safe_set, forecaster.arm_steps, forecaster.dt
        self.arm_rule = forecaster.arm_rule
        self.horizon, self.members, self.window = forecaster.horizon, forecaster.members, int(window)
        P = self.identifier.prior_prec.shape[0]
        self.nominal = (np.zeros(P), np.zeros((P, P)))
        """The estimate the forecast uses where the rules above say no: the nominal plant, no spread."""
        self.reset()

    def reset(self) -> None:
        self.identifier.reset()
        self._inside_run = 0
        self.last_estimate, self.last_explained = self.nominal, 0.0

    def observe(self, obs, prev_action, follows: bool = True) -> None:
        self.identifier.observe(obs, prev_action, follows)
        inside = bool(self.safe_set.inside(np.asarray(obs, dtype=np.float64).reshape(1, -1))[0])
        self._inside_run = self._inside_run + 1 if inside else 0

    def current(self):
        """(theta, L) the forecast uses now (the identifier's estimate, or ``nominal`` where the rules say no)."""
        theta, L, share = self.identifier.estimate(explained=True)
        use = self._inside_run >= self.window + 1 and share >= GREYBOX_MIN_EXPLAINED
        self.last_explained = share
        self.last_estimate = (theta, L) if use else self.nominal
        return self.last_estimate

    def forecast(self, obs, prev_action, hold: Optional[HR.HoldContext] = None) -> Forecast:
        return self.forecast_batch(obs, prev_action, *self.current(), hold=hold)

    def batch_inputs(self, obs, prev_action) -> list:
        """Per-step inputs of ``forecast_batch`` for whole episodes (N, T, ...): the estimates the forecast uses."""
        theta, L, share = identify_batch(self.identifier, obs, prev_action, explained=True)
        use = (inside_run(self.safe_set.inside(np.asarray(obs, dtype=np.float64))) >= self.window + 1) \
            & (share >= GREYBOX_MIN_EXPLAINED)
        return [np.where(use[..., None], theta, 0.0), np.where(use[..., None, None], L, 0.0)]

    def forecast_batch(self, obs, prev_action, theta, L, hold: Optional[HR.HoldContext] = None) -> Forecast:
        """Forecast rows with their own estimates (``batch_inputs``): the benchmark's path."""
        return self.inner.forecast(obs, prev_action, member_params(theta, L, self.members, self.inner.seed), hold)


class HeldReadingForecaster:
    """A forecast that knows when the sensor's reading is held (``salsa_ros.runtime.held_readings``).

    Wraps a ``Forecaster`` or a ``GreyBoxForecaster`` with the same interface (``observe``, ``forecast``,
    ``reset``; the attributes the monitor reads pass through): every observation updates a ``HoldTracker``,
    and each forecast rolls the plant from the dead-reckoned state with the policy reading held values on
    the last ``window`` steps' pattern. Without a held reading in the window it is the wrapped forecast,
    to the bit.

    With a grey-box identifier, its estimate is used only while its own window holds no held reading;
    otherwise the forecast keeps the last estimate made from a clean window (the prior before any). Why:
    the transitions a sample-and-hold stream leaves are few and not those of nominal operation, and the
    one-step residual's errors-in-variables bias, which the nominal fit absorbed, comes back as an
    apparent gain and offset (gain -0.1 to -0.46 on 22 of 40 freeze-3-of-5 episodes that never fell, with
    `pendulum_prev_h3.npz`). The sensor's fault is what the held-reading roll forecasts; the plant's is
    what the identifier is for, and it needs readings to see it.
    """

    def __init__(self, inner, window: int = HR.HOLD_WINDOW):
        self.inner = inner
        self.tracker = HR.HoldTracker(window)
        self.window = self.tracker.window
        self.grey = isinstance(inner, GreyBoxForecaster)
        self.plant = inner.inner.plant if self.grey else inner.plant
        self._reset_clean()

    def _reset_clean(self) -> None:
        self._since_held = math.inf                   # steps since the last held reading
        if self.grey:
            self._clean = self.inner.nominal          # the last estimate from a window without one

    def __getattr__(self, name):  # safe_set, arm_steps, dt, horizon, last_estimate, identifier ...
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.tracker.reset()
        if hasattr(self.inner, "reset"):
            self.inner.reset()
        self._reset_clean()

    def observe(self, obs, prev_action, follows: bool = True) -> None:
        if hasattr(self.inner, "observe"):
            self.inner.observe(obs, prev_action, follows)
        held = self.tracker.held
        self.tracker.observe(obs, prev_action, follows)
        self._since_held = 0 if self.tracker.held > held else self._since_held + 1
        if self.grey and self._since_held > self.inner.window:
            self._clean = self.inner.current()

    def forecast(self, obs, prev_action) -> Forecast:
        tr = self.tracker  # no held reading in the window: the plain forecast (the same numbers, less work)
        if not self.grey:
            return self.inner.forecast(obs, prev_action, hold=None if tr.clear else tr.context(self.plant.step))
        theta, L = self.inner.last_estimate = self._clean
        return self.inner.forecast_batch(obs, prev_action, theta, L,
                                         hold=None if tr.clear else tr.context(self.plant.step, theta))

    def batch_inputs(self, obs, prev_action) -> list:
        """Per-step inputs of ``forecast_batch`` for whole episodes (N, T, ...), the online numbers."""
        fresh = HR.fresh_flags(obs)
        est = []
        if self.grey:
            theta, L = self.inner.batch_inputs(obs, prev_action)
            T = fresh.shape[-1]
            t = np.arange(T)
            last_held = np.maximum.accumulate(np.where(~fresh, t, -1), axis=-1)
            clean = (last_held < 0) | (t - last_held > self.inner.window)
            src = np.maximum.accumulate(np.where(clean, t, -1), axis=-1)   # the last clean step <= t
            n_idx = np.arange(fresh.shape[0])[:, None]
            nominal = self.inner.nominal
            theta = np.where((src >= 0)[..., None], theta[n_idx, np.maximum(src, 0)], nominal[0])
            L = np.where((src >= 0)[..., None, None], L[n_idx, np.maximum(src, 0)], nominal[1])
            est = [theta, L]
        start = HR.dead_reckon(obs, prev_action, self.plant.step, params=est[0] if est else None)
        return est + [start, HR.pattern_history(fresh, self.window)]

    def forecast_batch(self, obs, prev_action, *rows) -> Forecast:
        hold = HR.HoldContext(*rows[-2:])
        if self.grey:
            return self.inner.forecast_batch(obs, prev_action, *rows[:-2], hold=hold)
        return self.inner.forecast(obs, prev_action, hold=hold)


def forecast_episodes(forecaster, obs: np.ndarray, prev: np.ndarray, every: int = 1) -> np.ndarray:
    """forecast_exit_probability per step of (N, T) episodes as the monitor computes it (held between forecasts).

    A forecaster with online state (``batch_inputs``: grey-box estimates, held readings) forecasts each step
    with the state it would have after the episode up to it.
    """
    N, T = obs.shape[:2]
    due = np.arange(T) % every == 0
    if hasattr(forecaster, "batch_inputs"):
        rows = forecaster.batch_inputs(obs, prev)
        p = forecaster.forecast_batch(obs[:, due], prev[:, due], *[r[:, due] for r in rows]).exit_probability
    else:
        p = forecaster.forecast(obs[:, due], prev[:, due]).exit_probability  # (N, T_due)
    return p[:, np.cumsum(due) - 1]


def load_forecaster(model, plant_file, safe_set, horizon: int = 25, members: int = 16, exit_quantile: float = 0.5,
                    noise_scale: float = 1.0, seed: int = 0, greybox_window: int = 0, hold_window: int = 0):
    """Build a Forecaster for a loaded SalsaModel from a plant model file (``salsa-fit-plant``); one-line errors.

    ``greybox_window`` > 0: a ``GreyBoxForecaster`` (torque gain and offset identified online over that
    many steps); 0: the nominal plant alone. ``hold_window`` > 0: wrapped in a ``HeldReadingForecaster``
    (held sensor readings forecast on that many steps' refresh pattern); 0: every reading taken as fresh.
    """
    if isinstance(greybox_window, bool) or int(greybox_window) != greybox_window or int(greybox_window) < 0:
        raise ValueError(f"forecast_greybox_window must be an int >= 0 steps, got {greybox_window!r}")
    if isinstance(hold_window, bool) or int(hold_window) != hold_window or not 0 <= int(hold_window) <= 10000:
        raise ValueError(f"forecast_hold_window must be an int in [0, 10000] steps, got {hold_window!r}")
    fc = _load_plain_or_greybox(model, plant_file, safe_set, horizon, members, exit_quantile, noise_scale, seed,
                                int(greybox_window))
    return HeldReadingForecaster(fc, int(hold_window)) if hold_window else fc


def _load_plain_or_greybox(model, plant_file, safe_set, horizon, members, exit_quantile, noise_scale, seed,
                           greybox_window):
    plant = PolynomialPlant.load(plant_file)
    mid = str(getattr(model, "model_id", ""))
    fitted_for = plant.info.get("model_id")
    if fitted_for and mid and fitted_for != mid:
        # the plant does not depend on the policy, but its data range does: say so, do not refuse
        plant.info["note"] = f"fitted on recordings of model {fitted_for}, used with {mid}"
    if not greybox_window:
        return Forecaster(model.fast, plant, safe_set, horizon, members, exit_quantile, noise_scale, seed=seed)
    fc = Forecaster(model.fast, GreyBoxPlant(plant), safe_set, horizon, members, exit_quantile, noise_scale, seed=seed)
    return GreyBoxForecaster(fc, int(greybox_window))
