# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Early-warning detectors over the monitor's stream (observations and executed actions).

Pure Python/numpy, no ROS: the offline benchmark (``salsa_ros.tools.ew_benchmark``) and
the monitor node (through ``make_detector``) run the same code.

Two layers
----------
``FeatureExtractor(model)`` turns the stream into per-step features. At step t
(when s_t arrives, before the controller's a_t) it knows s_t and the executed
actions up to a_{t-1}:

=============  ==================================================================
rho            rho(I + A_t)
rho_a          rho(A_t) (paper Algorithm 2)
max_imag       max |Im lambda(A_t)|
log_kreiss     log Kreiss constant of A_t where rho(A_t) < 1 (paper Sec. 3.5),
               held between evaluations (every ``kreiss_every`` steps), capped at
               KREISS_CAP where rho(A_t) >= 1 (K = inf there)
jac_rho        rho(d a_t / d a_{t-1}) at fixed s_t (action Jacobian)
gap            manifold gap ||Enc(Dec(z')) - z'||
residual       ||a_{t-1} - ahat_{t-1}||: executed minus predicted previous action
pred_diff      ||ahat_t - a_{t-1}||: the action change SALSA predicts before it happens
action_diff    ||a_{t-1} - a_{t-2}||: the paper's raw difference-norm baseline
action_norm    ||a_{t-1}||
state_*        environment state features (Pendulum: |theta|, |theta_dot|,
               |theta| + 0.1 |theta_dot|, theta * theta_dot)
=============  ==================================================================

``step(obs, prev_action)`` is the online form; ``batch(obs, prev_action)`` takes
(N, T, .) arrays and gives the same numbers (to rounding).

A detector maps the feature stream to a score per step; its alarm is
``score > threshold``. Persistence and trends are part of the score (a running
minimum over k steps is above the threshold exactly when k consecutive raw
scores are), so one threshold sweep calibrates every detector and AUROC is
computed on the same score that alarms. ``Detector.update(features) ->
DetectorStep(score, alarm)`` is the online form; ``Detector.run(features) ->
(scores, alarms)`` the batched one over (..., T) arrays, with the same results.
The persistence detector's online alarm is ``salsa_ros.runtime.risk.RiskFlag`` itself
(with hysteresis for clearing); it raises exactly when the batched score crosses.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable, NamedTuple, Sequence

import numpy as np

from salsa_ros.runtime.risk import RISK_ALARM, RISK_OK, RISK_WARN, RiskConfig, RiskFlag

DEFAULT_KREISS_EVERY = 40
"""Kreiss evaluations every this many steps, unless the calibration says otherwise (it must match the
calibration: the held log Kreiss value is a feature of the logistic detectors)."""

KREISS_CAP = 5.0
"""log Kreiss constant used where it is infinite (rho(A_t) >= 1) or above the cap (K ~ 150)."""

STABILITY_FEATURES = ("rho", "rho_a", "max_imag", "jac_rho", "gap")
"""The stability channel: what the latent propagator and the action Jacobian say (no comparison with the plant)."""
MISMATCH_FEATURES = ("residual",)
"""The command/execution mismatch channel: executed minus predicted action, an actuator check. It is 0 on every
nominal step, so it alarms at once on any actuator fault; it says nothing about the policy's stability."""
SALSA_FEATURES = STABILITY_FEATURES + MISMATCH_FEATURES + ("pred_diff",)
"""The combined SALSA detector: stability + mismatch + the predicted action change."""
BASELINE_FEATURES = ("action_diff", "action_norm")
OFFLINE_ONLY_FEATURES = ("log_kreiss",)
"""Features the monitor does not compute per step (a Kreiss constant costs milliseconds): benchmark only."""


# =========================================================================================================
# features
# =========================================================================================================
def step_quantities(fast, obs: np.ndarray, prev: np.ndarray, step=None) -> dict:
    """rho, rho_a, max_imag, jac_rho, gap, predicted action and A of (obs, prev), batched over B rows.

    One pass of the kernel (``salsa_ros.runtime.kernel.Kernel.evaluate``), or ``step``
    when the caller already has it (the monitor passes its own pass: nothing is
    recomputed).
    """
    if step is None:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1, fast.n)
        prev = np.asarray(prev, dtype=np.float64).reshape(-1, fast.m)
        step = fast.evaluate(obs, prev, diagnostics=True)
    return {"A": step.A, "rho": step.spectral_radius, "rho_a": step.spectral_radius_a, "max_imag": step.max_imag,
            "jac_rho": step.action_spectral_radius, "gap": step.manifold_gap, "pred_action": step.action}


def log_kreiss(A: np.ndarray, rho_a: float) -> float:
    """Return the log Kreiss constant of A_t, capped at KREISS_CAP; KREISS_CAP where rho(A_t) >= 1.

    Benchmark only.
    """
    if not rho_a < 1.0:
        return KREISS_CAP
    try:
        from salsa_ros.runtime.stability.kreiss import kreiss_constant
        k = float(kreiss_constant(A))
    except Exception:  # noqa: BLE001 - a numerical failure must not stop a detector
        return math.nan
    return KREISS_CAP if not math.isfinite(k) else min(math.log(max(k, 1.0)), KREISS_CAP)


RESIDUAL_FLOOR = 1e-9
"""Residuals below this are rounding (batched vs single-row BLAS) and read as 0."""


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a short vector (np.linalg.norm costs a few microseconds of dispatch per call)."""
    return math.sqrt(float(v @ v))


def _floor(x):
    return np.where(np.asarray(x) < RESIDUAL_FLOOR, 0.0, x) if np.ndim(x) else (0.0 if x < RESIDUAL_FLOOR else x)


def pendulum_state_features(obs: np.ndarray) -> dict:
    """State-only features for the state logistic detectors.

    |theta|, |theta_dot|, the score, and theta * theta_dot (positive when moving away from upright).
    """
    o = np.asarray(obs, dtype=np.float64)
    th = np.arctan2(o[..., 1], o[..., 0])
    return {"abs_theta": np.abs(th), "abs_thdot": np.abs(o[..., 2]),
            "state_score": np.abs(th) + 0.1 * np.abs(o[..., 2]), "away": th * o[..., 2]}


def lander_state_features(obs: np.ndarray) -> dict:
    """State features for the lander.

    |angle|, descent speed max(0, -vy), |vx|, height y, |angular velocity|, and the state score
    |angle| + max(0, -vy).
    """
    o = np.asarray(obs, dtype=np.float64)
    return {"abs_angle": np.abs(o[..., 4]), "descent": np.maximum(0.0, -o[..., 3]), "abs_vx": np.abs(o[..., 2]),
            "height": o[..., 1], "abs_angvel": np.abs(o[..., 5]),
            "state_score": np.abs(o[..., 4]) + np.maximum(0.0, -o[..., 3])}


def cartpole_state_features(obs: np.ndarray) -> dict:
    """State features for the cart-pole.

    |x|, |x_dot|, |theta|, |theta_dot|, the state score |theta| / 12 deg + |x| / 2.4 m (the distance to
    CartPole's termination, each limit 1), and theta * theta_dot (positive when falling further).
    """
    o = np.asarray(obs, dtype=np.float64)
    return {"abs_x": np.abs(o[..., 0]), "abs_xdot": np.abs(o[..., 1]), "abs_theta": np.abs(o[..., 2]),
            "abs_thdot": np.abs(o[..., 3]),
            "state_score": np.abs(o[..., 2]) / (12 * 2 * math.pi / 360) + np.abs(o[..., 0]) / 2.4,
            "away": o[..., 2] * o[..., 3]}


def _state_features_for(env: str) -> Callable[[np.ndarray], dict]:
    if env == "pendulum":
        return pendulum_state_features
    if env == "lander":
        return lander_state_features
    if env == "cartpole":
        return cartpole_state_features
    return lambda obs: {}


class FeatureExtractor:
    """Per-step features of the monitor's stream (see the module docstring).

    Parameters
    ----------
    model : SalsaModel
    env : str
        Which state features to add ('pendulum' or '' for none).
    kreiss_every : int
        Evaluate the Kreiss constant every this many steps of an episode
        (held in between; 0: never, the feature is NaN -> treated as 0).

    """

    def __init__(self, model, env: str = "pendulum", kreiss_every: int = 10, raw_obs: bool = False):
        self.fast = model.fast
        self.raw_obs = bool(raw_obs)  # obs_0 .. obs_{n-1}: s_t itself, for the environment-free detectors
        self.reset_action = np.asarray(model.reset_action, dtype=np.float64)
        self.env = env
        self._state = _state_features_for(env)
        if isinstance(kreiss_every, bool) or int(kreiss_every) < 0:
            raise ValueError(f"kreiss_every must be an int >= 0, got {kreiss_every!r}")
        self.kreiss_every = int(kreiss_every)
        self.reset()

    def reset(self) -> None:
        """Start of an episode."""
        self._t = 0
        self._pred_prev = None  # ahat_{t-1}
        self._a_prev2 = self.reset_action.copy()  # a_{t-2}
        self._kreiss = 0.0

    def step(self, obs, prev_action, kernel_step=None) -> dict:
        """Features at step t from s_t and the executed a_{t-1} (online form).

        ``kernel_step``: the kernel's pass for (s_t, a_{t-1}) with batch one, if
        the caller has it (the monitor does), so nothing is computed twice.
        """
        obs = np.asarray(obs, dtype=np.float64)
        prev = np.asarray(prev_action, dtype=np.float64)
        q = step_quantities(self.fast, obs[None], prev[None], kernel_step)
        f = {k: float(q[k][0]) for k in ("rho", "rho_a", "max_imag", "jac_rho", "gap")}
        if self.kreiss_every and self._t % self.kreiss_every == 0:
            k = log_kreiss(q["A"][0], f["rho_a"])
            self._kreiss = 0.0 if math.isnan(k) else k
        f["log_kreiss"] = self._kreiss
        pred = q["pred_action"][0]
        f["residual"] = 0.0 if self._pred_prev is None else _floor(_norm(prev - self._pred_prev))
        f["pred_diff"] = _norm(pred - prev)
        f["action_diff"] = 0.0 if self._t == 0 else _norm(prev - self._a_prev2)
        f["action_norm"] = _norm(prev)
        for k, v in self._state(obs).items():
            f["state_" + k] = float(v)
        if self.raw_obs:
            for i, v in enumerate(obs.tolist()):
                f[f"obs_{i}"] = v
        self._pred_prev = pred
        self._a_prev2 = prev
        self._t += 1
        return f

    def batch(self, obs, prev_action, chunk: int = 50000, kreiss_from=None) -> dict:
        """Features of whole episodes: obs (N, T, n), prev_action (N, T, m) -> dict of (N, T).

        ``kreiss_from`` (N,), optional: skip the (costly) Kreiss evaluations of an
        episode whose held value would only cover steps before this one (they read
        0 there instead); from that step on the values equal the online ones.
        Episodes with kreiss_from < 0 get no Kreiss evaluations at all.
        """
        obs = np.asarray(obs, dtype=np.float64)
        prev = np.asarray(prev_action, dtype=np.float64)
        if obs.ndim == 2:
            return {k: v[0] for k, v in self.batch(obs[None], prev[None], chunk).items()}
        N, T = obs.shape[:2]
        flat_o, flat_p = obs.reshape(N * T, -1), prev.reshape(N * T, -1)
        parts = [step_quantities(self.fast, flat_o[i:i + chunk], flat_p[i:i + chunk])
                 for i in range(0, N * T, chunk)]
        q = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        f = {k: q[k].reshape(N, T) for k in ("rho", "rho_a", "max_imag", "jac_rho", "gap")}
        pred = q["pred_action"].reshape(N, T, -1)
        A = q["A"].reshape(N, T, self.fast.h, self.fast.h)
        lk = np.zeros((N, T))
        if self.kreiss_every:
            kf = np.zeros(N, int) if kreiss_from is None else np.asarray(kreiss_from)
            for t in range(0, T, self.kreiss_every):
                todo = np.flatnonzero((kf >= 0) & (t + self.kreiss_every > kf))
                vals = np.array([log_kreiss(A[i, t], f["rho_a"][i, t]) for i in todo])
                if todo.size:
                    lk[todo, t:t + self.kreiss_every] = np.where(np.isnan(vals), 0.0, vals)[:, None]
        f["log_kreiss"] = lk
        res = np.zeros((N, T))
        res[:, 1:] = np.linalg.norm(prev[:, 1:] - pred[:, :-1], axis=-1)
        f["residual"] = _floor(res)
        f["pred_diff"] = np.linalg.norm(pred - prev, axis=-1)
        ad = np.zeros((N, T))
        ad[:, 1:] = np.linalg.norm(prev[:, 1:] - prev[:, :-1], axis=-1)
        f["action_diff"] = ad
        f["action_norm"] = np.linalg.norm(prev, axis=-1)
        for k, v in self._state(obs).items():
            f["state_" + k] = v
        if self.raw_obs:
            for i in range(obs.shape[-1]):
                f[f"obs_{i}"] = obs[..., i]
        return f


# =========================================================================================================
# causal window operations (batched over leading dims, time last)
# =========================================================================================================
def running_min(x: np.ndarray, k: int) -> np.ndarray:
    """min(x[t-k+1..t]) with the window truncated at the start (causal)."""
    x = np.asarray(x, dtype=np.float64)
    out = x.copy()
    for j in range(1, k):
        out[..., j:] = np.minimum(out[..., j:], x[..., :-j])
    return out


def running_max(x: np.ndarray, k: int) -> np.ndarray:
    return -running_min(-np.asarray(x, dtype=np.float64), k)


def rising_trend(x: np.ndarray, k: int) -> np.ndarray:
    """x_t - x_{t-k} if x rose at each of the last k steps, else 0 (0 for t < k)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.zeros_like(x)
    if x.shape[-1] <= k:
        return out
    d = np.diff(x, axis=-1)  # d[t-1] = x_t - x_{t-1}
    rising = running_min(d, k) > 0  # rising[t-1]: last k diffs positive (valid from index k-1)
    rise = x[..., k:] - x[..., :-k]
    out[..., k:] = np.where(rising[..., k - 1:], rise, 0.0)
    return out


# =========================================================================================================
# detectors
# =========================================================================================================
class DetectorStep(NamedTuple):
    score: float
    alarm: bool


class Detector:
    """A score per step and an alarm ``score > threshold``.

    Subclasses implement ``score_batch(features) -> (..., T)`` (causal) and
    ``window`` (how many past steps a score depends on). ``update`` is the
    online form: it keeps the last ``window`` feature rows and scores them with
    the same function, so online and offline agree by construction;
    ``PersistenceDetector`` overrides it with ``RiskFlag``.
    """

    name = "detector"
    needs: tuple = ()
    window = 1

    def __init__(self, threshold: float = math.inf):
        self.threshold = float(threshold)
        self.reset()

    def reset(self) -> None:
        self._hist: deque = deque(maxlen=self.window)
        self.alarm = False

    def score_batch(self, f: dict) -> np.ndarray:
        raise NotImplementedError

    def run(self, f: dict) -> tuple[np.ndarray, np.ndarray]:
        """(scores, alarms) over (..., T) feature arrays (each row one episode from its start)."""
        s = self.score_batch(f)
        return s, s > self.threshold

    def update(self, f: dict) -> DetectorStep:
        """Feed one step's features (a dict of floats); returns this step's score and alarm."""
        self._hist.append({k: f[k] for k in self.needs})
        arr = {k: np.array([h[k] for h in self._hist], dtype=np.float64) for k in self.needs}
        s = float(self.score_batch(arr)[-1])
        self.alarm = s > self.threshold
        return DetectorStep(s, self.alarm)

    def params(self) -> dict:
        return {"threshold": self.threshold}


class FeatureThreshold(Detector):
    """Threshold on one feature (rho, rho_a, jac_rho, gap, residual, action_diff, ...)."""

    def __init__(self, feature: str, name: str | None = None, threshold: float = math.inf):
        self.feature = feature
        self.name = name or feature
        self.needs = (feature,)
        super().__init__(threshold)

    def score_batch(self, f):
        return np.asarray(f[self.feature], dtype=np.float64)


class PersistenceDetector(Detector):
    """A feature above the threshold for k consecutive steps, cleared with hysteresis (RiskFlag).

    Offline score: running minimum over k steps (> threshold iff the last k raw
    values are). Online: ``RiskFlag(raise_threshold=threshold, raise_steps=k,
    clear_threshold=threshold - clear_margin, clear_steps)``; its flag is the
    alarm, so after raising it stays on until the score has been below the
    clear threshold for clear_steps steps (the offline alarm is the raise
    condition only; both raise at the same step).
    """

    def __init__(self, feature: str = "rho", k: int = 3, threshold: float = math.inf,
                 clear_margin: float = 0.0, clear_steps: int = 5, name: str | None = None):
        self.feature, self.k = feature, int(k)
        self.clear_margin, self.clear_steps = float(clear_margin), int(clear_steps)
        self.name = name or f"{feature}_persistence"
        self.needs = (feature,)
        self.window = self.k
        super().__init__(threshold)

    def reset(self):
        super().reset()
        self._flag = RiskFlag(self.risk_config())

    def risk_config(self) -> RiskConfig:
        thr = self.threshold if math.isfinite(self.threshold) else 1e300
        return RiskConfig(raise_threshold=thr, clear_threshold=thr - self.clear_margin,
                          raise_steps=self.k, clear_steps=self.clear_steps)

    def score_batch(self, f):
        return running_min(f[self.feature], self.k)

    def update(self, f):
        self._hist.append(float(f[self.feature]))
        s = min(self._hist)
        self.alarm = self._flag.update(float(f[self.feature]))
        return DetectorStep(s, self.alarm)

    def params(self):
        return {"threshold": self.threshold, "k": self.k, "feature": self.feature,
                "clear_threshold": self.threshold - self.clear_margin, "clear_steps": self.clear_steps}


class TrendDetector(Detector):
    """Detect rho rising for k consecutive steps.

    Rising: towards the rho = 1 boundary from below (distance shrinking) or further above it
    (excursion growing). Score: the rise over those k steps.
    """

    def __init__(self, feature: str = "rho", k: int = 3, threshold: float = math.inf, name: str | None = None):
        self.feature, self.k = feature, int(k)
        self.name = name or f"{feature}_trend"
        self.needs = (feature,)
        self.window = self.k + 1
        super().__init__(threshold)

    def score_batch(self, f):
        return rising_trend(f[self.feature], self.k)

    def params(self):
        return {"threshold": self.threshold, "k": self.k, "feature": self.feature}


_LOG_SCALED = frozenset(("gap", "residual", "pred_diff", "action_diff", "action_norm", "jac_rho", "max_imag",
                         "state_abs_thdot"))


def _transform(name: str, x: np.ndarray) -> np.ndarray:
    """Heavy-tailed features on a log scale before standardising."""
    if name in _LOG_SCALED:
        return np.log1p(np.abs(x) * 10.0)
    return np.asarray(x, dtype=np.float64)


def _transform_scalar(name: str, x: float) -> float:
    """``_transform(name, nan_to_num(x))`` for one float."""
    x = float(x)
    if x != x:
        x = 0.0
    elif math.isinf(x):
        x = math.copysign(np.finfo(np.float64).max, x)
    return math.log1p(abs(x) * 10.0) if name in _LOG_SCALED else x


class LogisticDetector(Detector):
    """Logistic combination of features and their running maxima over ``max_window`` steps.

    Fitted by ``fit`` on calibration episodes only (L2-regularised, class-balanced
    log loss). The score is the linear predictor (the log-odds), monotone in the
    probability, so thresholds and AUROC are unaffected by the link.
    """

    def __init__(self, features: Sequence[str], name: str, max_window: int = 10,
                 threshold: float = math.inf, coef=None, mean=None, scale=None, intercept: float = 0.0):
        self.features = tuple(features)
        self.name = name
        self.needs = self.features
        self.max_window = int(max_window)
        self.window = self.max_window
        self.coef = None if coef is None else np.asarray(coef, dtype=np.float64)
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.scale = None if scale is None else np.asarray(scale, dtype=np.float64)
        self.intercept = float(intercept)
        super().__init__(threshold)

    @property
    def columns(self) -> list[str]:
        return [*self.features, *(f"max{self.max_window}_{k}" for k in self.features)]

    def design(self, f: dict) -> np.ndarray:
        cols = []
        for k in self.features:
            x = _transform(k, np.nan_to_num(np.asarray(f[k], dtype=np.float64)))
            cols.append(x)
        for x in list(cols):
            cols.append(running_max(x, self.max_window))
        return np.stack(cols, axis=-1)

    def fit(self, f: dict, labels: np.ndarray, mask: np.ndarray, l2: float = 1e-2) -> "LogisticDetector":
        """Fit on the masked steps of (N, T) features; labels 1 = failure within the horizon."""
        from scipy.optimize import minimize
        X = self.design(f)[mask]
        y = np.asarray(labels, dtype=np.float64)[mask]
        self.mean = X.mean(0) if len(X) else np.zeros(X.shape[1])
        self.scale = (X.std(0) if len(X) else np.ones(X.shape[1])) + 1e-9
        if len(y) == 0 or y.min() == y.max():  # nothing to learn: a constant score (never alarms)
            self.coef, self.intercept = np.zeros(X.shape[1]), 0.0
            return self
        Z = (X - self.mean) / self.scale
        w_pos = 0.5 / y.mean()
        w_neg = 0.5 / (1.0 - y.mean())
        sw = np.where(y > 0, w_pos, w_neg) / len(y)

        def loss(w):
            eta = Z @ w[1:] + w[0]
            p = 1.0 / (1.0 + np.exp(-eta))
            ll = np.logaddexp(0.0, eta) - y * eta
            g = Z.T @ (sw * (p - y))
            return float(sw @ ll + 0.5 * l2 * w[1:] @ w[1:]), np.concatenate([[np.sum(sw * (p - y))], g + l2 * w[1:]])

        r = minimize(loss, np.zeros(Z.shape[1] + 1), jac=True, method="L-BFGS-B", options={"maxiter": 500})
        self.intercept, self.coef = float(r.x[0]), r.x[1:]
        return self

    def score_batch(self, f):
        if self.coef is None:
            raise RuntimeError(f"detector {self.name!r} is not fitted")
        return ((self.design(f) - self.mean) / self.scale) @ self.coef + self.intercept

    def reset(self) -> None:
        super().reset()
        self._rows: deque = deque(maxlen=self.max_window)
        self._w = None

    def update(self, f: dict) -> DetectorStep:
        """Online score: the same design row as ``score_batch``, in plain Python floats.

        The row holds running maxima over the last ``max_window`` rows. Plain floats because a dozen
        features cost less so than as arrays.
        """
        if self.coef is None:
            raise RuntimeError(f"detector {self.name!r} is not fitted")
        if self._w is None:  # score = row . (coef / scale) + (intercept - mean . coef / scale)
            w = self.coef / self.scale
            self._w = [float(v) for v in w]
            self._b = float(self.intercept - self.mean @ w)
        x = [_transform_scalar(k, f[k]) for k in self.features]
        rows = self._rows
        rows.append(x)
        row = x + ([max(c) for c in zip(*rows)] if len(rows) > 1 else x)
        s = self._b + math.fsum(a * b for a, b in zip(row, self._w))
        self.alarm = s > self.threshold
        return DetectorStep(s, self.alarm)

    def params(self):
        return {"threshold": self.threshold, "features": list(self.features), "max_window": self.max_window,
                "columns": self.columns,
                "coef": None if self.coef is None else [float(c) for c in self.coef],
                "mean": None if self.mean is None else [float(c) for c in self.mean],
                "scale": None if self.scale is None else [float(c) for c in self.scale],
                "intercept": self.intercept}


class HistoryLogisticDetector(LogisticDetector):
    """A supervised state baseline that is not crippled.

    Logistic on the features at t, t-1, t-2 and all products of pairs of the current ones (a quadratic
    surface, e.g. energy-like in theta, theta_dot). ``max_window`` is the number of steps seen (3).
    """

    update = Detector.update  # the generic windowed update: score_batch on the last max_window rows

    def design(self, f: dict) -> np.ndarray:
        cur = [_transform(k, np.nan_to_num(np.asarray(f[k], dtype=np.float64))) for k in self.features]
        cols = list(cur)
        for lag in range(1, self.max_window):
            for x in cur:
                y = np.empty_like(x)
                y[..., lag:] = x[..., :-lag]
                y[..., :lag] = x[..., :1]  # at the episode start the first value stands in for the past
                cols.append(y)
        for i in range(len(cur)):
            for j in range(i, len(cur)):
                cols.append(cur[i] * cur[j])
        return np.stack(cols, axis=-1)

    @property
    def columns(self) -> list[str]:
        names = list(self.features)
        names += [f"{k}[t-{lag}]" for lag in range(1, self.max_window) for k in self.features]
        names += [f"{a}*{b}" for i, a in enumerate(self.features) for b in self.features[i:]]
        return names


class NoveltyDetector(Detector):
    """Label-free state novelty: Mahalanobis distance of the state features to those of nominal operation.

    Nominal: calibration operation (fitted on nominal calibration steps only, no failure labels).
    """

    def __init__(self, features: Sequence[str], name: str, threshold: float = math.inf, mean=None, prec=None):
        self.features = tuple(features)
        self.name = name
        self.needs = self.features
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.prec = None if prec is None else np.asarray(prec, dtype=np.float64)
        super().__init__(threshold)

    def fit_nominal(self, f: dict, mask: np.ndarray) -> "NoveltyDetector":
        X = np.stack([np.asarray(f[k], dtype=np.float64)[mask] for k in self.features], axis=-1)
        d = X.shape[1]
        if len(X) <= d:  # too little nominal operation to estimate a covariance: plain distance to its mean
            self.mean = X.mean(0) if len(X) else np.zeros(d)
            self.prec = np.eye(d)
            return self
        self.mean = X.mean(0)
        cov = np.cov(X, rowvar=False) + 1e-9 * np.eye(d)
        self.prec = np.linalg.inv(cov)
        return self

    def score_batch(self, f):
        if self.mean is None:
            raise RuntimeError(f"detector {self.name!r} is not fitted")
        d = np.stack([np.asarray(f[k], dtype=np.float64) for k in self.features], axis=-1) - self.mean
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", d, self.prec, d), 0.0))

    def params(self):
        return {"threshold": self.threshold, "features": list(self.features),
                "mean": None if self.mean is None else self.mean.tolist(),
                "prec": None if self.prec is None else self.prec.tolist()}


STATE_FEATURES = ("state_abs_theta", "state_abs_thdot", "state_state_score", "state_away")
LANDER_STATE_FEATURES = ("state_abs_angle", "state_descent", "state_abs_vx", "state_height", "state_abs_angvel",
                         "state_state_score")
CARTPOLE_STATE_FEATURES = ("state_abs_x", "state_abs_xdot", "state_abs_theta", "state_abs_thdot", "state_state_score",
                           "state_away")


def default_detectors(k_persist: int = 3, k_trend: int = 3, persist_feature: str = "rho",
                      env: str = "pendulum") -> list[Detector]:
    """Return the benchmark's detector set (logistic ones unfitted).

    ``rho_persistence`` is on rho(I + A_t), as the monitor's built-in detector of that name;
    ``rho_a_persistence`` on rho(A_t); ``persist_feature`` is the trend detector's signal.
    ``env`` picks the state features ('pendulum', 'lander' or 'cartpole').
    """
    state = {"lander": LANDER_STATE_FEATURES, "cartpole": CARTPOLE_STATE_FEATURES}.get(env, STATE_FEATURES)
    return [
        FeatureThreshold("rho", "rho"),
        FeatureThreshold("rho_a", "rho_a"),
        PersistenceDetector("rho", k_persist, name="rho_persistence"),
        PersistenceDetector("rho_a", k_persist, name="rho_a_persistence"),
        TrendDetector(persist_feature, k_trend, name="rho_trend"),
        FeatureThreshold("log_kreiss", "kreiss"),
        FeatureThreshold("jac_rho", "jac_rho"),
        FeatureThreshold("gap", "gap"),
        LogisticDetector(("jac_rho", "gap"), "jac_gap"),
        FeatureThreshold("residual", "residual"),
        LogisticDetector(STABILITY_FEATURES, "stability"),
        LogisticDetector(STABILITY_FEATURES + ("log_kreiss",), "stability_kreiss"),
        LogisticDetector(SALSA_FEATURES, "salsa"),
        LogisticDetector(tuple(k for k in SALSA_FEATURES if k != "pred_diff"), "salsa_no_pred"),
        FeatureThreshold("action_diff", "action_diff"),
        FeatureThreshold("action_norm", "action_norm"),
        FeatureThreshold("state_state_score", "state"),
        NoveltyDetector(state, "state_novelty"),
        LogisticDetector(state, "state_logistic"),
        HistoryLogisticDetector(state, "state_poly", max_window=3),
        HistoryLogisticDetector(state + STABILITY_FEATURES, "state_poly_stability", max_window=3),
        LogisticDetector(state + STABILITY_FEATURES, "state_stability"),
        LogisticDetector(state + SALSA_FEATURES, "state_salsa"),
    ]


DETECTORS = ("rho", "rho_a", "rho_persistence", "rho_a_persistence", "rho_trend", "kreiss", "jac_rho", "gap", "jac_gap",
             "stability", "stability_kreiss", "residual", "salsa", "salsa_no_pred", "action_diff", "action_norm",
             "state", "state_novelty", "state_logistic", "state_poly", "state_poly_stability", "state_stability",
             "state_salsa")

CHANNELS = {
    "stability": ("rho", "rho_a", "rho_persistence", "rho_a_persistence", "rho_trend", "kreiss", "jac_rho", "gap",
                  "jac_gap", "stability", "stability_kreiss"),
    "mismatch": ("residual",),
    "combined": ("salsa", "salsa_no_pred"),
    "action baseline": ("action_diff", "action_norm"),
    "state (label-free)": ("state", "state_novelty"),
    "state (supervised)": ("state_logistic", "state_poly"),
    "state + stability": ("state_stability", "state_poly_stability"),
    "state + combined": ("state_salsa",),
}
"""Which signal each detector reads, for every table that reports them (attribution)."""


def channel_of(name: str) -> str:
    for ch, names in CHANNELS.items():
        if name in names:
            return ch
    return "other"


def needs_offline_features(det: "Detector") -> list:
    """Features of ``det`` the monitor does not compute per step (see OFFLINE_ONLY_FEATURES)."""
    return [k for k in det.needs if k in OFFLINE_ONLY_FEATURES]


def detector_from_params(name: str, p: dict) -> Detector:
    """Rebuild a calibrated detector from its ``params()`` (as written to config/early_warning.yaml)."""
    if name in LABEL_FREE_DETECTORS:  # fitted by salsa-calibrate (salsa_ros.tools.calibrate), defined below
        return DensityDetector.from_params(name, p)
    proto = {d.name: d for d in default_detectors(p.get("k", 3), p.get("k", 3), p.get("feature", "rho"))}
    if name not in proto:
        raise ValueError(f"unknown detector {name!r}; known: {list(DETECTORS)}")
    d = proto[name]
    thr = math.inf if p.get("threshold") is None else float(p["threshold"])  # YAML has no inf: null
    clear = thr if p.get("clear_threshold") is None else float(p["clear_threshold"])
    if isinstance(d, LogisticDetector):
        d = type(d)(p["features"], name, p["max_window"], thr, p["coef"], p["mean"], p["scale"], p["intercept"])
    elif isinstance(d, NoveltyDetector):
        d = NoveltyDetector(p["features"], name, thr, p["mean"], p["prec"])
    elif isinstance(d, PersistenceDetector):
        d = PersistenceDetector(p["feature"], p["k"], thr, 0.0 if math.isinf(thr) else thr - clear,
                                p.get("clear_steps", 5), name=name)
    else:
        d.threshold = thr
        d.reset()
    return d


# =========================================================================================================
# the monitor seam (salsa_ros.runtime.monitor_core.make_detector looks here)
# =========================================================================================================
class MonitorDetector:
    """A detector wired to ``monitor_core.StabilityMonitor``'s report stream.

    ``update(report)`` reads the report's s_t (``report.obs``) and a_{t-1}
    (``report.prev_action``), i.e. the same stream the benchmark simulates,
    computes the features and feeds the detector. Needs the model for the
    action Jacobian, gap and predicted action. The monitor's RiskConfig
    decides the flag: a persistence detector takes its threshold and windows
    from it; any other detector's score goes through a ``RiskFlag`` with it
    (raise above ``raise_threshold`` for ``raise_steps`` steps, clear below
    ``clear_threshold`` for ``clear_steps``), so the node's four risk parameters
    mean the same for every detector. Without a RiskConfig the detector's own
    per-step alarm is the flag. The monitor resets it at every episode start.
    """

    def __init__(self, detector: Detector, model, env: str = "pendulum"):
        offline = needs_offline_features(detector)
        if offline:
            raise ValueError(f"detector {detector.name!r} reads {offline}, which the monitor does not compute per "
                             f"step (a Kreiss constant takes milliseconds); it is for the offline benchmark only")
        self.detector = detector
        self.name = detector.name
        # state features only for detectors that read them (they cost a few microseconds per step)
        needs_state = any(k.startswith("state_") for k in detector.needs)
        self.features = FeatureExtractor(model, env=env if needs_state else "", kreiss_every=0,
                                         raw_obs=any(k.startswith("obs_") for k in detector.needs))
        self._flag = None  # the RiskFlag over a non-persistence detector's score (set by reconfigure)
        self._paired_before, self._last_tag = True, None
        self.unpaired_residuals = 0
        """Residuals not shown to the detector because a_{t-1} of this or the previous step was a stand-in."""

    def update(self, report) -> float:
        # Episode starts: the monitor calls reset() (StabilityMonitor._reset_prev), from step tags and
        # episode events alike, so this detector keeps no episode bookkeeping of its own.
        f = self.features.step(report.obs, report.prev_action, getattr(report, "kernel", None))
        f["forecast_exit_probability"] = getattr(report, "forecast_exit_probability", math.nan)  # the danger channel
        paired = getattr(report, "paired", True)
        tag, last = getattr(report, "tag", None), self._last_tag
        follows = tag is None or last is None or (tag[0] == last[0] and tag[1] == last[1] + 1) or tag[1] == 0
        if not (paired and self._paired_before and follows):
            # a stand-in a_{t-1} (its action had not come), or the step before was never evaluated: this
            # residual compares the executed a_{t-1} with a prediction made from other inputs; it says nothing
            # about the actuator, so the detector does not see it
            f["residual"] = 0.0
            self.unpaired_residuals += 1
        self._paired_before, self._last_tag = paired, tag
        score = self.detector.update(f).score
        if self._flag is not None:
            self._flag.update(score)
        return score

    @property
    def at_risk(self) -> bool:
        return self._flag.at_risk if self._flag is not None else bool(self.detector.alarm)

    @property
    def level(self) -> int:
        if self._flag is not None:
            return self._flag.level
        if self.detector.alarm:
            return RISK_ALARM
        if isinstance(self.detector, PersistenceDetector) and self.detector._flag.level == RISK_WARN:
            return RISK_WARN
        return RISK_OK

    def reconfigure(self, config: RiskConfig) -> None:
        config.validate()
        if isinstance(self.detector, PersistenceDetector):
            d = self.detector
            d.threshold, d.k = config.raise_threshold, config.raise_steps
            d.clear_margin, d.clear_steps = config.raise_threshold - config.clear_threshold, config.clear_steps
            d.window = d.k
            d._hist = deque(d._hist, maxlen=d.k)
            d._flag.reconfigure(d.risk_config())
        else:
            self.detector.threshold = float(config.raise_threshold)
            if self._flag is None:
                self._flag = RiskFlag(config)
            else:
                self._flag.reconfigure(config)  # the flag's state is kept, as for a persistence detector

    def reset(self) -> None:
        self.features.reset()
        self.detector.reset()
        self._paired_before, self._last_tag = True, None
        if self._flag is not None:
            self._flag.reset()


def _shipped_config_file(name: str):
    """config/<name> of this package: in the source tree, else in an installed package's share/ directory."""
    from pathlib import Path
    src = Path(__file__).resolve().parents[2] / "config" / name  # salsa_ros/runtime/ -> repo
    if src.is_file():
        return src
    try:  # a colcon install: share/salsa_ros/config/<name>
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory("salsa_ros")) / "config" / name
        if share.is_file():
            return share
    except Exception:  # noqa: BLE001 - no ament index (pip install): fall through
        pass
    return src


def default_calibration_path():
    """config/early_warning.yaml: in the source tree, else in an installed package's share/ directory."""
    return _shipped_config_file("early_warning.yaml")


def resolve_calibration_path(path):
    """``path`` itself if it exists, else the shipped calibration file of that name (config/).

    The shipped parameter files name their calibration as ``config/<name>.yaml``, relative to the
    repository; from a colcon install (``ros2 run ... --params-file share/salsa_ros/config/...``, any
    working directory) that path does not exist, so a bare name or ``config/<name>`` falls back to the
    package's own config/ (model_file.shipped_fallback, as for model_file and forecast_plant).
    """
    from salsa_ros.runtime.model_file import shipped_fallback
    if not path:
        return default_calibration_path()
    return shipped_fallback(path, (".", "config"), _shipped_config_file)


CALIBRATION_VERSION = 1
"""Newest calibration-file schema this code reads (salsa-calibrate writes ``version``; docs/calibration.md)."""


def load_calibration_doc(path=None) -> dict:
    """Read the whole calibration document (model_id, version, detectors, ...); ValueError in one line if bad."""
    import yaml
    p = resolve_calibration_path(path)
    try:
        with open(p) as fh:
            doc = yaml.safe_load(fh) or {}
    except OSError as e:
        raise ValueError(f"cannot read detector calibration {p}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ValueError(f"detector calibration {p} is not valid YAML: {str(e).splitlines()[0]}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("detectors", {}), dict):
        raise ValueError(f"detector calibration {p} has no 'detectors' mapping (docs/calibration.md)")
    v = doc.get("version", 1)
    if not isinstance(v, int) or v > CALIBRATION_VERSION:
        raise ValueError(f"detector calibration {p} has schema version {v!r}; this salsa_ros reads up to "
                         f"{CALIBRATION_VERSION} (upgrade salsa_ros, or recalibrate with this one's salsa-calibrate)")
    return doc


def load_calibration(path=None, model_id: str | None = None) -> dict:
    """Load the calibrated detectors of a calibration file ({name: params}).

    With ``model_id``, refuse a file calibrated for another model: the fitted
    weights and thresholds are in that model's feature units and mean nothing
    for another one.
    """
    p = resolve_calibration_path(path)
    doc = load_calibration_doc(p)
    cal_id = doc.get("model_id")
    if model_id is not None and cal_id is not None and str(cal_id) != str(model_id):
        raise ValueError(f"detector calibration {p} was made for model {cal_id}, not {model_id}; "
                         f"recalibrate with `salsa-calibrate MODEL RECORDING... --out FILE` (docs/calibration.md)")
    return doc.get("detectors", {})


def make_detector(name: str, config: RiskConfig | None = None, model=None, calibration: dict | None = None,
                  env: str = "pendulum"):
    """Build a monitor detector by name (the seam ``monitor_core.make_detector`` calls).

    The calibration (``calibration``, else config/early_warning.yaml) supplies the
    fitted weights and windows; the monitor's RiskConfig supplies the threshold
    (``raise_threshold``; for persistence detectors also the clear threshold and
    the step counts), as the node's parameters describe. Without a RiskConfig the
    calibrated threshold is used. ``model`` is required (features need the networks).
    """
    if name not in MONITOR_DETECTORS:
        raise ValueError(f"unknown detector {name!r}; known: {list(MONITOR_DETECTORS)}")
    if model is None:
        raise ValueError(f"detector {name!r} needs the model (pass model=...; see salsa_ros.runtime.detectors)")
    cal = calibration
    if cal is None:
        try:
            cal = load_calibration()
        except (OSError, ImportError):
            cal = {}
    if name in cal:
        det = detector_from_params(name, cal[name])
    elif name in LABEL_FREE_DETECTORS:
        raise ValueError(f"detector {name!r} is fitted to the model's own nominal operation and has no built-in "
                         f"weights; make them with `salsa-calibrate MODEL RECORDING... --detector {name} --out FILE` "
                         f"and pass calibration_file")
    else:
        det = {d.name: d for d in default_detectors()}[name]
        if isinstance(det, (LogisticDetector, NoveltyDetector)):
            raise ValueError(f"detector {name!r} needs calibrated weights and none were found for it; make them from "
                             f"recordings with `salsa-calibrate MODEL RECORDING... --detector {name} --out FILE` "
                             f"and pass calibration_file")
    md = MonitorDetector(det, model, env=env)
    if config is not None:
        md.reconfigure(config)
    return md


# =========================================================================================================
# label-free detectors fitted from recordings of nominal operation (salsa_ros.tools.calibrate)
# =========================================================================================================
COMBINED_FEATURES = STABILITY_FEATURES + MISMATCH_FEATURES + ("pred_diff", "action_diff")
"""The monitor's per-step feature vector without the state: stability readouts, the command/execution residual
and the action changes (predicted and executed). The label-free combined score adds s_t itself (obs_*)."""
DENSITY_SCALE_FLOOR = 1e-3
"""Smallest robust scale of a (transformed) feature: a feature constant on nominal operation (the residual when the
monitor is fed the command) still gets a finite z-score, large for any departure."""
DENSITY_Z_CLIP = 1e3
"""|z| cap: one absurd value (a sensor glitch of 1e300) must not overflow the distance."""
DENSITY_RIDGE = 1e-2
"""Added to the covariance of the z-scores (in units of a robust variance): keeps it invertible when features
are collinear or constant on nominal operation."""


def obs_features(n: int) -> tuple:
    """Return the feature names of the raw observation s_t of dimension n (FeatureExtractor(raw_obs=True))."""
    return tuple(f"obs_{i}" for i in range(int(n)))


def running_mean(x: np.ndarray, k: int) -> np.ndarray:
    """mean(x[t-k+1..t]) with the window truncated at the start (causal), time last."""
    x = np.asarray(x, dtype=np.float64)
    c = np.cumsum(x, axis=-1)
    out = c.copy()
    out[..., k:] = c[..., k:] - c[..., :-k]
    n = np.minimum(np.arange(1, x.shape[-1] + 1), k)
    return out / n


class DensityDetector(Detector):
    """Label-free novelty: a Gaussian density of robustly standardised features, fitted on nominal operation only.

    Each feature is put on the log scale where it is heavy-tailed (``_transform``), centred on its nominal
    median and divided by its nominal robust scale ((q97.5 - q2.5) / 3.92, the standard deviation of a normal
    law, at least DENSITY_SCALE_FLOOR: robust to 2.5% of outlying steps in each tail, and wide enough for a
    multi-modal feature, where the IQR would be the scale of the main mode alone: cos(theta) is upright most of
    the time and swinging up the rest, and an IQR scale saturates every swing-up at DENSITY_Z_CLIP); the squared
    Mahalanobis distance d2_t of that z-vector to the nominal mean, under the nominal covariance (+ ridge),
    is averaged over the last ``window`` steps (evidence adds up over a sustained departure, one outlier is
    diluted), and the score is sqrt(mean d2 / d): about 1 on typical nominal steps whatever the dimension d.
    No failure examples and no environment-specific features are used: ``obs_novelty`` reads s_t alone
    (obs_0 .. obs_{n-1}), ``nominal_density`` the monitor's whole feature vector (COMBINED_FEATURES + s_t).
    """

    def __init__(self, features: Sequence[str], name: str, window: int = 1, threshold: float = math.inf,
                 center=None, scale=None, mean=None, prec=None):
        self.features = tuple(features)
        self.name = name
        self.needs = self.features
        if isinstance(window, bool) or int(window) < 1:
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        self.window = int(window)
        arr = lambda v: None if v is None else np.asarray(v, dtype=np.float64)  # noqa: E731
        self.center, self.scale, self.mean, self.prec = arr(center), arr(scale), arr(mean), arr(prec)
        d = len(self.features)
        for nm, v, shape in (("center", self.center, (d,)), ("scale", self.scale, (d,)), ("mean", self.mean, (d,)),
                             ("prec", self.prec, (d, d))):
            if v is not None and v.shape != shape:
                raise ValueError(f"detector {name!r}: {nm} must have shape {shape} for {d} features, got {v.shape}")
        super().__init__(threshold)

    @classmethod
    def from_params(cls, name: str, p: dict) -> "DensityDetector":
        for k in ("features", "window", "center", "scale", "mean", "prec"):
            if p.get(k) is None:
                raise ValueError(f"calibration of detector {name!r} lacks {k!r} (written by salsa-calibrate)")
        thr = math.inf if p.get("threshold") is None else float(p["threshold"])
        return cls(p["features"], name, int(p["window"]), thr, p["center"], p["scale"], p["mean"], p["prec"])

    def _z(self, f: dict) -> np.ndarray:
        X = np.stack([_transform(k, np.nan_to_num(np.asarray(f[k], dtype=np.float64))) for k in self.features], -1)
        return X if self.center is None else np.clip((X - self.center) / self.scale, -DENSITY_Z_CLIP, DENSITY_Z_CLIP)

    def fit_nominal(self, f: dict, mask: np.ndarray) -> "DensityDetector":
        """Fit centre, scale, mean and covariance on the masked steps of (..., T) nominal features."""
        self.center = self.scale = None
        X = self._z(f)[np.asarray(mask, bool)]
        d = len(self.features)
        if len(X) <= d:
            raise ValueError(f"detector {self.name!r}: {len(X)} nominal steps cannot fit {d} features")
        lo, q50, hi = np.percentile(X, [2.5, 50, 97.5], axis=0)
        self.center, self.scale = q50, np.maximum((hi - lo) / 3.92, DENSITY_SCALE_FLOOR)
        Z = np.clip((X - self.center) / self.scale, -DENSITY_Z_CLIP, DENSITY_Z_CLIP)
        self.mean = Z.mean(0)
        cov = np.atleast_2d(np.cov(Z, rowvar=False)) + DENSITY_RIDGE * np.eye(d)
        self.prec = np.linalg.inv(cov)
        self.reset()
        return self

    def _check_fitted(self) -> None:
        if self.prec is None:
            raise RuntimeError(f"detector {self.name!r} is not fitted")

    def d2_batch(self, f: dict) -> np.ndarray:
        """Squared Mahalanobis distance per step, (..., T)."""
        self._check_fitted()
        z = self._z(f) - self.mean
        return np.maximum(np.einsum("...i,ij,...j->...", z, self.prec, z), 0.0)

    def score_batch(self, f: dict) -> np.ndarray:
        return np.sqrt(running_mean(self.d2_batch(f), self.window) / len(self.features))

    def reset(self) -> None:
        super().reset()
        self._d2: deque = deque(maxlen=self.window)

    def update(self, f: dict) -> DetectorStep:
        """Online score: the same z-vector and window mean as ``score_batch``, one step at a time."""
        self._check_fitted()
        x = np.array([_transform_scalar(k, f[k]) for k in self.features])
        z = np.clip((x - self.center) / self.scale, -DENSITY_Z_CLIP, DENSITY_Z_CLIP) - self.mean
        self._d2.append(max(float(z @ self.prec @ z), 0.0))
        s = math.sqrt(math.fsum(self._d2) / len(self._d2) / len(self.features))
        self.alarm = s > self.threshold
        return DetectorStep(s, self.alarm)

    def params(self) -> dict:
        lst = lambda v: None if v is None else np.asarray(v).tolist()  # noqa: E731
        return {"threshold": self.threshold, "features": list(self.features), "window": self.window,
                "center": lst(self.center), "scale": lst(self.scale), "mean": lst(self.mean), "prec": lst(self.prec)}


def label_free_detector(name: str, obs_dim: int, window: int = 10, arm_steps: int | None = None,
                        arm: str = "inside") -> Detector:
    """Return an unfitted label-free detector by name, for a model with ``obs_dim`` observations.

    ``arm_steps`` and ``arm`` (danger only): the forecaster's, from its plant file, as the monitor takes them
    when the calibration file does not say; DANGER_ARM_STEPS where None (ARM_RULES).

    rho_persistence (rho(I + A_t) held for k steps), residual (||executed - predicted a_{t-1}||),
    obs_novelty (density of s_t, window 1), nominal_density (density of the whole feature vector, ``window``).
    """
    if name == "rho_persistence":
        return PersistenceDetector("rho", 3, name="rho_persistence")
    if name == "residual":
        return FeatureThreshold("residual", "residual")
    if name == "obs_novelty":
        return DensityDetector(obs_features(obs_dim), "obs_novelty", window=1)
    if name == "nominal_density":
        return DensityDetector(COMBINED_FEATURES + obs_features(obs_dim), "nominal_density", window=window)
    if name == "danger":  # defined below with the forecast; its score needs forecast_exit_probability
        return DangerDetector(math.inf, DANGER_ARM_STEPS if arm_steps is None else arm_steps, "danger", arm)
    if name == "danger_residual":  # its threshold t scales both channels: p > 0.5 t or residual > 1e-6 t
        return DangerResidualDetector(math.inf, arm_steps=DANGER_ARM_STEPS if arm_steps is None else arm_steps,
                                      arm=arm)
    raise ValueError(f"no label-free fit for detector {name!r}; label-free detectors: {list(CALIBRATABLE)}")


LABEL_FREE_DETECTORS = ("obs_novelty", "nominal_density")
"""Detectors that exist only as fitted by salsa-calibrate (no built-in weights)."""
CALIBRATABLE = ("rho_persistence", "residual") + LABEL_FREE_DETECTORS + ("danger", "danger_residual")
"""Detectors salsa-calibrate fits from recordings of nominal operation, without failure labels."""
MONITOR_DETECTORS = DETECTORS + LABEL_FREE_DETECTORS
"""Every detector the monitor can run: the benchmark's (DETECTORS) and the label-free ones fitted from recordings."""
CHANNELS["state (label-free)"] += ("obs_novelty",)
CHANNELS["label-free combined"] = ("nominal_density",)


# =========================================================================================================
# the danger channel (issue 27): the forecast against the safe set (salsa_ros.runtime.forecast)
# =========================================================================================================
DANGER_ARM_STEPS = 10
"""The danger detector scores 0 until s_t has been inside the safe set for this many consecutive steps
(0.5 s on Pendulum): a swing-up that passes through the set on its way is not yet in it. The default where
no calibration says otherwise; ``arm_steps_from_nominal`` calibrates it from nominal recordings."""
DANGER_THRESHOLD = 0.5
"""Default alarm: more likely than not (the share of forecast members) to leave the safe set within the
horizon. A level that means danger, set without looking at any fault."""
FORECAST_DETECTORS = ("danger", "danger_residual")
"""Detectors that read the monitor's forecast (report.forecast_*) rather than the feature extractor's
features; the monitor needs a plant model for them (StabilityMonitor(forecaster=...))."""
CHANNELS["danger forecast"] = FORECAST_DETECTORS


def inside_run(inside: np.ndarray) -> np.ndarray:
    """Consecutive steps inside up to and including t (0 where outside), batched over leading dims, time last."""
    inside = np.asarray(inside, dtype=bool)
    t = np.arange(inside.shape[-1])
    last_out = np.maximum.accumulate(np.where(inside, -1, t), axis=-1)  # last step outside at or before t
    return np.where(inside, t - last_out, 0)


def arm_steps_from_nominal(inside: np.ndarray) -> int:
    """Calibrate the danger detector's arm_steps from nominal recordings: 1 + the longest stay that still left.

    ``inside`` (N, T): whether each observation of N nominal episodes is inside the safe set. A stay of
    k consecutive steps inside that nominal operation left again (a swing-up passing through the set)
    is not yet "in" the set; arming after one step more than the longest such stay means no nominal
    calibration episode is armed and then leaves. 1 when nominal operation never left the set.
    """
    inside = np.asarray(inside, dtype=bool)
    if inside.ndim == 1:
        inside = inside[None]
    run = inside_run(inside)
    ends = inside[:, :-1] & ~inside[:, 1:]
    return int(run[:, :-1][ends].max()) + 1 if ends.any() else 1


ARM_RULES = ("inside", "held")
"""How the danger detector arms. "inside": once s_t has been inside the safe set for arm_steps consecutive
steps. "held": once, within the current stay inside the set, the forecast's exit probability has been 0 for
arm_steps consecutive steps; armed until s_t leaves the set (a swing-up the forecast sees leaving never arms
it). Calibrated by ``arm_steps_from_nominal`` and ``held_arm_steps_from_nominal`` respectively."""


def held_armed(p: np.ndarray, arm_steps: int) -> np.ndarray:
    """Return where the "held" arm rule is armed, batched (time last).

    Armed where, earlier in the current stay inside the safe set (p not NaN), p has been 0 for ``arm_steps``
    consecutive steps (up to and including t).
    """
    p = np.asarray(p, dtype=np.float64)
    inside = ~np.isnan(p)
    ok = inside_run(inside & (p == 0.0)) >= max(int(arm_steps), 1)
    t = np.arange(p.shape[-1])
    last_ok = np.maximum.accumulate(np.where(ok, t, -1), axis=-1)
    last_out = np.maximum.accumulate(np.where(inside, -1, t), axis=-1)
    return inside & (last_ok > last_out)


def held_arm_steps_from_nominal(p: np.ndarray) -> int:
    """Calibrate the "held" arm rule: 1 + the longest run of p = 0 within a stay that nominal operation left.

    ``p`` (N, T): the forecast's exit probability of N nominal episodes, NaN where s_t is outside the safe
    set. A stay is a run of steps inside; one that ends inside the episode (s_{t+1} outside) was left. Arming
    after one more zero-probability step than the longest such run inside any stay that was left means no
    nominal calibration stay is armed and then leaves. 1 when nominal operation never left the set.
    """
    p = np.asarray(p, dtype=np.float64)
    if p.ndim == 1:
        p = p[None]
    inside = ~np.isnan(p)
    zero = inside_run(inside & (p == 0.0))
    best = 0
    for i in range(p.shape[0]):
        ends = np.flatnonzero(inside[i, :-1] & ~inside[i, 1:])  # last step of each stay that was left
        starts = np.flatnonzero(inside[i] & np.concatenate([[True], ~inside[i, :-1]]))
        for e in ends:
            b = starts[starts <= e].max()
            best = max(best, int(zero[i, b:e + 1].max()))
    return best + 1 if best or (inside[:, :-1] & ~inside[:, 1:]).any() else 1


class DangerDetector(Detector):
    """The danger channel: the forecast's exit probability, once s_t has been in the safe set for ``arm_steps``.

    Reads ``forecast_exit_probability`` (NaN where s_t is outside the safe set or no
    forecast was made: read as outside). Score: that probability where armed, else 0;
    alarm: score > threshold. Online and batched give the same scores (tested).
    """

    needs = ("forecast_exit_probability",)

    def __init__(self, threshold: float = DANGER_THRESHOLD, arm_steps: int = DANGER_ARM_STEPS, name: str = "danger",
                 arm: str = "inside"):
        if isinstance(arm_steps, bool) or int(arm_steps) != arm_steps or int(arm_steps) < 0:
            raise ValueError(f"arm_steps must be an int >= 0, got {arm_steps!r}")
        if arm not in ARM_RULES:
            raise ValueError(f"arm rule must be one of {list(ARM_RULES)}, got {arm!r}")
        self.arm_steps, self.arm = int(arm_steps), arm
        self.name = name
        super().__init__(threshold)

    def reset(self) -> None:
        super().reset()
        self._run, self._zero, self._held = 0, 0, False

    def score_batch(self, f):
        p = np.asarray(f["forecast_exit_probability"], dtype=np.float64)
        if self.arm == "held":
            armed = held_armed(p, self.arm_steps)
        else:
            armed = inside_run(~np.isnan(p)) >= max(self.arm_steps, 1)
        return np.where(armed, np.nan_to_num(p, nan=0.0), 0.0)

    def update(self, f):
        p = float(f["forecast_exit_probability"])
        inside = p == p
        self._run = self._run + 1 if inside else 0
        self._zero = self._zero + 1 if inside and p == 0.0 else 0
        self._held = inside and (self._held or self._zero >= max(self.arm_steps, 1))
        armed = self._held if self.arm == "held" else self._run >= max(self.arm_steps, 1)
        s = p if armed else 0.0
        self.alarm = s > self.threshold
        return DetectorStep(s, self.alarm)

    def params(self):
        return {"threshold": self.threshold, "arm_steps": self.arm_steps, "arm": self.arm}


DANGER_RESIDUAL_THRESHOLD = 1e-6
"""Default residual threshold of ``danger_residual`` (action units): in simulation the executed action equals
the model's prediction to rounding, so any mismatch is a fault. On a robot the actuator feedback is noisy:
calibrate it on nominal recordings (salsa-calibrate, detector residual)."""


class DangerResidualDetector(Detector):
    """The danger forecast or the command/execution mismatch: score = max(danger / p_threshold, residual / r_threshold).

    The alarm (score > 1, the ``threshold``) is raised by either channel: the forecast leaving the safe set
    with probability above ``p_threshold`` (armed as ``DangerDetector``), or the executed action differing
    from the model's prediction by more than ``r_threshold`` (an actuator fault, which the forecast's
    nominal plant model cannot see until the state is already going). ``channel(f)`` says which one.
    """

    needs = ("forecast_exit_probability", "residual")

    def __init__(self, threshold: float = 1.0, p_threshold: float = DANGER_THRESHOLD,
                 r_threshold: float = DANGER_RESIDUAL_THRESHOLD, arm_steps: int = DANGER_ARM_STEPS,
                 name: str = "danger_residual", arm: str = "inside"):
        if not (p_threshold > 0 and r_threshold > 0):
            raise ValueError(f"p_threshold and r_threshold must be > 0, got {p_threshold!r}, {r_threshold!r}")
        self.danger = DangerDetector(math.inf, arm_steps, arm=arm)
        self.p_threshold, self.r_threshold = float(p_threshold), float(r_threshold)
        self.arm_steps, self.arm = self.danger.arm_steps, self.danger.arm
        self.name = name
        super().__init__(threshold)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "danger"):
            self.danger.reset()

    def score_batch(self, f):
        p = self.danger.score_batch(f)
        return np.maximum(p / self.p_threshold, np.asarray(f["residual"], dtype=np.float64) / self.r_threshold)

    def update(self, f):
        p = self.danger.update(f).score
        s = max(p / self.p_threshold, float(f["residual"]) / self.r_threshold)
        self.alarm = s > self.threshold
        return DetectorStep(s, self.alarm)

    def params(self):
        return {"threshold": self.threshold, "p_threshold": self.p_threshold, "r_threshold": self.r_threshold,
                "arm_steps": self.arm_steps, "arm": self.arm}


def make_forecast_detector(name: str, config: RiskConfig | None = None, model=None, calibration: dict | None = None,
                           arm_steps: int | None = None, arm: str | None = None):
    """Build a monitor detector of FORECAST_DETECTORS (as ``make_detector``); the RiskConfig sets its threshold.

    arm_steps and the arm rule: the calibration file's, else ``arm_steps`` / ``arm`` (the plant file's, from
    its nominal recordings), else DANGER_ARM_STEPS and "inside".
    """
    if name not in FORECAST_DETECTORS:
        raise ValueError(f"unknown forecast detector {name!r}; known: {list(FORECAST_DETECTORS)}")
    if model is None:
        raise ValueError(f"detector {name!r} needs the model (pass model=...)")
    p = (calibration or {}).get(name, {})
    steps = int(p.get("arm_steps", DANGER_ARM_STEPS if arm_steps is None else arm_steps))
    rule = str(p.get("arm", arm or "inside"))
    if name == "danger":
        det = DangerDetector(DANGER_THRESHOLD if p.get("threshold") is None else float(p["threshold"]), steps, name,
                             rule)
    else:
        det = DangerResidualDetector(1.0 if p.get("threshold") is None else float(p["threshold"]),
                                     float(p.get("p_threshold", DANGER_THRESHOLD)),
                                     float(p.get("r_threshold", DANGER_RESIDUAL_THRESHOLD)), steps, name, rule)
    md = MonitorDetector(det, model, env="")
    if config is not None:
        md.reconfigure(config)
    return md
