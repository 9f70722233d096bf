"""The salsa_ros model file: weights plus metadata in one torch file.

Layout (a plain dict, so ``torch.load(weights_only=True)`` can read it and no
code from the file is ever executed):

    {"format": "salsa_ros.model",
     "schema_version": 1,
     "metadata": "<JSON text>",
     "state_dict": {name: tensor}}

The metadata JSON holds ``config`` (SalsaConfig fields: dimensions, bounds,
latent size, architecture, normalisation), ``env_id``, ``library_version``,
``model_id`` and ``provenance`` (training command, seed, steps, evaluation
returns, autoencoder reconstruction MSE, ...).
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import __version__
from .model import SalsaConfig, SalsaNet, StepResult

FORMAT = "salsa_ros.model"
SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS = (1,)
REQUIRED_METADATA = ("config", "env_id", "library_version", "provenance")


class ModelFileError(ValueError):
    """A model file is missing, unreadable, or does not match what was expected."""


class SalsaModel:
    """A loaded SALSA policy with a numpy interface.

    Inputs may be single vectors or batches over leading dimensions; outputs
    keep the caller's leading shape. Actions are in environment units.
    """

    def __init__(self, net: SalsaNet, metadata: dict):
        # Evaluate in float64: the monitor publishes these values and tests compare
        # them to 1e-9, which float32 rounding (batch-size dependent in BLAS) breaks.
        self.net = copy.deepcopy(net).double().eval()
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.metadata = metadata
        cfg = net.config
        self.config = cfg
        self.obs_dim = cfg.obs_dim
        self.action_dim = cfg.action_dim
        self.latent_dim = cfg.latent_dim
        self.action_low = np.asarray(cfg.action_low, dtype=np.float64)
        self.action_high = np.asarray(cfg.action_high, dtype=np.float64)
        self.reset_action = np.asarray(cfg.reset_action, dtype=np.float64)
        self.model_id = str(metadata.get("model_id", ""))
        self._fast = None

    # --- validation at the edge ---------------------------------------------------
    def _check(self, x, n: int, name: str) -> np.ndarray:
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 0 or a.shape[-1] != n:
            raise ValueError(f"{name} must have last dimension {n}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or Inf")
        return a

    def _prev(self, obs: np.ndarray, prev_action) -> np.ndarray:
        if prev_action is None:
            return np.broadcast_to(self.reset_action, obs.shape[:-1] + (self.action_dim,))
        return self._check(prev_action, self.action_dim, "prev_action")

    def _obs_prev(self, obs, prev_action) -> tuple[np.ndarray, np.ndarray]:
        """Validated obs and prev_action broadcast to one leading shape."""
        o = self._check(obs, self.obs_dim, "obs")
        p = self._prev(o, prev_action)
        try:
            lead = np.broadcast_shapes(o.shape[:-1], p.shape[:-1])
        except ValueError:
            raise ValueError(f"obs {o.shape} and prev_action {p.shape} have incompatible batch shapes") from None
        return (np.broadcast_to(o, lead + o.shape[-1:]), np.broadcast_to(p, lead + p.shape[-1:]))

    @staticmethod
    def _t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.array(a, dtype=np.float64))  # a copy: inputs may be read-only views

    # --- public API -------------------------------------------------------------------
    def step(self, obs, prev_action=None) -> StepResult:
        """One control step; returns numpy arrays (action, A, z, z_next, raw_action_unit)."""
        o, p = self._obs_prev(obs, prev_action)
        with torch.no_grad():
            r = self.net.step(self._t(o), self._t(p))
        return StepResult(*(t.numpy() for t in r))

    def act(self, obs, prev_action=None) -> np.ndarray:
        """The executed action a_t in environment units, (..., m)."""
        return self.step(obs, prev_action).action

    def dynamics(self, obs, prev_action=None) -> np.ndarray:
        """A_t, shape (..., h, h). ``prev_action`` is used only if the network takes it."""
        o = self._check(obs, self.obs_dim, "obs")
        prev_unit = None
        if self.config.dynamics_uses_prev_action:
            o, p = self._obs_prev(o, prev_action)
            with torch.no_grad():
                prev_unit = self.net.to_unit(self._t(p))
        with torch.no_grad():
            return self.net.dynamics_matrix(self._t(o), prev_unit).double().numpy()

    def encode(self, action) -> np.ndarray:
        a = self._check(action, self.action_dim, "action")
        with torch.no_grad():
            return self.net.encode(self.net.to_unit(self._t(a))).double().numpy()

    def decode(self, z) -> np.ndarray:
        """Dec(z) in environment units, not clipped."""
        zz = self._check(z, self.latent_dim, "z")
        with torch.no_grad():
            return self.net.from_unit(self.net.decode(self._t(zz))).double().numpy()

    @property
    def fast(self):
        """The numpy-only single-step evaluator (see salsa_ros.fast_path)."""
        if self._fast is None:
            from .fast_path import FastSalsa
            self._fast = FastSalsa.from_net(self.net)
        return self._fast

    def __repr__(self):
        return (f"SalsaModel(env_id={self.metadata.get('env_id')!r}, obs_dim={self.obs_dim}, "
                f"action_dim={self.action_dim}, latent_dim={self.latent_dim}, model_id={self.model_id!r})")


def _model_id(state_dict: dict, meta_json: str) -> str:
    h = hashlib.sha256(meta_json.encode())
    for k in sorted(state_dict):
        h.update(k.encode())
        h.update(state_dict[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


def save_model(path, net: SalsaNet, env_id: str, provenance: dict | None = None, extra: dict | None = None) -> str:
    """Write ``net`` and its metadata to ``path``; returns the model id."""
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    meta = {
        "config": net.config.to_dict(),
        "env_id": str(env_id),
        "library_version": __version__,
        "provenance": dict(provenance or {}),
    }
    if extra:
        meta.update(extra)
    meta_json = json.dumps(meta, sort_keys=True, default=_json_default)
    meta["model_id"] = _model_id(state, meta_json)
    blob = {"format": FORMAT, "schema_version": SCHEMA_VERSION,
            "metadata": json.dumps(meta, sort_keys=True, default=_json_default), "state_dict": state}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    os.replace(tmp, path)  # never leave a half-written model file behind
    return meta["model_id"]


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"metadata value of type {type(o).__name__} is not JSON-serialisable")


SHIPPED_MODELS_DIR = Path(__file__).resolve().parent / "models"


def resolve_model_path(path) -> Path:
    """``path`` itself if it exists, else a shipped model of that file name.

    Lets ``model_file: pendulum_h3.pt`` (or the repo-relative
    ``salsa_ros/models/pendulum_h3.pt`` of config/*.yaml) work from any working
    directory, including a colcon install where the models sit in site-packages.
    """
    p = Path(path).expanduser()
    if p.exists() or p.is_absolute():  # an absolute path means exactly that file
        return p
    for name in (p.name, p.name + ".pt"):
        cand = SHIPPED_MODELS_DIR / name
        if p.name and cand.is_file():
            return cand
    return p


def read_model_file(path) -> tuple[dict, dict]:
    """Read and validate a model file's structure; returns (metadata, state_dict)."""
    p = resolve_model_path(path)
    if not p.exists():
        shipped = sorted(f.name for f in SHIPPED_MODELS_DIR.glob("*.pt")) if SHIPPED_MODELS_DIR.is_dir() else []
        raise ModelFileError(f"model file not found: {p} (shipped models: {', '.join(shipped) or 'none'})")
    if not p.is_file():
        raise ModelFileError(f"model path is not a file: {p}")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, OSError, ValueError,
            AttributeError, TypeError, KeyError, IndexError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"model file {p} is corrupt, truncated or not a salsa_ros model "
                             f"(torch.load with weights_only=True refused it: {first[:200]})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ModelFileError(f"model file {p} is not a salsa_ros model (no format={FORMAT!r} marker)")
    ver = blob.get("schema_version")
    if ver not in SUPPORTED_SCHEMA_VERSIONS:
        raise ModelFileError(f"model file {p} has schema version {ver!r}; this salsa_ros "
                             f"{__version__} reads {SUPPORTED_SCHEMA_VERSIONS}")
    try:
        meta = json.loads(blob.get("metadata", ""))
    except (TypeError, json.JSONDecodeError) as e:
        raise ModelFileError(f"model file {p} has unreadable metadata: {e}") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"model file {p}: metadata must be a JSON object")
    missing = [k for k in REQUIRED_METADATA if k not in meta]
    if missing:
        raise ModelFileError(f"model file {p}: metadata lacks {missing}")
    state = blob.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelFileError(f"model file {p}: state_dict must map names to tensors")
    return meta, state


def load_model(path, expected_obs_dim: int | None = None, expected_action_dim: int | None = None,
               expected_env_id: str | None = None) -> SalsaModel:
    """Load a SALSA model file safely (never executes code from the file).

    Raises ModelFileError with one clear message for a missing, corrupt or
    truncated file, an unknown schema version, inconsistent weights, or
    dimensions that differ from the ``expected_*`` arguments.
    """
    meta, state = read_model_file(path)
    try:
        cfg = SalsaConfig(**meta["config"])
    except (TypeError, ValueError) as e:
        raise ModelFileError(f"model file {path}: invalid config: {e}") from None
    net = SalsaNet(cfg)
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ModelFileError(f"model file {path}: weights do not match its config "
                             f"(missing {missing[:4]}, unexpected {unexpected[:4]})")
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise ModelFileError(f"model file {path}: weight {k!r} has shape {tuple(state[k].shape)}, "
                                 f"its config implies {tuple(v.shape)}")
        if not torch.all(torch.isfinite(state[k])):
            raise ModelFileError(f"model file {path}: weight {k!r} contains NaN or Inf")
    net.load_state_dict({k: state[k].to(v.dtype) for k, v in expected.items()})
    for name, want, got in (("obs_dim", expected_obs_dim, cfg.obs_dim),
                            ("action_dim", expected_action_dim, cfg.action_dim)):
        if want is not None and int(want) != got:
            raise ModelFileError(f"model file {path} has {name}={got}, expected {want}")
    if expected_env_id is not None and meta["env_id"] != expected_env_id:
        raise ModelFileError(f"model file {path} is for env {meta['env_id']!r}, expected {expected_env_id!r}")
    return SalsaModel(net, meta)


def model_summary(model: SalsaModel) -> dict[str, Any]:
    """The metadata a user wants to see at a glance."""
    m = model.metadata
    return {"model_id": model.model_id, "env_id": m.get("env_id"), "obs_dim": model.obs_dim,
            "action_dim": model.action_dim, "latent_dim": model.latent_dim,
            "library_version": m.get("library_version"), "provenance": m.get("provenance", {})}
