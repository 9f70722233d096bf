# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor's per-message logic as plain Python (no ROS imports).

``StabilityMonitor`` is what ``salsa_ros.ros.nodes.monitor_node`` wires to topics:

* ``on_observation(obs, stamp)`` evaluates A_t = A(s_t[, a_{t-1}]) at once with the
  latest action a_{t-1} (before the controller acts on s_t), the eigenvalues of
  M_t = I + A_t, the regime, the risk detector, the predicted action a_t, the
  action-space Jacobian and the manifold gap, and returns a ``Report``;
* ``on_action(action)`` records a_t (the next step's a_{t-1}) and, if a prediction
  is pending, the residual observed a_t minus predicted a_t;
* ``status(now)`` summarises health (OK / WARN / ERROR / STALE) and counters for
  ``/diagnostics``.

Bad input (empty, wrong length, NaN, Inf, non-numeric, an action before any
observation) never raises: it returns a typed ``Rejection`` and is counted.

Step tags. The sim labels each observation's ``layout.dim[0].label`` with
``salsa:<episode>:<step>`` (``make_tag``) and the controller copies it onto the
action it computes. Tags are optional everywhere; where present they let the
monitor drop re-published duplicates, reset a_{t-1} at a new episode even if the
episode event arrives after the first observation, match a_t to its prediction,
and count observations evaluated with an a_{t-1} that is not the previous step's.

Risk detectors sit behind one seam, ``make_detector(name, config)`` (salsa_ros.runtime.detector_choice).
What the node calls once per message, with the publication order, the pairing waits and the Kreiss
executors, is ``salsa_ros.runtime.pipeline.MonitorPipeline``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Optional

import numpy as np

from salsa_ros.runtime.risk import RISK_ALARM, RISK_OK, RISK_WARN, RiskConfig, RiskFlag  # noqa: F401
from salsa_ros.runtime.chatter import DEFAULT_DEADBAND, DEFAULT_WINDOW, ChatterWindow
# the Kreiss executors live in kreiss_executors.py; re-exported here for the callers that import them from here
from salsa_ros.runtime.kreiss_executors import (KREISS_EXECUTORS, KreissAuto, KreissThread,  # noqa: F401
                                                KreissWorker, _read_exact, kreiss_worker_main)
from salsa_ros.runtime.stability.local import IMAG_TOL
# which detector runs and whether it is calibrated: detector_choice.py (its names re-exported here, where
# callers have imported them from)
from salsa_ros.runtime.detector_choice import (CALIBRATED, DEFAULT_RISK, MANUAL, UNCALIBRATED,  # noqa: F401
                                               RhoPersistenceDetector, _forecast_detectors, available_detectors,
                                               calibration_state, make_detector)

# Diagnostic levels: the values of diagnostic_msgs/DiagnosticStatus (kept here as ints, no ROS).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

# Rejection kinds.
EMPTY = "empty"
WRONG_LENGTH = "wrong_length"
NAN = "nan"
INF = "inf"
NOT_NUMERIC = "not_numeric"
OVERFLOW = "overflow"  # finite input, but the model's A_t is not finite (e.g. 1e308 entries)
ACTION_BEFORE_OBSERVATION = "action_before_observation"
DUPLICATE = "duplicate"  # a re-published observation (same tag): skipped, not bad input
BAD_EVENT = "bad_event"  # an episode event with an unknown event value or an episode/step out of bounds
TOO_LARGE = "too_large"  # more elements than max_message_size: refused before it is copied
OUT_OF_RANGE = "out_of_range"  # finite, but outside the configured plausible range: a sensor fault, not instability
BAD_KINDS = (EMPTY, WRONG_LENGTH, NAN, INF, NOT_NUMERIC, OVERFLOW, TOO_LARGE, OUT_OF_RANGE,
             ACTION_BEFORE_OBSERVATION, BAD_EVENT)
MAX_MESSAGE_SIZE = 4096
"""Default limit on the elements of an input vector (a flood of 1e6-element messages must not grow memory)."""

EVENT_RESET, EVENT_TERMINATED, EVENT_TRUNCATED = 0, 1, 2  # salsa_msgs/EpisodeEvent
MAX_EPISODE = 2 ** 53
"""Episode and step numbers at or above this are refused (a corrupt uint64 would otherwise disable resets)."""

TAG_PREFIX = "salsa:"
ACTION_MEMORY = 256
"""Tagged actions kept by step tag, so s_t finds the a_{t-1} of its own step whatever arrived since."""
MAX_WAITING = 256
"""Tagged observations (and episode events) that may wait at once for earlier steps' actions."""
SEEN_STEPS = 4096
"""Step tags of the current episode remembered as evaluated: a replayed step among them is a duplicate."""


def make_tag(episode: int, step: int) -> str:
    """Return the step tag the sim puts in ``layout.dim[0].label``."""
    return f"{TAG_PREFIX}{int(episode)}:{int(step)}"


def parse_tag(label: Any) -> Optional[tuple[int, int]]:
    """(episode, step) from a step tag, or None for anything else."""
    if not isinstance(label, str) or not label.startswith(TAG_PREFIX):
        return None
    try:
        ep, st = label[len(TAG_PREFIX):].split(":")
        return int(ep), int(st)
    except ValueError:
        return None


# --- results --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rejection:
    """A message that was not used; ``kind`` is one of the module's rejection kinds."""

    source: str
    """'observation' or 'action'."""
    kind: str
    """empty | wrong_length | nan | inf | not_numeric | action_before_observation | duplicate."""
    detail: str
    """One human-readable line naming what was wrong."""

    @property
    def is_bad(self) -> bool:
        return self.kind in BAD_KINDS


@dataclass
class Report:
    """One stability evaluation (the fields of salsa_msgs/StabilityReport, plus a few extras)."""

    seq: int
    """Evaluations since the monitor started (1 for the first)."""
    stamp: float
    """When s_t was received, seconds (the caller's clock)."""
    spectral_radius: float
    """rho(I + A_t)."""
    spectral_radius_a: float
    """rho(A_t) (paper Algorithm 2)."""
    eigenvalues: np.ndarray
    """Eigenvalues of I + A_t, complex, descending modulus."""
    max_imag: float
    """max |Im lambda(I + A_t)|."""
    regime: str
    """stable | oscillatory | unstable."""
    kreiss: float
    """Kreiss constant of I + A_t; NaN when not computed at this step, Inf when rho > 1."""
    risk_level: int = RISK_OK
    at_risk: bool = False
    detector: str = ""
    risk_score: float = math.nan
    action_spectral_radius: float = math.nan
    """rho(d a_t / d a_{t-1}) at fixed s_t, environment units (NaN if not computed)."""
    manifold_gap: float = math.nan
    """||Enc(Dec(z')) - z'||."""
    predicted_action: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """a_t predicted from (s_t, a_{t-1}), environment units."""
    action_residual: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Latest observed-minus-predicted a (of an earlier step); empty until one is seen."""
    action_residual_norm: float = math.nan
    chatter: float = math.nan
    """Share of sign reversals of the executed action's change over the chatter window (salsa_ros.runtime.chatter);
    NaN until the window fills after an episode start."""
    forecast_time_to_exit: float = math.nan
    """Seconds until the danger forecast leaves the safe set (Inf: never within the horizon; NaN: no forecast)."""
    forecast_exit_probability: float = math.nan
    """Share of forecast members leaving the safe set within the horizon (NaN: no forecast)."""
    compute_time_us: float = 0.0
    model_id: str = ""
    bad_input_count: int = 0
    obs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The validated s_t."""
    prev_action: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The a_{t-1} used for this evaluation."""
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """A_t itself."""
    tag: Optional[tuple[int, int]] = None
    """(episode, step) of s_t when the observation carried a step tag."""
    risk_changed: bool = False
    """True when at_risk differs from the previous report's (for log-on-change)."""
    kreiss_pending: bool = False
    """True while a Kreiss constant scheduled at this step is not yet attached."""
    kernel: Any = None
    """The kernel's output for this step (salsa_ros.runtime.kernel.KernelStep, batch of one): what detectors read."""
    epoch: int = 0
    """How many times the monitor's counters had been reset when it was made (``seq`` restarts at each)."""
    paired: bool = True
    """False when step tags showed that a_{t-1} had not come and the latest action stood in (counted as
    prev_action_mismatch): residuals that compare with this step's prediction are not the actuator's."""

    @property
    def episode(self) -> int:
        """Episode of s_t from its step tag, -1 if untagged (StabilityReport.episode)."""
        return -1 if self.tag is None else int(self.tag[0])

    @property
    def step(self) -> int:
        """Step of s_t within its episode, -1 if untagged (StabilityReport.step)."""
        return -1 if self.tag is None else int(self.tag[1])

    @property
    def eig_real(self) -> np.ndarray:
        return self.eigenvalues.real

    @property
    def eig_imag(self) -> np.ndarray:
        return self.eigenvalues.imag


class Begun(NamedTuple):
    """An observation between ``begin_observation`` and ``finish_observation``: what the kernel step needs."""

    t0: float
    """time.perf_counter() when it began (compute_time_us counts from here)."""
    obs: np.ndarray
    """The validated s_t, (n,)."""
    prev: np.ndarray
    """The a_{t-1} it is evaluated with, (m,)."""
    paired: bool
    tag: Optional[tuple[int, int]]
    stamp: float


@dataclass(frozen=True)
class ActionResult:
    """What on_action did with an accepted action."""

    residual: Optional[np.ndarray]
    """observed - predicted a_t, or None when no prediction was pending for it."""
    residual_norm: float
    clipped: bool
    """Whether the action was outside the action box (it is clipped before use as a_{t-1})."""


@dataclass(frozen=True)
class Health:
    """What /diagnostics shows."""

    level: int
    message: str
    values: list
    """(key, value-as-str) pairs."""


def _regime(rho: float, max_imag: float, imag_tol: float) -> str:
    """classify_regime for one step, without numpy's string arrays (same rule)."""
    if rho > 1.0:
        return "unstable"
    return "oscillatory" if max_imag > imag_tol * max(1.0, rho) else "stable"


# --- the monitor -----------------------------------------------------------------------------------------------
class StabilityMonitor:
    """Per-observation stability monitor of one SALSA model (see the module docstring).

    Parameters
    ----------
    model : SalsaModel
        From ``salsa_ros.load_model``; its ``fast`` numpy path is used per message.
    risk_config : RiskConfig, optional
        Thresholds and windows of the risk detector.
    kreiss_every : int
        Compute the Kreiss constant of I + A_t every this many evaluations (0: never).
    detector : str
        Risk detector name (see ``make_detector``).
    stale_timeout : float
        Seconds without an accepted observation after which ``status`` is STALE.
    action_diagnostics : bool
        Compute the action-Jacobian radius and the manifold gap per step.
    imag_tol : float
        Relative tolerance on |Im lambda| for the oscillatory regime.
    forecaster : salsa_ros.runtime.forecast.Forecaster, optional
        The danger forecast (policy and plant rolled ahead against the safe set): fills
        ``forecast_time_to_exit`` / ``forecast_exit_probability``; the ``danger`` detector needs it.
    forecast_every : int
        Forecast at every this many-th observation of an episode (its first included) and hold the
        last forecast in between, when a forecast per step does not fit the control period.
    chatter_window : int
        Reversal opportunities in ``Report.chatter``'s window (salsa_ros.runtime.chatter).
    chatter_warn : float
        Diagnostics WARN while ``Report.chatter`` exceeds it (NaN: never; a level calibrated per model).
    chatter_deadband : float
        |Δa| at or below this share of the action half-range is no change for the chatter share.

    """

    def __init__(self, model, risk_config: RiskConfig | None = None, kreiss_every: int = 50,
                 detector: str = RhoPersistenceDetector.name, stale_timeout: float = 2.0,
                 action_diagnostics: bool = True, imag_tol: float = IMAG_TOL, calibration_file: str | None = None,
                 max_message_size: int = MAX_MESSAGE_SIZE, observation_range=None, forecaster=None,
                 forecast_every: int = 1, chatter_window: int = DEFAULT_WINDOW, chatter_warn: float = math.nan,
                 chatter_deadband: float = DEFAULT_DEADBAND):
        self.model = model
        self.forecaster = forecaster
        self.forecast_every = self._check_forecast_every(forecast_every)
        self._forecast_age = 0  # observations of this episode since its last forecast (0: due)
        self._forecast_held = (math.nan, math.nan)
        self._forecast_tag = None  # the last observation's tag (the grey-box identifier needs consecutive steps)
        self.calibration_file = calibration_file
        self.fast = model.fast
        self.obs_dim, self.action_dim = int(model.obs_dim), int(model.action_dim)
        self.model_id = str(model.model_id)
        self.risk_config = risk_config or RiskConfig(**vars(DEFAULT_RISK))
        self._check_forecast_detector(detector)
        self.detector = make_detector(detector, self.risk_config, model, calibration_file, forecaster)
        self.calibration = calibration_state(self.model_id, self.detector.name, self.risk_config, calibration_file)
        self.kreiss_every = self._check_kreiss_every(kreiss_every)
        self.stale_timeout = self._check_stale_timeout(stale_timeout)
        self.action_diagnostics = bool(action_diagnostics)
        self.imag_tol = float(imag_tol)
        if isinstance(max_message_size, bool) or int(max_message_size) < 1:
            raise ValueError(f"max_message_size must be an int >= 1, got {max_message_size!r}")
        self.max_message_size = int(max_message_size)
        self.observation_range = self._check_range(observation_range, self.obs_dim)
        self._low, self._high = self.fast.low, self.fast.high
        if not (float(chatter_deadband) >= 0.0 and math.isfinite(float(chatter_deadband))):
            raise ValueError(f"chatter_deadband must be a finite number >= 0, got {chatter_deadband!r}")
        self.chatter = ChatterWindow(self.action_dim, chatter_window,
                                     float(chatter_deadband) * (self._high - self._low) / 2.0)
        self.chatter_warn = self._check_chatter_warn(chatter_warn)
        self.reset_counters()
        self._reset_action = np.array(model.reset_action, dtype=np.float64)
        self._prev = self._reset_action.copy()
        self._prev_tag: Optional[tuple[int, int]] = None
        self._pending: Optional[tuple[np.ndarray, Optional[tuple[int, int]]]] = None
        self._actions: dict = {}  # step tag -> (clipped, as received) action, oldest first, at most ACTION_MEMORY
        self._act_top: Optional[tuple[int, int]] = None  # the latest step tag of a tagged action
        self._tagged_actions_seen = False
        self._young = True  # no action accepted, no observation evaluated with a stand-in (queues_behind_waiting)
        self._episode: Optional[int] = None
        self._last_obs_tag: Optional[tuple[int, int]] = None
        self._top_step: Optional[tuple[int, int]] = None  # the highest step tag seen in the current episode
        self._tail: Optional[tuple[int, int, int]] = None  # (episode, first, last) steps counted missed at its end
        self._seen: dict = {}  # step tags evaluated in the current episode (at most SEEN_STEPS): replays are duplicates
        self._reset_open: Optional[int] = None  # the episode a RESET event opened, until an observation is accepted
        self.last_report: Optional[Report] = None
        self.last_residual = np.zeros(0)
        self.last_residual_norm = math.nan
        self.last_obs_time: Optional[float] = None
        self.last_action_time: Optional[float] = None
        self.last_rejection: Optional[Rejection] = None
        self.kreiss_last = math.nan
        self.kreiss_last_seq = 0

    # --- configuration ---------------------------------------------------------------------------------
    @staticmethod
    def _check_kreiss_every(n) -> int:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"kreiss_every must be an int >= 0, got {n!r}")
        return int(n)

    @staticmethod
    def _check_forecast_every(n) -> int:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"forecast_every must be an int >= 1, got {n!r}")
        return int(n)

    def _check_forecast_detector(self, name: str) -> None:
        if self.forecaster is None and name in _forecast_detectors():
            raise ValueError(f"detector {name!r} reads the danger forecast, which needs a plant model "
                             f"(forecast_plant; write one with salsa-fit-plant)")

    @staticmethod
    def _check_range(rng, n: int):
        """``None`` or (low, high): two length-n vectors with low <= high (+-inf allowed: no bound)."""
        if rng is None:
            return None
        try:
            low, high = (np.asarray(v, dtype=np.float64).reshape(-1) for v in rng)
        except (TypeError, ValueError) as e:
            raise ValueError(f"observation_range must be (low, high), two vectors of {n} numbers: {e}") from None
        if low.size != n or high.size != n:
            raise ValueError(f"observation_range needs {n} lows and {n} highs (the model's obs_dim), "
                             f"got {low.size} and {high.size}")
        if np.isnan(low).any() or np.isnan(high).any() or not (low <= high).all():
            raise ValueError(f"observation_range must have low <= high in every dimension, got {low} / {high}")
        return low, high

    @staticmethod
    def _check_chatter_warn(x) -> float:
        x = float(x)
        if not (math.isnan(x) or 0.0 <= x <= 1.0):
            raise ValueError(f"chatter_warn must be a share in [0, 1] (or NaN: off), got {x!r}")
        return x

    @staticmethod
    def _check_stale_timeout(t) -> float:
        t = float(t)
        if not (t > 0.0 and math.isfinite(t)):
            raise ValueError(f"stale_timeout must be a finite number > 0, got {t!r}")
        return t

    def reconfigure(self, risk_config: RiskConfig | None = None, kreiss_every: int | None = None,
                    detector: str | None = None, stale_timeout: float | None = None,
                    action_diagnostics: bool | None = None, chatter_warn: float | None = None) -> None:
        """Change settings at runtime. Everything is validated before anything changes.

        A new detector name starts a fresh detector; new thresholds on the same
        detector keep its state (RiskFlag.reconfigure).
        """
        cfg = risk_config if risk_config is not None else self.risk_config
        cfg.validate()
        ke = self._check_kreiss_every(kreiss_every) if kreiss_every is not None else self.kreiss_every
        st = self._check_stale_timeout(stale_timeout) if stale_timeout is not None else self.stale_timeout
        cw = self._check_chatter_warn(chatter_warn) if chatter_warn is not None else self.chatter_warn
        new_det = None
        if detector is not None and detector != self.detector.name:
            self._check_forecast_detector(detector)
            new_det = make_detector(detector, cfg, self.model, self.calibration_file, self.forecaster)
        if new_det is not None:
            self.detector = new_det
        elif risk_config is not None:
            self.detector.reconfigure(cfg)
        self.risk_config, self.kreiss_every, self.stale_timeout, self.chatter_warn = cfg, ke, st, cw
        if new_det is not None or risk_config is not None:
            self.calibration = calibration_state(self.model_id, self.detector.name, cfg, self.calibration_file)
        if action_diagnostics is not None:
            self.action_diagnostics = bool(action_diagnostics)

    def reset_counters(self) -> None:
        self._epoch = getattr(self, "_epoch", -1) + 1  # seq restarts: reports made before belong to the last epoch
        self.counts = {"observations_received": 0, "observations_accepted": 0, "actions_received": 0,
                       "actions_accepted": 0, "duplicates": 0, "actions_clipped": 0,
                       "residuals": 0, "prev_action_mismatch": 0, "episodes": 0,
                       "risk_raised": 0, "kreiss_computed": 0, "kreiss_errors": 0, "kreiss_skipped": 0,
                       "observations_missed": 0, "observations_out_of_order": 0, "episode_events_received": 0,
                       "forecasts": 0, "forecast_outside_safe_set": 0, "chatter_raised": 0}
        self.rejections = {"observation": {k: 0 for k in BAD_KINDS if k not in (ACTION_BEFORE_OBSERVATION, BAD_EVENT)},
                           "action": {k: 0 for k in BAD_KINDS if k not in (OVERFLOW, OUT_OF_RANGE, BAD_EVENT)},
                           "episode": {BAD_EVENT: 0}}
        self._bad_at_last_status = 0
        self._status_prev = None  # (time, accepted observations) at the last status(): the evaluation rate
        self._bad = 0
        self._seq = 0
        self.kreiss_last_seq = 0
        self._compute_us_sum = 0.0
        self._compute_us_max = 0.0
        self._kreiss_us_sum = 0.0

    @property
    def bad_input_count(self) -> int:
        """Rejected messages so far (duplicates are not bad input)."""
        return self._bad

    # --- validation ------------------------------------------------------------------------------------------
    def _validate(self, x, n: int, source: str):
        if x is None or isinstance(x, (str, bytes)):
            return self._reject(source, NOT_NUMERIC, f"{source} is not numeric: {type(x).__name__}")
        size = len(x) if hasattr(x, "__len__") else None
        if size is not None and size > self.max_message_size:  # before anything is copied
            return self._reject(source, TOO_LARGE, f"{source} has {size} elements, more than max_message_size "
                                                   f"{self.max_message_size}")
        try:
            a = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError) as e:
            return self._reject(source, NOT_NUMERIC, f"{source} is not numeric: {str(e)[:80]}")
        if a.ndim != 1:
            a = a.reshape(-1)
        if a.size == 0:
            return self._reject(source, EMPTY, f"{source} is empty, expected {n} numbers")
        if a.size != n:
            return self._reject(source, WRONG_LENGTH, f"{source} has {a.size} numbers, expected {n}")
        if not np.isfinite(a).all():
            if np.isnan(a).any():
                i = int(np.flatnonzero(np.isnan(a))[0])
                return self._reject(source, NAN, f"{source} contains NaN at index {i}")
            i = int(np.flatnonzero(~np.isfinite(a))[0])
            return self._reject(source, INF, f"{source} contains Inf at index {i}")
        return a

    def reject(self, source: str, kind: str, detail: str) -> Rejection:
        """Count a message the caller could not even turn into a vector (e.g. a missing JointState entry)."""
        self.counts[f"{source}s_received" if source != "episode" else "episode_events_received"] += 1
        return self._reject(source, kind, detail)

    def _reject(self, source: str, kind: str, detail: str) -> Rejection:
        r = Rejection(source, kind, detail)
        if r.is_bad:
            self.rejections[source][kind] += 1
            self._bad += 1
            self.last_rejection = r
        return r

    # --- episodes -------------------------------------------------------------------------------------------
    def on_episode_event(self, event, episode, step=0):
        """Handle an EpisodeEvent: validated, then a RESET resets a_{t-1}.

        Returns True (used), False (a reset already seen through step tags) or a
        Rejection (unknown event value, episode or step out of bounds).
        """
        e = self.check_episode_event(event, episode, step)
        return e if isinstance(e, Rejection) else self.apply_episode_event(*e)

    def check_episode_event(self, event, episode, step=0):
        """Count and validate an EpisodeEvent: ``(event, episode, step)`` as ints, or a Rejection."""
        self.counts["episode_events_received"] += 1
        try:
            ev, epi, st = int(event), int(episode), int(step)
        except (TypeError, ValueError):
            return self._reject("episode", BAD_EVENT, f"episode event fields are not integers: {event!r}, {episode!r}")
        if ev not in (EVENT_RESET, EVENT_TERMINATED, EVENT_TRUNCATED):
            return self._reject("episode", BAD_EVENT, f"unknown episode event value {ev} (0 reset, 1 terminated, "
                                                      f"2 truncated)")
        if not (0 <= epi < MAX_EPISODE and 0 <= st < MAX_EPISODE):
            return self._reject("episode", BAD_EVENT, f"episode {epi} / step {st} out of bounds [0, 2^53)")
        return ev, epi, st

    def apply_episode_event(self, ev: int, epi: int, st: int) -> bool:
        """Apply an event that ``check_episode_event`` accepted (see ``on_episode_event``)."""
        if ev != EVENT_RESET:
            top = self._top_step
            if top is not None and top[0] == epi and st - 1 > top[1] and self._tail is None:
                # the episode ended after `st` steps (observations 0 .. st-1): its tail has not come (yet: the
                # event travels on another topic and may overtake the last observations; see on_observation)
                self.counts["observations_missed"] += st - 1 - top[1]
                self._tail = (epi, top[1] + 1, st - 1)
            return True
        return self.on_episode_reset(epi)

    def on_episode_reset(self, episode: Optional[int] = None) -> bool:
        """a_{t-1} back to the model's reset action at an episode start.

        Returns False (and does nothing) if step tags already showed that
        episode, i.e. the reset event arrived after the episode's first observation.
        An episode number below the current one is a restarted sim: it resets.
        """
        if episode is not None and self._episode is not None and int(episode) == self._episode \
                and self._last_obs_tag is not None and self._last_obs_tag[0] == int(episode):
            return False
        if episode is not None and self._reset_open == int(episode):
            return False  # a duplicate RESET (re-sent, or a second publisher): no observation since the first
        if episode is not None:
            self._episode = int(episode)
        self._reset_prev(keep_episode=self._episode)
        self._reset_open = None if episode is None else int(episode)
        return True

    def reset(self) -> None:
        """Start afresh (the node's reset service).

        a_{t-1} back to the reset action, the detector's state, the episode/step
        tracking, the last report and every counter cleared. Settings stay.
        """
        self._reset_prev()
        self._tagged_actions_seen = False
        self._young = True
        self.reset_counters()
        self._episode = None
        self._last_obs_tag = self._top_step = self._tail = self._reset_open = None
        self._seen = {}
        self.last_report = None
        self.last_residual, self.last_residual_norm = np.zeros(0), math.nan
        self.last_obs_time = self.last_action_time = None
        self.last_rejection = None
        self.kreiss_last = math.nan

    def reset_pairing(self) -> None:
        """Forget what pairs s_t with a_{t-1} (time went back: a replay, a restarted clock; as tf2 clears its buffer).

        a_{t-1} back to the reset action; the pending prediction and the tagged actions forgotten. The
        step tags already evaluated stay (a replayed step is still a duplicate, a step 0 still a restart),
        and so do the detector, the episode count and the counters.
        """
        self._prev = np.array(self.model.reset_action, dtype=np.float64)
        self._prev_tag = self._pending = self._act_top = None
        self._actions = {}

    def _reset_prev(self, keep_episode: Optional[int] = None) -> None:
        """a_{t-1} back to the reset action; tagged actions are forgotten except those of ``keep_episode``.

        (An episode's first actions may come before its first observation; a restarted sim reuses tags.)
        """
        self._prev = np.array(self.model.reset_action, dtype=np.float64)
        self._prev_tag = None
        self._pending = None
        self._actions = {k: v for k, v in self._actions.items() if keep_episode is not None and k[0] == keep_episode}
        if self._act_top is not None and self._act_top[0] != keep_episode:
            self._act_top = None
        self.detector.reset()  # a new episode starts the detector afresh (as the calibration's episodes do)
        self._forecast_age, self._forecast_held = 0, (math.nan, math.nan)
        self._forecast_tag = None
        if hasattr(self.forecaster, "reset"):  # the grey-box identification is the episode's
            self.forecaster.reset()
        self.chatter.reset()  # the command's history is the episode's
        self.counts["episodes"] += 1

    # --- the hot path ----------------------------------------------------------------------------------------
    def on_observation(self, obs, stamp: float, tag: Optional[tuple[int, int]] = None,
                       complete: bool = True):
        """Evaluate s_t with the latest a_{t-1}; returns a Report, or a Rejection (never raises).

        One kernel pass (salsa_ros.runtime.kernel) fills every field: radii, eigenvalues,
        regime, predicted action, action Jacobian, manifold gap; the detector
        reads the same pass. The Kreiss constant is the one costly field: when
        it is due (every ``kreiss_every``-th evaluation) ``r.kreiss_pending`` is
        set, and with ``complete=True`` (offline use) it is computed here; the
        node's ``MonitorPipeline`` has a worker process compute it instead.

        In three parts, so that a batch of monitors of one model can share the kernel pass
        (salsa_ros.runtime.fleet): ``begin_observation`` (validation, duplicates, tags, pairing),
        the kernel (``step_kernel``, or one row of a batched pass) and ``finish_observation``.
        """
        b = self.begin_observation(obs, stamp, tag)
        if isinstance(b, Rejection):
            return b
        return self.finish_observation(b, self.step_kernel(b), complete)

    def begin_observation(self, obs, stamp: float, tag: Optional[tuple[int, int]] = None):
        """Everything of ``on_observation`` before the kernel: a ``Begun`` (s_t, its a_{t-1}) or a Rejection.

        It changes the monitor's state (counters, step tags), so ``finish_observation`` of its result
        must come before this monitor's next message.
        """
        t0 = time.perf_counter()
        self.counts["observations_received"] += 1
        if tag is not None and (tag == self._last_obs_tag or (tag in self._seen and tag[1] > 0)):
            # the last step again, or a replayed one (step 0 again is a restarted sim, handled below)
            return self.duplicate(tag, stamp, counted=True)
        o = self._validate(obs, self.obs_dim, "observation")
        if isinstance(o, Rejection):
            return o
        if self.observation_range is not None:
            low, high = self.observation_range
            out = (o < low) | (o > high)
            if out.any():
                i = int(np.flatnonzero(out)[0])
                return self._reject("observation", OUT_OF_RANGE, f"observation[{i}] = {o[i]:.6g} outside the "
                                    f"plausible range [{low[i]:g}, {high[i]:g}]")
        if tag is not None:
            last = self._last_obs_tag
            if tag[0] != self._episode or (tag[1] == 0 and last is not None and last[0] == tag[0] and last[1] > 0):
                # a new episode, or a restarted sim (step 0 again within the same episode number)
                if self._top_step is not None and tag[1] > 0:
                    # its first steps never came (a lower bound of the loss: an earlier episode's
                    # tail cannot be counted, its length is unknown); joining mid-episode at start is no loss
                    self.counts["observations_missed"] += tag[1]
                restart = last is not None and tag[0] <= last[0]  # not a later episode: the sim started over
                self._episode = tag[0]
                self._tail = None
                self._seen.clear()
                self._reset_prev(keep_episode=None if restart else tag[0])
            else:
                top, tail = self._top_step, self._tail
                if tail is not None and tail[0] == tag[0] and tail[1] <= tag[1] <= tail[2]:
                    # counted as missed by the episode's end event, which overtook it: it came after all
                    self.counts["observations_missed"] = max(0, self.counts["observations_missed"] - 1)
                elif top is not None and top[0] == tag[0]:
                    if tag[1] > top[1] + 1:  # steps that have not arrived (dropped on the way, or rejected)
                        self.counts["observations_missed"] += tag[1] - top[1] - 1
                    elif tag[1] < top[1]:  # one of them after all, late
                        self.counts["observations_out_of_order"] += 1
                        self.counts["observations_missed"] = max(0, self.counts["observations_missed"] - 1)
            self._last_obs_tag = tag
            self._seen[tag] = None
            if len(self._seen) > SEEN_STEPS:
                del self._seen[next(iter(self._seen))]
            if self._top_step is None or self._top_step[0] != tag[0] or tag[1] > self._top_step[1]:
                self._top_step = tag
        prev = self._prev
        paired = True
        if tag is not None and tag[1] == 0:
            prev = self._reset_action  # a tagged step 0 opens an episode: its a_{-1} is the reset action
        elif tag is not None and tag[1] > 0:
            found = self._actions.get((tag[0], tag[1] - 1))  # the action executed at the step before, by its tag
            if found is not None:
                prev = found[0]
            else:  # never came (or not yet): the latest action stands in, counted
                self.counts["prev_action_mismatch"] += 1
                paired = False
                self._young = False  # a wait gave up (or none was made): see queues_behind_waiting
        return Begun(t0, o, prev, paired, tag, stamp)

    def step_kernel(self, b: "Begun"):
        """Return the kernel's pass for one begun observation (batch of one); None where the eigen-solve failed."""
        k = self.fast.compiled_row(b.obs, b.prev, self.action_diagnostics)  # no numpy arithmetic: no errstate
        if k is not None:
            return k
        with np.errstate(all="ignore"):
            try:
                return self.fast.evaluate(b.obs[None], b.prev[None], self.action_diagnostics)
            except np.linalg.LinAlgError:  # a NaN A_t (inf - inf inside the net) fails the eigen-solve first
                return None

    def finish_observation(self, b: "Begun", k, complete: bool = True, t0: Optional[float] = None):
        """Everything of ``on_observation`` after the kernel: the Report (or an overflow Rejection).

        ``k``: the kernel's pass for ``b`` with batch one (``step_kernel``), None if it failed. ``t0``:
        where ``compute_time_us`` starts (default: ``begin_observation``'s start; a batch passes its
        share of the shared pass).
        """
        o, prev, tag, stamp = b.obs, b.prev, b.tag, b.stamp
        A = None if k is None else k.A[0]
        if A is None or not np.isfinite(A).all():
            return self._reject("observation", OVERFLOW, "observation gives a non-finite A_t "
                                f"(max |s| {float(np.abs(o).max()):.3g})")
        self.counts["observations_accepted"] += 1
        self._reset_open = None
        rho, max_imag = float(k.spectral_radius[0]), float(k.max_imag[0])
        self._seq += 1
        r = Report(seq=self._seq, stamp=float(stamp), spectral_radius=rho,
                   spectral_radius_a=float(k.spectral_radius_a[0]), eigenvalues=k.eigenvalues[0],
                   max_imag=max_imag, regime=_regime(rho, max_imag, self.imag_tol), kreiss=math.nan,
                   action_spectral_radius=float(k.action_spectral_radius[0]),
                   manifold_gap=float(k.manifold_gap[0]), predicted_action=k.action[0],
                   action_residual=self.last_residual, action_residual_norm=self.last_residual_norm,
                   model_id=self.model_id, obs=o, prev_action=prev, A=A, tag=tag, kernel=k, epoch=self._epoch,
                   paired=b.paired)
        if self.forecaster is not None:
            self._forecast(r)
        was_chatter = self.chatter.value > self.chatter_warn  # False while either is NaN
        r.chatter = self.chatter.push(prev)  # a_{t-1}: the last executed command this observation pairs with
        if r.chatter > self.chatter_warn and not was_chatter:
            self.counts["chatter_raised"] += 1
        was = self.detector.at_risk
        r.risk_score = float(self.detector.update(r))
        r.at_risk = bool(self.detector.at_risk)
        r.risk_level = int(self.detector.level)
        r.detector = self.detector.name
        r.risk_changed = r.at_risk != was
        if r.risk_changed and r.at_risk:
            self.counts["risk_raised"] += 1
        r.bad_input_count = self.bad_input_count
        self.last_obs_time = float(stamp)
        self.last_report = r
        early = self._actions.get(tag) if tag is not None else None
        if early is not None:  # a_t came before s_t was evaluated: its residual now
            self._residual(early[1], r.predicted_action)
        else:
            self._pending = (r.predicted_action, tag)
        r.kreiss_pending = self.kreiss_due(r)
        r.compute_time_us = (time.perf_counter() - (b.t0 if t0 is None else t0)) * 1e6
        if not r.kreiss_pending:
            self._account(r)
        elif complete:
            self.compute_kreiss(r)
        return r

    def _greybox_diagnostics(self) -> list:
        """List the grey-box forecast's identified gain deviation and offset (with their sd), when it runs.

        With the held-reading forecast, also the readings of this episode taken as held (a repeat of the last
        one bit for bit): a frozen sensor shows in the diagnostics as it does in the forecast.
        """
        tracker = getattr(self.forecaster, "tracker", None)
        held = [("forecast_held_readings", str(tracker.held))] if tracker is not None else []
        est = getattr(self.forecaster, "last_estimate", None)
        if est is None:
            return held
        theta, L = est
        sd = np.sqrt((L * L).sum(axis=-1))
        # the estimate the forecast used (0 and 0: the nominal plant, where the grey-box rules said no) and the
        # share of the window's one-step error the identifier's estimate explains (the rule: >= 0.5)
        return [("forecast_greybox_estimate", " ".join(f"{v:.4g}" for v in theta)),
                ("forecast_greybox_sd", " ".join(f"{v:.3g}" for v in sd)),
                ("forecast_greybox_explained", f"{float(getattr(self.forecaster, 'last_explained', math.nan)):.3f}"),
                ("forecast_greybox_skipped", str(self.forecaster.identifier.skipped))] + held

    def _forecast(self, r: Report) -> None:
        """Fill r.forecast_* from the danger forecast: computed every ``forecast_every``-th observation, else held."""
        if hasattr(self.forecaster, "observe"):  # grey-box identification: every observation, decimated or not
            last, self._forecast_tag = self._forecast_tag, r.tag
            step_on = r.tag is None or last is None or (r.tag[0] == last[0] and r.tag[1] == last[1] + 1)
            self.forecaster.observe(r.obs, r.prev_action, bool(r.paired and step_on))
        if self._forecast_age % self.forecast_every == 0:
            with np.errstate(all="ignore"):
                f = self.forecaster.forecast(r.obs, r.prev_action)
            self._forecast_held = (float(f.time_to_exit), float(f.exit_probability))
            self.counts["forecasts"] += 1
            if not bool(f.inside):
                self.counts["forecast_outside_safe_set"] += 1
        self._forecast_age += 1
        r.forecast_time_to_exit, r.forecast_exit_probability = self._forecast_held

    def duplicate(self, tag: tuple[int, int], stamp: float, counted: bool = False) -> Rejection:
        """Count a re-published observation (same step tag): the input is alive, only repeated; not bad input.

        ``counted``: the caller has counted it in observations_received already.
        """
        if not counted:
            self.counts["observations_received"] += 1
        self.counts["duplicates"] += 1
        self.last_obs_time = float(stamp)
        return self._reject("observation", DUPLICATE, f"re-published observation {tag}")

    def awaits_previous_action(self, tag: Optional[tuple[int, int]]) -> bool:
        """Tell whether s_t with step tag ``tag`` = (e, t) should wait for the action of step (e, t-1).

        That is: a_(e, t-1) has not arrived, and no later action of the
        controller has either (its actions arrive in the order it sent them,
        so a later one proves a_(e, t-1) lost). Until a first tagged action
        has come (``expects_tagged_actions``) only an observation right after
        the last evaluated step waits, so a stream without actions is not held up;
        whether newer observations queue behind it is ``queues_behind_waiting``.
        """
        if tag is None or tag[1] == 0 or self.last_report is None or (tag[0], tag[1] - 1) in self._actions:
            return False
        if not self.expects_tagged_actions:
            return self._last_obs_tag == (tag[0], tag[1] - 1)
        top = self._act_top
        return top is None or top[0] < tag[0] or (top[0] == tag[0] and top[1] < tag[1] - 1)

    @property
    def expects_tagged_actions(self) -> bool:
        """Tell whether a tagged action has been accepted since the start (or the last ``reset``)."""
        return self._tagged_actions_seen

    @property
    def queues_behind_waiting(self) -> bool:
        """Tell whether a newer observation waits behind one that waits for its a_{t-1} (else it releases it).

        True once a tagged action has been accepted (``expects_tagged_actions``), and also while the
        stream is young: since the start (or ``reset``) no action at all has been accepted and no
        observation has been evaluated with a stand-in. Why young streams queue: the sim and the
        controller are different writers, so nothing orders a_0 before s_2 on a loaded machine, and a
        newer observation releasing s_1 would evaluate it with the reset action in place of a_0 (the
        one-in-a-CI-run mismatch). Why it ends: a stream that never carries actions would otherwise wait
        ``pair_timeout`` at every step. So the first wait that gives up (pair_timeout, a full queue, an
        untagged or out-of-order observation) or an untagged action marks the stream as one whose actions
        are not to be waited for, and from then on only the observation right after the last evaluated
        one waits, until the next observation comes (``awaits_previous_action``): one pair_timeout
        at the start of an action-less stream, then one step.
        """
        return self._tagged_actions_seen or self._young

    def kreiss_due(self, r: Report) -> bool:
        """Whether the Kreiss constant is scheduled at ``r``'s evaluation (every ``kreiss_every``-th)."""
        return bool(self.kreiss_every) and (r.seq - 1) % self.kreiss_every == 0

    def kreiss_matrix(self, r: Report) -> np.ndarray:
        """I + A_t of ``r``: the matrix whose Kreiss constant ``r.kreiss`` holds."""
        return self.fast._eye + r.A

    def compute_kreiss(self, r: Report) -> Report:
        """Compute ``r``'s pending Kreiss constant here, in the caller (offline use)."""
        t1 = time.perf_counter()
        k = self._kreiss(r.A)
        return self._finish_kreiss(r, k, (time.perf_counter() - t1) * 1e6)

    def apply_kreiss(self, r: Report, value: float, compute_us: float, ok: bool) -> Report:
        """Attach a Kreiss constant of ``kreiss_matrix(r)`` computed elsewhere (``ok``: no error).

        ``compute_us`` (the worker's time) is not added to ``r.compute_time_us``, which counts the
        caller's time only; it goes to ``kreiss_worker_us`` in the diagnostics.
        """
        if not ok:
            value = math.nan
        if r.epoch == self._epoch:  # a report from before a reset is not counted in the new counters
            if ok:
                self.counts["kreiss_computed"] += 1
                self._kreiss_us_sum += float(compute_us)
            else:
                self.counts["kreiss_errors"] += 1
        return self._finish_kreiss(r, float(value), 0.0)

    def skip_kreiss(self, r: Report) -> Report:
        """Give up ``r``'s pending Kreiss constant (NaN, counted): no worker was free to compute it."""
        if r.epoch == self._epoch:
            self.counts["kreiss_skipped"] += 1
        return self._finish_kreiss(r, math.nan, 0.0)

    def _finish_kreiss(self, r: Report, k: float, compute_us: float) -> Report:
        r.kreiss = k
        r.kreiss_pending = False
        r.compute_time_us += compute_us
        if r.epoch != self._epoch:  # made before a reset: its late constant is not this run's latest or counted
            return r
        if self.kreiss_last_seq <= r.seq and not math.isnan(k):  # results may come back in any order
            self.kreiss_last, self.kreiss_last_seq = k, r.seq
        self._account(r)
        return r

    def _account(self, r: Report) -> None:
        dt_us = r.compute_time_us
        self._compute_us_sum += dt_us
        self._compute_us_max = max(self._compute_us_max, dt_us)

    def _kreiss(self, A: np.ndarray) -> float:
        from salsa_ros.runtime.stability.kreiss import kreiss_constant
        try:
            k = float(kreiss_constant(self.fast._eye + A))
            self.counts["kreiss_computed"] += 1
            return k
        except Exception:  # noqa: BLE001 - a numerical failure must not stop the monitor
            self.counts["kreiss_errors"] += 1
            return math.nan

    def on_action(self, action, stamp: float | None = None, tag: Optional[tuple[int, int]] = None):
        """Record a_t; returns an ActionResult, or a Rejection (never raises)."""
        self.counts["actions_received"] += 1
        a = self._validate(action, self.action_dim, "action")
        if isinstance(a, Rejection):
            return a
        if self.last_report is None and tag is None:
            # nothing says which step it was for, and it would stand in as s_0's a_{-1}. A tagged one is kept for
            # its step: on a loaded machine the observation subscription may match the sim after the action one
            # (live joins: first observation 3.6 s after the first action), and refused, a_0 was lost to s_1
            return self._reject("action", ACTION_BEFORE_OBSERVATION,
                                "action received before any observation")
        self.counts["actions_accepted"] += 1
        if stamp is not None:
            self.last_action_time = float(stamp)
        residual, norm = None, math.nan
        if self._pending is not None:
            pred, ptag = self._pending
            if tag is None or ptag is None or tag == ptag:
                residual, norm = self._residual(a, pred)
        inside = np.minimum(np.maximum(a, self._low), self._high)  # np.clip costs more in dispatch than this
        clipped = not np.array_equal(inside, a)
        if clipped:
            self.counts["actions_clipped"] += 1
        self._young = False  # an action came: from now on expects_tagged_actions says whether to wait
        if tag is not None:
            self._tagged_actions_seen = True
            self._actions[tag] = (inside, a)
            if len(self._actions) > ACTION_MEMORY:
                del self._actions[next(iter(self._actions))]
            # (episode, step) order: a late action of an earlier episode is older too (a restarted sim, whose
            # episode numbers start again, clears both marks when its first observation shows the restart)
            if self._act_top is None or tag > self._act_top:
                self._act_top = tag
        prev = self._prev_tag
        if tag is None or ((prev is None or tag >= prev) and (self._episode is None or tag[0] >= self._episode)):
            # the latest action; a late one of an earlier step is not, nor one of an episode before the current
            # one (after a RESET event no tag is set, and a late last action would stand in for a_{-1})
            self._prev, self._prev_tag = inside, tag
        return ActionResult(residual, norm, clipped)

    def _residual(self, a: np.ndarray, pred: np.ndarray):
        """Observed minus predicted a_t (used once per prediction): (residual, its norm)."""
        residual = a - pred
        norm = math.sqrt(float(residual @ residual))
        self.last_residual, self.last_residual_norm = residual, norm
        self.counts["residuals"] += 1
        self._pending = None
        return residual, norm

    # --- health --------------------------------------------------------------------------------------------
    def status(self, now: float) -> Health:
        """Level and key values for /diagnostics at time ``now`` (same clock as the stamps).

        STALE: no accepted observation yet, or none for ``stale_timeout`` s.
        ERROR: the risk detector's flag is raised.
        WARN: the detector is counting towards raising, or bad input arrived since the last call.
        OK otherwise.
        """
        bad = self.bad_input_count
        new_bad = bad - self._bad_at_last_status
        self._bad_at_last_status = bad
        acc_now, prev = self.counts["observations_accepted"], self._status_prev
        rate = (acc_now - prev[1]) / (float(now) - prev[0]) if prev is not None and float(now) > prev[0] else math.nan
        self._status_prev = (float(now), acc_now)
        r = self.last_report
        age = math.inf if self.last_obs_time is None else float(now) - self.last_obs_time
        if self.last_obs_time is None:
            level, msg = STALE, "no observation received yet"
        elif age > self.stale_timeout:
            level, msg = STALE, f"no observation for {age:.1f} s (stale_timeout {self.stale_timeout:g} s)"
        elif self.detector.at_risk:
            level, msg = ERROR, f"at risk: {self.detector.name} score {r.risk_score:.4g}"
        elif self.detector.level == RISK_WARN:
            level, msg = WARN, f"risk rising: {self.detector.name} score {r.risk_score:.4g}"
        elif new_bad > 0:
            level, msg = WARN, f"{new_bad} bad input message(s) rejected since last report"
        elif r.chatter > self.chatter_warn:
            level, msg = WARN, (f"command chatter: {r.chatter:.2f} of the last {self.chatter.window} action "
                                f"changes reverse sign (chatter_warn {self.chatter_warn:g})")
        elif self.calibration[0] == UNCALIBRATED:
            level, msg = WARN, f"risk flag not calibrated for model {self.model_id}; run salsa-calibrate"
        else:
            level, msg = OK, f"{r.regime}, rho(I+A) {r.spectral_radius:.4f}"
        if level == STALE and bad:  # STALE must not hide why nothing is evaluated
            msg += f"; {bad} input message(s) rejected, last: {self.last_rejection.detail}"
        c = self.counts
        acc = c["observations_accepted"]
        vals = [
            ("model_id", self.model_id),
            ("detector", self.detector.name),
            ("kernel_backend", self.fast.backend),  # "c": the compiled step; "numpy": the reference/fallback
            ("at_risk", str(bool(self.detector.at_risk))),
            ("risk_level", str(int(self.detector.level))),
            ("raise_threshold", f"{self.risk_config.raise_threshold:g}"),
            ("clear_threshold", f"{self.risk_config.clear_threshold:g}"),
            ("calibration", self.calibration[0]),
            ("calibration_detail", self.calibration[1]),
            ("spectral_radius", "nan" if r is None else repr(r.spectral_radius)),
            ("spectral_radius_a", "nan" if r is None else repr(r.spectral_radius_a)),
            ("max_imag", "nan" if r is None else repr(r.max_imag)),
            ("regime", "" if r is None else r.regime),
            ("kreiss_last", repr(self.kreiss_last)),
            ("action_spectral_radius", "nan" if r is None else repr(r.action_spectral_radius)),
            ("manifold_gap", "nan" if r is None else repr(r.manifold_gap)),
            ("action_residual_norm", repr(self.last_residual_norm)),
            ("forecast_time_to_exit", "nan" if r is None else repr(r.forecast_time_to_exit)),
            ("forecast_exit_probability", "nan" if r is None else repr(r.forecast_exit_probability)),
            *self._greybox_diagnostics(),
            ("chatter", "nan" if r is None else repr(r.chatter)),
            ("chatter_warn", f"{self.chatter_warn:g}"),
            ("seconds_since_observation", f"{age:.3f}" if math.isfinite(age) else "inf"),
            ("evaluation_rate_hz", f"{rate:.1f}"),
            ("bad_input_count", str(bad)),
        ]
        vals += [(k, str(v)) for k, v in c.items()]
        vals += [(f"rejected_observation_{k}", str(v)) for k, v in self.rejections["observation"].items()]
        vals += [(f"rejected_action_{k}", str(v)) for k, v in self.rejections["action"].items()]
        vals += [(f"rejected_episode_{k}", str(v)) for k, v in self.rejections["episode"].items()]
        vals += [("compute_time_us_mean", f"{self._compute_us_sum / acc:.1f}" if acc else "nan"),
                 ("compute_time_us_max", f"{self._compute_us_max:.1f}"),
                 ("kreiss_worker_us_mean", f"{self._kreiss_us_sum / c['kreiss_computed']:.1f}"
                  if c["kreiss_computed"] and self._kreiss_us_sum else "nan"),
                 ("last_rejection", "" if self.last_rejection is None else self.last_rejection.detail)]
        return Health(level, msg, vals)
