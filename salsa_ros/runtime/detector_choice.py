# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Which risk detector a monitor runs: the built-in ``rho_persistence``, the lookup by name, the calibration state.

Risk detectors sit behind one seam, ``make_detector(name, config)``; a detector has ``name``,
``update(report) -> score`` (called once per accepted observation with the stability fields of the
report filled in), ``at_risk``, ``level``, ``reconfigure(config)`` and ``reset()``. Only
``rho_persistence`` (``salsa_ros.runtime.risk.RiskFlag`` on rho(I + A_t)) lives here; other names
are looked up in ``salsa_ros.runtime.detectors``. ``calibration_state`` says whether the thresholds in
use are the ones salsa-calibrate wrote for the model (the monitor's diagnostics show it).

Apart from the monitor (``salsa_ros.runtime.monitor_core``) so that choosing a detector does not need
the monitor, and the monitor does not carry the calibration files' bookkeeping.
"""
from __future__ import annotations

import os

from salsa_ros.runtime.risk import RiskConfig, RiskFlag


class RhoPersistenceDetector:
    """rho(I + A_t) through RiskFlag: raise after raise_steps above, clear after clear_steps below."""

    name = "rho_persistence"

    def __init__(self, config: RiskConfig):
        self.flag = RiskFlag(config)

    def update(self, report) -> float:
        score = float(report.spectral_radius)
        self.flag.update(score)
        return score

    @property
    def at_risk(self) -> bool:
        return self.flag.at_risk

    @property
    def level(self) -> int:
        return self.flag.level

    @property
    def config(self) -> RiskConfig:
        return self.flag.config

    def reconfigure(self, config: RiskConfig) -> None:
        self.flag.reconfigure(config)

    def reset(self) -> None:
        self.flag.reset()


DEFAULT_RISK = RiskConfig(raise_threshold=1.40, clear_threshold=1.40, raise_steps=3, clear_steps=5)
"""The risk thresholds when nobody set them: rho_persistence raises after rho(I + A_t) > 1.40 for 3 steps.

Chosen from data (bench/default_risk_threshold.py, bench/results/default_risk_threshold.json): the largest
of the thresholds salsa-calibrate sets at 5% of nominal episodes (every phase, swing-up included) for the
shipped Pendulum (1.372) and CartPole (1.064) models, rounded up to 0.05. It is not a calibration for any
model (the old default, 1.0 for 3 steps, raised on every nominal Pendulum episode), so a monitor running it
says so in its diagnostics (WARN "risk flag not calibrated"); docs/calibration.md."""
CALIBRATED, MANUAL, UNCALIBRATED = "calibrated", "set by hand", "not calibrated"


_CAL_DOCS: dict = {}


def _calibration_doc_cached(calibration_file) -> dict:
    """Return the calibration document, parsed once per file version (monitors are rebuilt on reconfigure)."""
    try:
        from salsa_ros.runtime.detectors import load_calibration_doc, resolve_calibration_path
        path = os.path.abspath(resolve_calibration_path(calibration_file))
        key = (path, os.stat(path).st_mtime_ns)
        if key not in _CAL_DOCS:
            _CAL_DOCS[key] = load_calibration_doc(path)
        return _CAL_DOCS[key]
    except (ValueError, ImportError, OSError):
        return {}


def calibration_state(model_id: str, detector: str, config: RiskConfig, calibration_file=None) -> tuple:
    """Say whether the risk flag's thresholds are calibrated for this model: (state, detail).

    CALIBRATED: the calibration file (``calibration_file``, else config/early_warning.yaml) was made for
    ``model_id``, has ``detector`` and its threshold is the one in use (to 1e-3, a params file's rounding);
    MANUAL: no such calibration, but the thresholds were set (the monitor cannot tell a hand calibration
    from a guess); UNCALIBRATED: the built-in DEFAULT_RISK with no calibration for it.
    """
    where = calibration_file or "config/early_warning.yaml"
    doc = _calibration_doc_cached(calibration_file)
    p = doc.get("detectors", {}).get(detector) if str(doc.get("model_id")) == str(model_id) else None
    if isinstance(p, dict) and p.get("threshold") is not None:
        thr = float(p["threshold"])
        if abs(thr - config.raise_threshold) <= 1e-3 * max(1.0, abs(thr)):
            return CALIBRATED, f"{detector} calibrated for model {model_id} ({where})"
    default = (config.raise_threshold, config.clear_threshold, config.raise_steps, config.clear_steps) == (
        DEFAULT_RISK.raise_threshold, DEFAULT_RISK.clear_threshold, DEFAULT_RISK.raise_steps, DEFAULT_RISK.clear_steps)
    if default:
        return UNCALIBRATED, f"built-in default thresholds; no calibration of {detector} for model {model_id}"
    return MANUAL, f"thresholds set by hand; no calibration of {detector} at them for model {model_id} ({where})"


def available_detectors() -> list[str]:
    names = [RhoPersistenceDetector.name]
    try:
        from salsa_ros.runtime import detectors  # written later; optional
        names += [n for n in getattr(detectors, "MONITOR_DETECTORS", ()) + getattr(detectors, "FORECAST_DETECTORS", ())
                  if n not in names]
    except ImportError:
        pass
    return names


def make_detector(name: str, config: RiskConfig, model=None, calibration_file: str | None = None, forecaster=None):
    """Return the risk detector called ``name`` (ValueError naming the known ones if unknown).

    Detectors other than the built-in ``rho_persistence`` come from
    ``salsa_ros.runtime.detectors``; they need the model (their features use its
    networks) and the calibration file (``config/early_warning.yaml`` by default),
    which must have been made for this model.
    """
    config.validate()
    if name == RhoPersistenceDetector.name:
        return RhoPersistenceDetector(config)
    from salsa_ros.runtime import detectors
    if name in getattr(detectors, "FORECAST_DETECTORS", ()):  # the danger channel: reads report.forecast_*
        cal = detectors.load_calibration(calibration_file, model_id=getattr(model, "model_id", None)) \
            if calibration_file else {}
        return detectors.make_forecast_detector(name, config, model=model, calibration=cal,
                                                arm_steps=getattr(forecaster, "arm_steps", None),
                                                arm=getattr(forecaster, "arm_rule", None))
    if name not in detectors.MONITOR_DETECTORS:
        raise ValueError(f"unknown detector {name!r}; known: {available_detectors()}")
    cal = detectors.load_calibration(calibration_file or None, model_id=getattr(model, "model_id", None))
    return detectors.make_detector(name, config, model=model, calibration=cal)


def _forecast_detectors() -> tuple:
    try:
        from salsa_ros.runtime import detectors
    except ImportError:  # pragma: no cover
        return ()
    return tuple(getattr(detectors, "FORECAST_DETECTORS", ()))
