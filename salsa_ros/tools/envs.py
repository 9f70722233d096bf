# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Gymnasium environments used by salsa_ros, registered under ``salsa/``.

``salsa/Pendulum-v0``
    Pendulum-v1 dynamics with gravity ``g``, mass ``m`` and length ``l`` as
    constructor arguments, changeable at runtime with ``set_params`` (the sim
    node's fault injection). 200-step limit.
``salsa/ContinuousCartPole-v0``
    CartPole-v1 with a continuous action a in [-1, 1] and force a * force_mag.
    +1 per step, 1000-step limit (so a return of 1000 is the maximum).
``salsa/LunarLanderHover-v0``
    LunarLanderContinuous with the paper's hovering reward (appendix
    'Modified LunarLander Environment for Hovering'); see ``LunarLanderHover``.

Importing this module registers the three ids (idempotently). ``make_env``
builds any gymnasium id, the ``salsa/`` ones included, and every tool (salsa-train,
salsa-eval, salsa-eval baseline, salsa-distill, salsa-calibrate, the sim node) names
its environment through ``resolve_env_id``:

* a registered id: ``Pendulum-v1``, ``salsa/Pendulum-v0``, or any id a package you
  installed registers;
* gymnasium's ``module:Id`` form for your own environment: ``my_envs:PointMass-v0``
  imports the module ``my_envs`` (from the working directory or PYTHONPATH) and
  expects it to register ``PointMass-v0`` when imported (``gymnasium.register(...)``
  at module level). The same string goes into the model file's ``env_id``, so later
  tools re-import the module by themselves (docs/own_system.md).

An unknown id, namespace or module, or a module that registers nothing under
the name, raises ``EnvIdError`` with one line saying which and what exists.
"""
from __future__ import annotations

import difflib
import importlib
import math
import sys

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.envs.classic_control.pendulum import PendulumEnv

PENDULUM_ID = "salsa/Pendulum-v0"
CARTPOLE_ID = "salsa/ContinuousCartPole-v0"
HOVER_ID = "salsa/LunarLanderHover-v0"


# --- Pendulum -------------------------------------------------------------------
class ParamPendulum(PendulumEnv):
    """Pendulum-v1 with settable gravity, mass and length.

    The dynamics are gymnasium's unchanged (one semi-implicit Euler step):

        thdot' = clip(thdot + (3 g / (2 l) sin th + 3 / (m l^2) u) dt, -8, 8)
        th'    = th + thdot' dt,    dt = 0.05, u in [-2, 2]

    Parameters
    ----------
    g, m, l : float
        Gravity, mass and length (Pendulum-v1 defaults 10, 1, 1).
    randomize : dict or None
        Domain randomisation for training, e.g. ``{"g": [9, 13], "m": [0.8, 1.5]}``:
        at every reset each named parameter is drawn uniformly from its range
        with the environment's own seeded generator (so a seeded reset is
        reproducible). Parameters not named keep ``g``/``m``/``l``.
    render_mode : str or None
        Passed to PendulumEnv.

    """

    def __init__(self, g: float = 10.0, m: float = 1.0, l: float = 1.0,  # noqa: E741 (Pendulum-v1's keyword)
                 randomize: dict | None = None, render_mode: str | None = None):
        super().__init__(render_mode=render_mode, g=10.0)
        self.set_params(g=g, m=m, l=l)
        self._nominal = self.get_params()
        self._randomize = {}
        for name, bounds in (randomize or {}).items():
            if name not in ("g", "m", "l"):
                raise ValueError(f"randomize: unknown pendulum parameter {name!r} (g, m or l)")
            lo, hi = (float(b) for b in bounds)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"randomize: {name} needs finite [low, high] with low <= high, got {bounds!r}")
            if name in ("m", "l") and lo <= 0:
                raise ValueError(f"randomize: {name} must stay > 0, got {bounds!r}")
            self._randomize[name] = (lo, hi)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        if self._randomize:
            # Drawn after the state so the initial state of a seed is the same with and without randomisation.
            drawn = {k: float(self.np_random.uniform(lo, hi)) for k, (lo, hi) in self._randomize.items()}
            self.set_params(**{**self._nominal, **drawn})
            info = {**info, "params": self.get_params()}
        return obs, info

    def set_params(self, g: float | None = None, m: float | None = None,
                   l: float | None = None) -> dict:  # noqa: E741 (Pendulum-v1's keyword)
        """Change physical parameters now (takes effect on the next step).

        Arguments left as None keep their value. Returns the parameters in force.
        """
        for name, value in (("g", g), ("m", m), ("l", l)):
            if value is None:
                continue
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"pendulum parameter {name!r} must be finite, got {value!r}")
            if name in ("m", "l") and v <= 0:
                raise ValueError(f"pendulum parameter {name!r} must be > 0, got {value!r}")
            setattr(self, name, v)
        return self.get_params()

    def get_params(self) -> dict:
        return {"g": float(self.g), "m": float(self.m), "l": float(self.l)}


# --- CartPole --------------------------------------------------------------------
class ContinuousCartPole(CartPoleEnv):
    """CartPole-v1 physics with a continuous force a * force_mag, a in [-1, 1].

    Actions outside [-1, 1] are clipped. Termination (|x| > 2.4 or
    |theta| > 12 deg) and reward (+1 per step, the terminating step included)
    are CartPole-v1's; the time limit is set at registration (1000 steps).

    Parameters
    ----------
    force_mag : float
        Force at |a| = 1 in newtons (CartPole's 10).
    render_mode : str or None
        Passed to CartPoleEnv.

    """

    def __init__(self, force_mag: float = 10.0, render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        if not (math.isfinite(float(force_mag)) and float(force_mag) > 0):
            raise ValueError(f"force_mag must be a positive number, got {force_mag!r}")
        self.force_mag = float(force_mag)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    _PARAMS = ("gravity", "masscart", "masspole", "length", "force_mag")

    def set_params(self, **params) -> dict:
        """Change gravity, masscart, masspole, length (half pole) or force_mag now."""
        for name, value in params.items():
            if name not in self._PARAMS:
                raise ValueError(f"cartpole has no parameter {name!r}; settable: {self._PARAMS}")
            v = float(value)
            if not math.isfinite(v) or (name != "gravity" and v <= 0):
                raise ValueError(f"cartpole parameter {name!r} must be finite (and > 0), got {value!r}")
            setattr(self, name, v)
        self.total_mass = self.masspole + self.masscart
        self.polemass_length = self.masspole * self.length
        return self.get_params()

    def get_params(self) -> dict:
        return {k: float(getattr(self, k)) for k in self._PARAMS}

    def step(self, action):
        assert self.state is not None, "Call reset before using step method."
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,) or not np.isfinite(a[0]):
            raise ValueError(f"action must be one finite number, got {action!r}")
        force = float(np.clip(a[0], -1.0, 1.0)) * self.force_mag
        x, x_dot, theta, theta_dot = self.state
        costheta, sintheta = math.cos(theta), math.sin(theta)
        # Same equations as gymnasium's CartPoleEnv.step (Florian 2005).
        temp = (force + self.polemass_length * theta_dot ** 2 * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta ** 2 / self.total_mass))
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        if self.kinematics_integrator == "euler":
            x, x_dot = x + self.tau * x_dot, x_dot + self.tau * xacc
            theta, theta_dot = theta + self.tau * theta_dot, theta_dot + self.tau * thetaacc
        else:  # semi-implicit euler
            x_dot = x_dot + self.tau * xacc
            x = x + self.tau * x_dot
            theta_dot = theta_dot + self.tau * thetaacc
            theta = theta + self.tau * theta_dot
        self.state = np.array((x, x_dot, theta, theta_dot), dtype=np.float64)
        terminated = bool(abs(x) > self.x_threshold or abs(theta) > self.theta_threshold_radians)
        if not terminated:
            reward = 1.0
        elif self.steps_beyond_terminated is None:
            self.steps_beyond_terminated = 0
            reward = 1.0
        else:
            if self.steps_beyond_terminated == 0:
                gym.logger.warn("step() called after terminated=True; call reset()")
            self.steps_beyond_terminated += 1
            reward = 0.0
        if self.render_mode == "human":
            self.render()
        return np.array(self.state, dtype=np.float32), reward, terminated, False, {}


# --- LunarLander hovering -----------------------------------------------------------
HOVER_TARGET_Y = 0.2
"""Target height (observation units) of the hovering shaping term."""
HOVER_SURVIVAL_BONUS = 0.2
"""Reward per step survived."""
HOVER_FAILURE_PENALTY = -300.0
"""Reward of the step that crashes, leaves the screen sideways or touches the ground."""


def hover_shaping(x: float, y: float) -> float:
    """Return the hovering potential: -100 sqrt(x^2 + (y - 0.2)^2) (observation units)."""
    return -100.0 * math.sqrt(x * x + (y - HOVER_TARGET_Y) ** 2)


def engine_powers(action) -> tuple[float, float]:
    """Return the (main, side) engine power LunarLanderContinuous uses for ``action``.

    Main fires for a[0] > 0 at (clip(a[0], 0, 1) + 1) / 2 in [0.5, 1]; the side
    engines fire for |a[1]| > 0.5 at clip(|a[1]|, 0.5, 1). Same as
    gymnasium's LunarLander.step, after it clips the action to [-1, 1].
    """
    p = engine_power_batch(np.asarray(action, dtype=np.float64).reshape(-1)[:2])
    return float(p[0]), abs(float(p[1]))


def engine_power_batch(action) -> np.ndarray:
    """Return (..., 2): the main engine's power and the side engines' signed power for actions (..., 2).

    ``engine_powers`` batched, the side power signed as a[1] (which side fires): the actuator map of
    LunarLander.step, with its dead zones (main off for a[0] <= 0, side off for |a[1]| <= 0.5) and its
    jumps to half power, which a polynomial in the raw action cannot represent.
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    main = np.where(a[..., 0] > 0.0, (np.clip(a[..., 0], 0.0, 1.0) + 1.0) * 0.5, 0.0)
    side = np.where(np.abs(a[..., 1]) > 0.5, np.sign(a[..., 1]) * np.clip(np.abs(a[..., 1]), 0.5, 1.0), 0.0)
    return np.stack([main, side], axis=-1)


def hover_reward(prev_shaping: float | None, obs, action, failed: bool) -> tuple[float, float]:
    """One step of the hovering reward; returns (reward, shaping of ``obs``).

    reward = [shaping(s') - shaping(s)] + 0.2 - 0.3 m_power - 0.03 s_power,
    or -300 on a failing step. The shaping difference is 0 on the first step
    (``prev_shaping`` None), as in LunarLander.
    """
    shaping = hover_shaping(float(obs[0]), float(obs[1]))
    if failed:
        return HOVER_FAILURE_PENALTY, shaping
    m_power, s_power = engine_powers(action)
    reward = 0.0 if prev_shaping is None else shaping - prev_shaping
    reward += HOVER_SURVIVAL_BONUS - 0.30 * m_power - 0.03 * s_power
    return reward, shaping


try:
    from gymnasium.envs.box2d.lunar_lander import LunarLander as _LunarLander
except (ImportError, gym.error.DependencyNotInstalled) as _e:  # box2d missing: only the hover env fails
    _BOX2D_ERROR = str(_e)

    class _LunarLander(gym.Env):
        def __init__(self, *args, **kwargs):
            raise gym.error.DependencyNotInstalled(
                f"{HOVER_ID} needs Box2D (pip install 'gymnasium[box2d]'): {_BOX2D_ERROR}")


class LunarLanderHover(_LunarLander):
    """LunarLanderContinuous with the paper's hovering reward.

    The physics, observation, action space, dispersion noise and seeding are
    gymnasium's LunarLander(continuous=True) unchanged; only the reward and
    the end of an episode are replaced. Per step, with (x, y) = obs[0:2]:

        shaping_t = -100 sqrt(x_t^2 + (y_t - 0.2)^2)
        r_t = (shaping_t - shaping_{t-1}) + 0.2 - 0.30 m_power - 0.03 s_power

    and r_t = -300 with ``terminated`` on a failing step: the lander body
    touches anything (LunarLander's crash), |x| >= 1 (out of bounds), either
    leg touches the ground, or the body has come to rest (it can only rest
    on the ground). There is no leg-contact reward and no landing bonus.

    Choice of shaping form: it is applied as a difference of successive
    values, as LunarLander applies its own shaping. This is potential-based
    shaping (Ng et al., 1999), so it guides the agent towards (0, 0.2)
    without changing which policies are optimal, and a return stays
    comparable in scale with LunarLander's (the shaping sums to
    shaping_T - shaping_0 rather than growing with episode length). The
    paper's formula gives only the potential; its appendix describes the
    modification as a change to LunarLander's shaping term, which is a
    difference. The stock velocity and angle shaping terms are dropped:
    the paper's shaping is the position term alone. Fuel penalties are
    LunarLander's (0.30 per unit main power, 0.03 per unit side power).

    Parameters
    ----------
    **kwargs
        LunarLander's (gravity, enable_wind, wind_power, turbulence_power,
        render_mode); ``continuous`` is always True.

    """

    def __init__(self, **kwargs):
        kwargs.pop("continuous", None)
        super().__init__(continuous=True, **kwargs)
        self._hover_prev_shaping: float | None = None

    def set_params(self, gravity: float | None = None, wind_power: float | None = None,
                   turbulence_power: float | None = None, enable_wind: bool | None = None) -> dict:
        """Change gravity (applied to the running world at once) or the wind settings."""
        if gravity is not None:
            g = float(gravity)
            if not (math.isfinite(g) and g < 0):
                raise ValueError(f"gravity must be a finite negative number, got {gravity!r}")
            self.gravity = g
            if getattr(self, "world", None) is not None:
                self.world.gravity = (0.0, g)
        for name, value in (("wind_power", wind_power), ("turbulence_power", turbulence_power)):
            if value is not None:
                setattr(self, name, float(value))
        if enable_wind is not None:
            self.enable_wind = bool(enable_wind)
        return self.get_params()

    def get_params(self) -> dict:
        return {"gravity": float(self.gravity), "wind_power": float(self.wind_power),
                "turbulence_power": float(self.turbulence_power), "enable_wind": bool(self.enable_wind)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # LunarLander.reset ends with one step of zero action, which calls
        # self.step and so sets the first shaping value.
        self._hover_prev_shaping = None
        return super().reset(seed=seed, options=options)

    def step(self, action):
        obs, _stock_reward, stock_terminated, truncated, info = super().step(action)
        ground = bool(self.legs[0].ground_contact or self.legs[1].ground_contact)
        crashed = bool(self.game_over)
        out_of_bounds = bool(abs(obs[0]) >= 1.0)
        at_rest = not self.lander.awake
        failed = crashed or out_of_bounds or ground or at_rest
        reward, self._hover_prev_shaping = hover_reward(self._hover_prev_shaping, obs, action, failed)
        info = dict(info, crashed=crashed, out_of_bounds=out_of_bounds, ground_contact=ground)
        return obs, float(reward), bool(failed or stock_terminated), truncated, info


# --- registration ------------------------------------------------------------------------
_SPECS = {
    PENDULUM_ID: dict(entry_point="salsa_ros.tools.envs:ParamPendulum", max_episode_steps=200),
    CARTPOLE_ID: dict(entry_point="salsa_ros.tools.envs:ContinuousCartPole", max_episode_steps=1000,
                      reward_threshold=1000.0),
    HOVER_ID: dict(entry_point="salsa_ros.tools.envs:LunarLanderHover", max_episode_steps=1000),
}


def register_envs() -> list[str]:
    """Register the ``salsa/`` environments with gymnasium (safe to call twice)."""
    for env_id, spec in _SPECS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, **spec)
    return list(_SPECS)


class EnvIdError(ValueError):
    """An environment id that names nothing: its message is one line, fit for a command line."""


def _registered_namespaces() -> list[str]:
    return sorted({i.split("/", 1)[0] for i in gym.registry if "/" in i})


def resolve_env_id(env_id: str) -> str:
    """Return the registered id that ``env_id`` names, importing its module for the ``module:Id`` form.

    Parameters
    ----------
    env_id : str
        ``Id`` (``[namespace/]Name-vN``, registered) or ``module:Id`` (``module`` is imported first,
        as gymnasium.make does, and must register ``Id``).

    Returns
    -------
    str
        The id as registered (without the module part).

    Raises
    ------
    EnvIdError
        One line: the module cannot be imported (with the reason), the namespace or the id is
        not registered (with the close matches and, for a module, what it registered).

    Examples
    --------
    >>> resolve_env_id("salsa/Pendulum-v0")
    'salsa/Pendulum-v0'
    >>> resolve_env_id("salsa_ros.tools.envs:salsa/ContinuousCartPole-v0")
    'salsa/ContinuousCartPole-v0'

    """
    register_envs()
    if not isinstance(env_id, str) or not env_id.strip():
        raise EnvIdError(f"environment id must be a non-empty string, got {env_id!r}")
    module, sep, name = env_id.strip().rpartition(":")
    if sep and (not module or not name):
        raise EnvIdError(f"environment id {env_id!r}: the form is module:Id, e.g. my_envs:PointMass-v0")
    before = set(gym.registry)
    if module:
        if "" not in sys.path and "." not in sys.path:  # as `python -m`: the working directory is importable
            sys.path.append("")
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            missing = e.name or module
            if module.startswith(missing):
                raise EnvIdError(f"environment {env_id!r}: cannot import module {missing!r} (is it in the "
                                 f"working directory or on PYTHONPATH?)") from None
            raise EnvIdError(f"environment {env_id!r}: importing module {module!r} failed: it needs "
                             f"{missing!r}, which is not installed") from None
        except Exception as e:  # the user's module raised while importing: say where, in one line
            raise EnvIdError(f"environment {env_id!r}: importing module {module!r} failed: "
                             f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from None
    if name in gym.registry:
        return name
    close = difflib.get_close_matches(name, list(gym.registry), n=3, cutoff=0.6)
    if module:
        added = sorted(set(gym.registry) - before)
        what = f"; it registered {added}" if added else (f"; close registered ids: {close}" if close else "")
        raise EnvIdError(f"environment {env_id!r}: module {module!r} was imported but does not register "
                         f"{name!r}{what} (call gymnasium.register(id={name!r}, entry_point=...) in it)")
    ns = name.split("/", 1)[0] if "/" in name else None
    if ns is not None and ns not in _registered_namespaces():
        raise EnvIdError(f"environment {env_id!r}: namespace {ns!r} is not registered "
                         f"(registered: {_registered_namespaces()}); for your own module use module:Id")
    hint = f" (did you mean {close}?)" if close else ""
    raise EnvIdError(f"environment {env_id!r} is not registered{hint}; for your own environment use "
                     f"module:Id (docs/own_system.md)")


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make(env_id, **kwargs)`` with the ``salsa/`` ids registered and ``env_id`` resolved.

    ``env_id`` may be any registered id or ``module:Id`` (see ``resolve_env_id``; an
    unknown one raises ``EnvIdError``); kwargs go to the environment's
    constructor (for example ``g=15.0, m=1.1`` for ``salsa/Pendulum-v0``).
    Stock ``Pendulum-v1`` also accepts ``m`` and ``l``: they are set on the
    unwrapped env after construction.
    """
    env_id = resolve_env_id(env_id)
    extra = {}
    if env_id.startswith("Pendulum-"):
        extra = {k: kwargs.pop(k) for k in ("m", "l") if k in kwargs}
    env = gym.make(env_id, **kwargs)
    for k, v in extra.items():
        setattr(env.unwrapped, k, float(v))
    return env


def env_dt(env: gym.Env) -> float | None:
    """Return the seconds one ``step`` advances the environment, where it says; else None.

    ``dt`` (classic control, MuJoCo, most user envs), ``tau`` (CartPole), or ``1 / FPS`` of the
    Box2D environments (LunarLander, BipedalWalker step their world by ``1.0 / FPS``). ``render_fps``
    is not taken: it is a drawing rate (Pendulum draws at 30 fps and steps 0.05 s).
    """
    base = env.unwrapped
    for name in ("dt", "tau"):
        v = getattr(base, name, None)
        if isinstance(v, (int, float)) and math.isfinite(v) and v > 0:
            return float(v)
    mod = sys.modules.get(type(base).__module__)
    fps = getattr(mod, "FPS", None)
    box2d = mod is not None and mod.__name__.startswith("gymnasium.envs.box2d")
    if box2d and isinstance(fps, (int, float)) and fps > 0:
        return 1.0 / float(fps)
    return None


def set_env_params(env: gym.Env, **params) -> dict:
    """Change physical parameters of a running env (``set_params`` or attributes)."""
    base = env.unwrapped
    if hasattr(base, "set_params"):
        return base.set_params(**params)
    for k, v in params.items():
        if not hasattr(base, k):
            raise ValueError(f"{type(base).__name__} has no parameter {k!r}")
        setattr(base, k, float(v))
    return {k: getattr(base, k) for k in params}


register_envs()
