# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Held sensor readings in the danger forecast: what the controller sees is not always the state.

A frozen or sample-and-hold sensor repeats its last value bit for bit; a live sensor with
noise never does (``forecast.usable_transitions`` rests on the same fact). While readings
are held, two things the plain forecast assumes are false:

1. **The state has moved on from the reading.** The forecast starts from the last fresh
   reading propagated through the plant with the executed actions since (``dead_reckon``).
2. **The controller acts on the held value.** The danger of a frozen sensor is what the
   policy does while it is blind, so the forecast's policy sees readings held on the
   pattern of the last ``window`` steps, continued (``replay``: with its period where it has
   one, else cyclically): the sensor is forecast to keep behaving as it did over the last
   second, as the grey-box identifier forecasts the plant's gain and offset to persist.

Where no reading in the window repeats (every nominal step of a live sensor), both are the
identity: the forecast is the plain one to the bit. What this does not model: a delayed
sensor (new values, late) and a frozen one that never refreshes (the dead reckoning then
runs on the plant model alone for as long as it lasts).

Functions on arrays, batched over leading dimensions; ``HoldTracker`` is the online state of
one stream (tested to give the batched numbers).
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

HOLD_WINDOW = 20
"""Steps of the refresh pattern the forecast replays (1 s at Pendulum's 20 Hz; a multiple of 2, 4, 5 and 10)."""
HOLD_MEMORY = 1000
"""Held readings whose executed actions a ``HoldTracker`` keeps (50 s at 20 Hz). A sensor frozen for longer
costs no more memory: the tracker keeps the state its roll has reached instead, so a change of the plant's
parameters after that rolls on from there, not from the fresh reading (the forecast's parameters do not change
during a run of held readings: ``forecast.HeldReadingForecaster``). Without a bound a sensor frozen for good
grew the tracker by 7 MB an hour at 20 Hz."""


def fresh_flags(obs) -> np.ndarray:
    """(..., T) bool: reading t is fresh (it differs from reading t - 1 in some component; t = 0 is fresh).

    A non-finite reading is not fresh: the controller cannot have acted on it as a new value.
    """
    o = np.asarray(obs, dtype=np.float64)
    same = (o[..., 1:, :] == o[..., :-1, :]).all(axis=-1)
    fresh = np.concatenate([np.ones(o.shape[:-2] + (1,), bool), ~same], axis=-1)
    return fresh & np.isfinite(o).all(axis=-1)


def pattern_history(fresh, window: int = HOLD_WINDOW) -> np.ndarray:
    """(..., T, window) the fresh flags of steps t - window + 1 .. t (oldest first); before step 0: fresh."""
    f = np.asarray(fresh, dtype=bool)
    T = f.shape[-1]
    pad = np.concatenate([np.ones(f.shape[:-1] + (window - 1,), bool), f], axis=-1)
    idx = np.arange(T)[:, None] + np.arange(window)[None, :]
    return pad[..., idx]


def pattern_period(history) -> np.ndarray:
    """(...,) int: the shortest period p <= P // 2 the history repeats exactly with (h[p:] == h[:-p]), else P."""
    h = np.asarray(history, dtype=bool)
    P = h.shape[-1]
    period = np.full(h.shape[:-1], P, dtype=np.int64)
    for p in range(P // 2, 0, -1):  # longest first, so the shortest that fits is the one left
        period = np.where((h[..., p:] == h[..., :-p]).all(axis=-1), p, period)
    return period


def replay(history, horizon: int) -> np.ndarray:
    """(..., horizon) the flags forecast for steps t + 1 .. t + horizon: the history's last period continued.

    ``history`` (..., P) holds steps t - P + 1 .. t. Where it repeats with a period p (``pattern_period``),
    step t + k gets the flag of step t + k - p (then t + k - 2p, ...): the pattern continues in phase,
    whether or not p divides P. Where it does not (random holds), p = P: the window replayed cyclically.
    """
    h = np.asarray(history, dtype=bool)
    P = h.shape[-1]
    p = pattern_period(h)[..., None]
    idx = P - p + np.arange(horizon) % p
    return np.take_along_axis(h, idx, axis=-1)


class HoldContext(NamedTuple):
    """What the forecast needs about held readings, per row."""

    start: np.ndarray
    """(..., n) the state estimate the plant is rolled from (the reading itself where it is fresh)."""
    history: np.ndarray
    """(..., P) the fresh flags of the last P steps, oldest first (all True: no held reading)."""


def last_fresh_index(fresh) -> np.ndarray:
    """(..., T) int: the last step <= t whose reading was fresh (t itself where it is; -1: none yet)."""
    f = np.asarray(fresh, dtype=bool)
    T = f.shape[-1]
    idx = np.where(f, np.arange(T), -1)
    return np.maximum.accumulate(idx, axis=-1)


def dead_reckon(obs, prev_action, step, fresh=None, params=None) -> np.ndarray:
    """(N, T, n) the state estimate at each step: the last fresh reading rolled on with the executed actions.

    obs (N, T, n) the readings, prev_action (N, T, m) the executed a_{t-1} (row t: the action applied
    after reading t - 1), ``step(s, a[, params])`` the plant's mean, ``params`` (N, T, P) optional: the
    plant parameters estimated at each step (a grey-box identifier's), used for the whole roll from t's
    view. Where reading t is fresh the estimate is reading t, to the bit.
    """
    o = np.asarray(obs, dtype=np.float64)
    pa = np.asarray(prev_action, dtype=np.float64)
    N, T, n = o.shape
    f = fresh_flags(o) if fresh is None else np.asarray(fresh, bool)
    last = last_fresh_index(f)
    lag = np.where(last >= 0, np.arange(T)[None, :] - last, 0)   # steps since the last fresh reading
    out = o.copy()
    rows = np.flatnonzero(lag.ravel() > 0)
    if not rows.size:
        return out
    ni, ti = np.unravel_index(rows, (N, T))
    li = last[ni, ti]
    s = o[ni, li].copy()
    pp = None if params is None else np.asarray(params, dtype=np.float64)[ni, ti]
    d = lag[ni, ti]
    for k in range(1, int(d.max()) + 1):
        go = d >= k
        a = pa[ni[go], li[go] + k]                                  # the action applied after step li + k - 1
        with np.errstate(all="ignore"):
            s[go] = step(s[go], a) if pp is None else step(s[go], a, pp[go])
    out[ni, ti] = s
    return out


class HoldTracker:
    """The online view of one stream: its fresh flags and the state estimate (``HoldContext``) at each step.

    ``observe(obs, prev_action, follows)`` every observation (``follows`` False: the stream broke, the
    reading is taken as fresh); ``context(step, params)`` the current ``HoldContext``; ``reset()`` at an
    episode's start.
    """

    def __init__(self, window: int = HOLD_WINDOW):
        if isinstance(window, bool) or int(window) != window or not 1 <= int(window) <= 10000:
            raise ValueError(f"hold window must be an int in [1, 10000] steps, got {window!r}")
        self.window = int(window)
        self.reset()

    def reset(self) -> None:
        self._last: Optional[np.ndarray] = None     # the previous reading
        self._base: Optional[np.ndarray] = None     # where the roll starts: the last fresh reading (or HOLD_MEMORY)
        self._since: list = []                      # executed actions applied after the last fresh reading
        self._rolled = None                         # (state, actions applied, params, step) of the last context
        self._hist = np.ones(self.window, bool)
        self.held = 0
        """Readings taken as held (a repeat of the previous one) this episode."""

    def observe(self, obs, prev_action, follows: bool = True) -> None:
        o = np.array(obs, dtype=np.float64).reshape(-1)
        repeat = self._last is not None and bool(follows) and np.array_equal(o, self._last)
        fresh = bool(np.isfinite(o).all()) and not repeat
        self._last = o
        self._hist = np.roll(self._hist, -1)
        self._hist[-1] = fresh
        if fresh:
            self._base, self._since, self._rolled = o, [], None
        else:
            self.held += 1
            self._since.append(np.array(prev_action, dtype=np.float64).reshape(-1))

    @property
    def kept(self) -> int:
        """Count the executed actions kept for the dead reckoning (at most HOLD_MEMORY after each context)."""
        return len(self._since)

    @property
    def clear(self) -> bool:
        """No held reading in the window: the forecast needs no context (it would be the plain one, to the bit)."""
        return bool(self._hist.all())

    def context(self, step, params=None) -> HoldContext:
        """Return the current ``HoldContext`` (start (n,), history (P,)); ``step``: the plant's mean (dead_reckon).

        The roll goes on from the last context's state while the step and its params are the same (they are
        through a run of held readings), so a sensor frozen for long costs one plant step per call, not one per
        held step; the numbers are those of rolling from the fresh reading each time (and past HOLD_MEMORY held
        readings, from the state the roll had reached: the same numbers while the params stay the same).
        """
        key = None if params is None else np.array(params, dtype=np.float64)
        r = self._rolled
        same_params = r is not None and (key is None if r[2] is None else key is not None and np.array_equal(r[2], key))
        if same_params and r[3] == step:
            s, done = r[0], r[1]
        else:
            s, done = (self._base if self._base is not None else self._last).copy(), 0
        for a in self._since[done:]:
            with np.errstate(all="ignore"):
                s = (step(s[None], a[None]) if key is None else step(s[None], a[None], key[None]))[0]
        if len(self._since) > HOLD_MEMORY:  # rebase the roll on the state reached (HOLD_MEMORY)
            self._base, self._since = s.copy(), []
        self._rolled = (s, len(self._since), key, step)
        return HoldContext(s.copy(), self._hist.copy())
