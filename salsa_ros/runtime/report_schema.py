# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The one table of the stability report's fields, from which every other form is derived.

``msg_defs/msg/StabilityReport.msg`` stays the ROS source of the message (tests/test_report_schema.py
checks this table against it, field by field: name, type, order and comment). Derived from ``FIELDS``:
the monitor node's message conversion (``salsa_ros.ros.nodes.monitor_node``), the recorder's field
kinds and defaults (``salsa_ros.ros.recording``), and the demo's recorded columns (``SCALAR_COLUMNS``).
``salsa_ros.runtime.monitor_core.Report`` has an attribute of every name here (and a few extras).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple


class Field(NamedTuple):
    name: str
    msg_type: str
    """The ROS field type: float64, uint64, int64, uint8, bool, string, float64[]."""
    default: Any
    """The value of a field nobody set (NaN for floats that were not computed)."""
    doc: str
    """The .msg file's comment for the field ('' where it has none)."""

    @property
    def kind(self) -> str:
        """Return the kind letter: f float, u unsigned int, i int, b bool, s string, a float array."""
        return {"float64": "f", "uint64": "u", "uint8": "u", "int64": "i", "bool": "b", "string": "s",
                "float64[]": "a"}[self.msg_type]


FIELDS: tuple[Field, ...] = (
    Field("seq", "uint64", 0, "evaluations since the monitor started"),
    Field("episode", "int64", -1, "episode of s_t from its step tag (salsa:<episode>:<step>); -1 if untagged"),
    Field("step", "int64", -1, "step of s_t within that episode; -1 if untagged"),
    Field("spectral_radius", "float64", math.nan, "rho(I + A_t): > 1 means the latent update is locally unstable"),
    Field("spectral_radius_a", "float64", math.nan, "rho(A_t): what the paper's Algorithm 2 computes"),
    Field("eig_real", "float64[]", (), "Re of the eigenvalues of I + A_t (descending modulus)"),
    Field("eig_imag", "float64[]", (), "Im of the eigenvalues of I + A_t"),
    Field("max_imag", "float64", math.nan, "max |Im lambda(I + A_t)|"),
    Field("regime", "string", "", "stable | oscillatory | unstable (paper Section 3.4)"),
    Field("kreiss", "float64", math.nan,
          "discrete Kreiss constant of I + A_t; NaN: not computed at this step; Inf: rho > 1"),
    Field("risk_level", "uint8", 0, ""),
    Field("at_risk", "bool", False, ""),
    Field("detector", "string", "", "which detector drives at_risk / risk_level"),
    Field("risk_score", "float64", math.nan, "that detector's score at this step"),
    Field("action_spectral_radius", "float64", math.nan,
          "rho(d a_t / d a_{t-1}) at fixed s_t (basis-free counterpart of rho)"),
    Field("manifold_gap", "float64", math.nan,
          "||Enc(Dec(z')) - z'||: how far the update leaves the autoencoder's image"),
    Field("predicted_action", "float64[]", (), "a_t the model predicts for s_t and a_{t-1}, environment units"),
    Field("action_residual", "float64[]", (),
          "observed a_t minus predicted a_t (of the previous step; empty until one is seen)"),
    Field("action_residual_norm", "float64", math.nan, "||action_residual||, NaN until one is seen"),
    Field("chatter", "float64", math.nan,
          "share of sign reversals of the action change over the chatter window (1: alternates every step); "
          "NaN until the window fills"),
    Field("forecast_time_to_exit", "float64", math.nan,
          "seconds until the forecast leaves the safe set; Inf: inside over the whole horizon; "
          "NaN: no forecast at this step"),
    Field("forecast_exit_probability", "float64", math.nan,
          "share of forecast members that leave the safe set within the horizon; NaN: no forecast at this step"),
    Field("compute_time_us", "float64", 0.0,
          "time spent in the monitor's callback on this report (not the Kreiss worker's)"),
    Field("model_id", "string", "", "id of the loaded model file"),
    Field("bad_input_count", "uint64", 0, "rejected messages so far (NaN/Inf, wrong size, ...)"),
)
"""Every field of StabilityReport after its header, in the .msg file's order."""

BY_NAME = {f.name: f for f in FIELDS}

SCALAR_COLUMNS: tuple[str, ...] = tuple(f.name for f in FIELDS if f.kind in "fuib")
"""The numeric scalar fields, in order: the columns a recorded report row holds (after a time column)."""


def scalar_row(msg) -> tuple[float, ...]:
    """Return the numeric scalar fields of a report (message or Report) as floats, in ``SCALAR_COLUMNS`` order."""
    return tuple(float(getattr(msg, c)) for c in SCALAR_COLUMNS)
