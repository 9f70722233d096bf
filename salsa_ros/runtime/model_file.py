# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The salsa_ros model file: weights plus metadata, readable with numpy alone.

Format (schema 2, ``.npz``): a zip of ``.npy`` arrays, read with
``allow_pickle=False`` so no code from the file is ever executed:

    __format__.npy     uint8 JSON {"format": "salsa_ros.model", "schema_version": 2}
    __metadata__.npy   uint8 JSON: config, env_id, library_version, provenance, model_id
    <weight name>.npy  float32/float64 arrays named as salsa_ros.tools.model.SalsaNet's state dict

The metadata JSON holds ``config`` (SalsaConfig fields: dimensions, bounds,
latent size, architecture, normalisation), ``env_id``, ``library_version``,
``model_id`` and ``provenance`` (training command, seed, steps, evaluation
returns, autoencoder reconstruction MSE, ...).

The reader trusts nothing in the file. Before anything is inflated or
allocated: the config is bounded (``LIMITS``), each zip entry's declared size
is checked against what the config implies, and each array's header (dtype,
shape) is checked before its data is read. Then: real floating dtypes only,
finite values, the action box and normalisation in the weights must equal the
metadata's, and the model id is recomputed from the metadata and weights and
must equal the stored one (a changed weight or metadata field is refused).
Every failure is one line of ``ModelFileError``.

Schema 1 (``.pt``, a torch file) is still read by the tools when torch is
installed (``torch.load(weights_only=True)``); ``salsa-convert-model`` turns
one into schema 2 with its metadata and model id unchanged.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from salsa_ros import __version__
from salsa_ros.runtime.kernel import Kernel

FORMAT = "salsa_ros.model"
SCHEMA_VERSION = 2
SUPPORTED_SCHEMA_VERSIONS = (1, 2)
REQUIRED_METADATA = ("config", "env_id", "library_version", "provenance")
SUFFIX = ".npz"

LIMITS = {
    "obs_dim": 4096,
    "action_dim": 64,
    "latent_dim": 128,
    "hidden_width": 4096,
    "hidden_layers": 8,
    "parameters": 20_000_000,
    "file_bytes": 512 * 2 ** 20,
    "metadata_bytes": 2 ** 20,
}
"""Upper bounds on what a model file may declare, checked before anything is built.

``latent_dim`` 128 is the paper's largest latent (its Humanoid row: h = 32, 64, 128 with a 348-dim state,
17-21 actions, dynamics [400, 200, 100], encoder and decoder [256, 256]: 1.9M parameters at h = 128, whose
dynamics output layer alone has h^2 = 16,384 units). ``parameters`` bounds the total whatever the widths: a
20M-parameter model is 160 MB in float64 (the shipped ones have about 25k), so no file can make the reader
allocate more than that before it is refused."""


class ModelFileError(ValueError):
    """A model file is missing, unreadable, or does not match what was expected."""


@dataclass
class SalsaConfig:
    """Everything needed to rebuild the networks; stored in the model file."""

    obs_dim: int
    """Length of the observation vector s_t."""
    action_dim: int
    """Length of the action vector a_t (m)."""
    latent_dim: int = 3
    """Latent size h; A_t is h x h."""
    action_low: list = field(default_factory=list)
    """Lower action bounds in environment units (length m)."""
    action_high: list = field(default_factory=list)
    """Upper action bounds in environment units (length m)."""
    encoder_hidden: list = field(default_factory=lambda: [40, 40])
    """Encoder hidden sizes (ReLU); the output layer has tanh."""
    decoder_hidden: list = field(default_factory=lambda: [100, 100])
    """Decoder hidden sizes (ReLU); the output layer is linear."""
    dynamics_hidden: list = field(default_factory=lambda: [100, 100, 100])
    """Latent-dynamics network hidden sizes (ReLU)."""
    dynamics_uses_prev_action: bool = False
    """Whether N sees [s_t, u_{t-1}] instead of s_t alone."""
    obs_offset: list = field(default_factory=list)
    """Observations are fed to N as (s - obs_offset) / obs_scale (empty: identity)."""
    obs_scale: list = field(default_factory=list)
    """See obs_offset."""
    reset_action: list = field(default_factory=list)
    """a_{-1} in environment units used at episode start (empty: box centre)."""

    def __post_init__(self):
        m = int(self.action_dim)
        if not self.action_low:
            self.action_low = [-1.0] * m
        if not self.action_high:
            self.action_high = [1.0] * m
        if not self.obs_offset:
            self.obs_offset = [0.0] * int(self.obs_dim)
        if not self.obs_scale:
            self.obs_scale = [1.0] * int(self.obs_dim)
        if not self.reset_action:
            self.reset_action = [(lo + hi) / 2 for lo, hi in zip(self.action_low, self.action_high)]
        self.validate()

    def validate(self):
        def _pos_int(name):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"config field {name!r} must be a positive int, got {v!r}")
        for name in ("obs_dim", "action_dim", "latent_dim"):
            _pos_int(name)
            if getattr(self, name) > LIMITS[name]:
                raise ValueError(f"config field {name!r} = {getattr(self, name)} exceeds the limit {LIMITS[name]}")
        for name, n in (("action_low", self.action_dim), ("action_high", self.action_dim),
                        ("reset_action", self.action_dim), ("obs_offset", self.obs_dim),
                        ("obs_scale", self.obs_dim)):
            v = getattr(self, name)
            if len(v) != n or not all(np.isfinite(float(x)) for x in v):
                raise ValueError(f"config field {name!r} must be {n} finite numbers, got {v!r}")
        if not all(hi > lo for lo, hi in zip(self.action_low, self.action_high)):
            raise ValueError("config: every action_high must exceed action_low")
        if not all(float(s) > 0 for s in self.obs_scale):
            raise ValueError("config: obs_scale entries must be > 0")
        for name in ("encoder_hidden", "decoder_hidden", "dynamics_hidden"):
            v = getattr(self, name)
            if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v):
                raise ValueError(f"config field {name!r} must be a list of positive ints, got {v!r}")
            if len(v) > LIMITS["hidden_layers"] or any(x > LIMITS["hidden_width"] for x in v):
                raise ValueError(f"config field {name!r} = {v!r} exceeds the limits ({LIMITS['hidden_layers']} "
                                 f"layers of at most {LIMITS['hidden_width']})")
        if not isinstance(self.dynamics_uses_prev_action, bool):
            raise ValueError("config field 'dynamics_uses_prev_action' must be true or false")
        if not all(lo <= r <= hi for lo, r, hi in zip(self.action_low, self.reset_action, self.action_high)):
            raise ValueError(f"config: reset_action {self.reset_action!r} lies outside the action box "
                             f"[{self.action_low!r}, {self.action_high!r}]")
        n = self.n_parameters()
        if n > LIMITS["parameters"]:
            raise ValueError(f"config implies {n} parameters, more than the limit {LIMITS['parameters']}")

    def layer_sizes(self) -> dict:
        """{network name: [input, hidden..., output]} (names as in the weights: encoder, decoder, dynamics_net)."""
        m, h, n = self.action_dim, self.latent_dim, self.obs_dim
        return {"encoder": [m, *self.encoder_hidden, h], "decoder": [h, *self.decoder_hidden, m],
                "dynamics_net": [n + (m if self.dynamics_uses_prev_action else 0), *self.dynamics_hidden, h * h]}

    def weight_shapes(self) -> dict:
        """{weight name: shape} that the config implies (torch nn.Sequential naming: Linear at 0, 2, 4, ...)."""
        shapes = {}
        for net, sizes in self.layer_sizes().items():
            for i in range(len(sizes) - 1):
                shapes[f"{net}.{2 * i}.weight"] = (sizes[i + 1], sizes[i])
                shapes[f"{net}.{2 * i}.bias"] = (sizes[i + 1],)
        for name, k in (("action_low", self.action_dim), ("action_high", self.action_dim),
                        ("obs_offset", self.obs_dim), ("obs_scale", self.obs_dim)):
            shapes[name] = (k,)
        return shapes

    def n_parameters(self) -> int:
        """Count the weights the config implies (computed from the sizes, nothing allocated)."""
        total = 0
        for sizes in self.layer_sizes().values():
            total += sum((int(a) + 1) * int(b) for a, b in zip(sizes[:-1], sizes[1:]))
        return total

    def to_dict(self) -> dict:
        return asdict(self)


class StepResult(NamedTuple):
    """One SALSA control step, batched over the leading dimensions (numpy here, tensors in salsa_ros.tools.model)."""

    action: Any
    """Executed (clipped) action in environment units, (..., m)."""
    A: Any
    """A_t = 2 tanh(N(s_t)), (..., h, h)."""
    z: Any
    """Enc(a_{t-1}), (..., h)."""
    z_next: Any
    """z' = (I + A_t) z, (..., h)."""
    raw_action_unit: Any
    """Dec(z') before clipping, normalised units, (..., m)."""


class SalsaModel:
    """A loaded SALSA policy with a numpy interface (no torch).

    Inputs may be single vectors or batches over leading dimensions; outputs
    keep the caller's leading shape. Actions are in environment units. Values
    are computed in float64 by ``salsa_ros.runtime.kernel.Kernel`` (``model.fast``).
    """

    def __init__(self, config: SalsaConfig, arrays: dict, metadata: dict):
        self.config = config
        self.metadata = metadata
        self.arrays = arrays
        """The weights as stored in the file (float32 or float64 numpy arrays), by state-dict name."""
        self.obs_dim = config.obs_dim
        self.action_dim = config.action_dim
        self.latent_dim = config.latent_dim
        self.action_low = np.asarray(config.action_low, dtype=np.float64)
        self.action_high = np.asarray(config.action_high, dtype=np.float64)
        self.reset_action = np.asarray(config.reset_action, dtype=np.float64)
        self.model_id = str(metadata.get("model_id", ""))
        self.fast = Kernel.from_state(config, arrays)
        """The per-step kernel (salsa_ros.runtime.kernel)."""

    @classmethod
    def from_net(cls, net, metadata: dict | None = None) -> "SalsaModel":
        """Build a SalsaModel of a torch SalsaNet's current weights (copied; the net stays trainable)."""
        arrays = {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}
        return cls(net.config, arrays, dict(metadata or {}))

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
        """Validate obs and prev_action and broadcast them to one leading shape."""
        o = self._check(obs, self.obs_dim, "obs")
        p = self._prev(o, prev_action)
        try:
            lead = np.broadcast_shapes(o.shape[:-1], p.shape[:-1])
        except ValueError:
            raise ValueError(f"obs {o.shape} and prev_action {p.shape} have incompatible batch shapes") from None
        return (np.broadcast_to(o, lead + o.shape[-1:]), np.broadcast_to(p, lead + p.shape[-1:]))

    def _vectors(self, obs, prev_action):
        """(obs, prev_action) as float64 arrays if they are one (n,) and one (m,) vector, else None.

        The one-vector calls (a controller's step) take the compiled step, which checks finiteness
        itself; anything it refuses goes through the validating general path.
        """
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (self.obs_dim,):
            return None
        p = self.reset_action if prev_action is None else np.asarray(prev_action, dtype=np.float64)
        return (o, p) if p.shape == (self.action_dim,) else None

    # --- public API -------------------------------------------------------------------
    def evaluate(self, obs, prev_action=None, diagnostics: bool = True):
        """Everything of one step (salsa_ros.runtime.kernel.KernelStep): A_t, eigenvalues, radii, action, J_t, gap."""
        v = self._vectors(obs, prev_action)
        if v is not None:
            k = self.fast.compiled_step(v[0], v[1], diagnostics)
            if k is not None:
                return k
        o, p = self._obs_prev(obs, prev_action)
        return self.fast.evaluate(o, p, diagnostics)

    def step(self, obs, prev_action=None) -> StepResult:
        """One control step; numpy arrays (action, A, z, z_next, raw_action_unit)."""
        k = self.evaluate(obs, prev_action, diagnostics=False)
        return StepResult(k.action, k.A, k.z, k.z_next, k.raw_action_unit)

    def act(self, obs, prev_action=None) -> np.ndarray:
        """Return the executed action a_t in environment units, (..., m)."""
        v = self._vectors(obs, prev_action)
        if v is not None:
            a = self.fast.compiled_action(v[0], v[1])
            if a is not None:
                return a
        return self.step(obs, prev_action).action

    def dynamics(self, obs, prev_action=None) -> np.ndarray:
        """A_t, shape (..., h, h). ``prev_action`` is used only if the network takes it."""
        o = self._check(obs, self.obs_dim, "obs")
        if self.config.dynamics_uses_prev_action:
            o, p = self._obs_prev(o, prev_action)
            return self.fast.dynamics(o, p)
        return self.fast.dynamics(o)

    def encode(self, action) -> np.ndarray:
        return self.fast.encode(self._check(action, self.action_dim, "action"))

    def decode(self, z) -> np.ndarray:
        """Dec(z) in environment units, not clipped."""
        return self.fast.from_unit(self.fast.decode_unit(self._check(z, self.latent_dim, "z")))

    def __repr__(self):
        return (f"SalsaModel(env_id={self.metadata.get('env_id')!r}, obs_dim={self.obs_dim}, "
                f"action_dim={self.action_dim}, latent_dim={self.latent_dim}, model_id={self.model_id!r})")


# --- writing -------------------------------------------------------------------------------------------
def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"metadata value of type {type(o).__name__} is not JSON-serialisable")


def _meta_json(meta: dict) -> str:
    """Return the canonical metadata text the model id is computed over (everything but the id)."""
    return json.dumps({k: v for k, v in meta.items() if k != "model_id"}, sort_keys=True, default=_json_default)


def compute_model_id(arrays: dict, meta: dict) -> str:
    """sha256 of the canonical metadata and of each weight's name and stored bytes, first 12 hex digits.

    The same digest schema 1 used (float32 weights), so a converted file keeps its id.
    """
    h = hashlib.sha256(_meta_json(meta).encode())
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()[:12]


def _text_array(text: str) -> np.ndarray:
    return np.frombuffer(text.encode("utf-8"), dtype=np.uint8)


def write_model_file(path, config: SalsaConfig, arrays: dict, meta: dict) -> str:
    """Write a schema-2 model file (atomically); ``meta`` gets its ``model_id``. Returns the id."""
    path = Path(path)
    if path.suffix != SUFFIX:
        raise ValueError(f"model files are written as {SUFFIX} (schema {SCHEMA_VERSION}), got {path.name!r}")
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    meta = dict(meta)
    meta["config"] = config.to_dict()
    meta["model_id"] = compute_model_id(arrays, meta)
    blob = {"__format__": _text_array(json.dumps({"format": FORMAT, "schema_version": SCHEMA_VERSION})),
            "__metadata__": _text_array(json.dumps(meta, sort_keys=True, default=_json_default)), **arrays}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **blob)
    os.replace(tmp, path)  # never leave a half-written model file behind
    return meta["model_id"]


def save_model(path, net, env_id: str, provenance: dict | None = None, extra: dict | None = None) -> str:
    """Write a torch ``SalsaNet`` and its metadata to ``path`` (``.npz``); returns the model id."""
    arrays = {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}
    meta = {"env_id": str(env_id), "library_version": __version__, "provenance": dict(provenance or {})}
    if extra:
        meta.update(extra)
    return write_model_file(path, net.config, arrays, meta)


# --- reading ----------------------------------------------------------------------------------------------
SHIPPED_MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # salsa_ros/models


def shipped_models() -> list[str]:
    return sorted(f.name for f in SHIPPED_MODELS_DIR.glob("*" + SUFFIX)) if SHIPPED_MODELS_DIR.is_dir() else []


def shipped_fallback(path, parents: tuple, find) -> Path:
    """``path`` itself if it exists, else ``find(name)`` where that is a file: a shipped file of that name.

    The fallback applies only where ``path``'s directory is one of ``parents`` (a bare name, or the
    repository-relative directory that config/*.yaml uses), so the parameter files work from any working
    directory, a colcon install included. Any other path means exactly that file: a missing directory is an
    error (the caller's, naming ``path``), never a silent switch to a shipped file. Shared by model files,
    plant files (runtime.forecast) and calibration files (runtime.detectors).
    """
    p = Path(path).expanduser()
    if p.exists() or p.is_absolute() or not p.name or p.parent.as_posix() not in parents:
        return p
    cand = find(p.name)
    return cand if cand is not None and cand.is_file() else p


def resolve_model_path(path) -> Path:
    """``path`` itself if it exists, else a shipped model of that name (``pendulum_h3.npz`` or ``pendulum_h3``).

    Falls back for a bare name and the ``salsa_ros/models/<name>`` of config/*.yaml (``shipped_fallback``).
    """
    def find(name):
        return next((SHIPPED_MODELS_DIR / n for n in (name, name + SUFFIX) if (SHIPPED_MODELS_DIR / n).is_file()),
                    None)
    return shipped_fallback(path, (".", "salsa_ros/models"), find)


def _fail(p, what: str):
    raise ModelFileError(f"model file {p}: {what}")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, p, max_bytes: int, shape=None) -> np.ndarray:
    """One .npy entry: declared size, then header (dtype, shape), then data; no pickles."""
    if info.file_size > max_bytes:
        _fail(p, f"entry {info.filename!r} declares {info.file_size} bytes, more than its content allows ({max_bytes})")
    with zf.open(info) as fh:
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                hshape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                hshape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                _fail(p, f"entry {info.filename!r} has npy format version {version}")
        except ValueError as e:
            _fail(p, f"entry {info.filename!r} is not a valid .npy array ({str(e)[:120]})")
        if shape is not None:
            if dtype.kind != "f" or dtype.itemsize not in (4, 8):
                _fail(p, f"weight {info.filename[:-4]!r} has dtype {dtype}; only float32/float64 are accepted")
            if tuple(hshape) != tuple(shape):
                _fail(p, f"weight {info.filename[:-4]!r} has shape {tuple(hshape)}, its config implies {tuple(shape)}")
        elif dtype != np.uint8 or len(hshape) != 1:
            _fail(p, f"entry {info.filename!r} must be a uint8 text array")
        fh2 = io.BytesIO(fh.read(max_bytes + 1))
    if len(fh2.getvalue()) > max_bytes:
        _fail(p, f"entry {info.filename!r} is larger than declared")
    try:
        count = int(np.prod(hshape, dtype=np.int64))
        data = np.frombuffer(fh2.getvalue(), dtype=dtype, count=count)
    except ValueError:
        _fail(p, f"entry {info.filename!r} is truncated")
    return (data.reshape(hshape[::-1]).T if fortran else data.reshape(hshape)).copy()


def _parse_json(p, raw: bytes, what: str) -> dict:
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        _fail(p, f"unreadable {what}: {str(e)[:120]}")
    if not isinstance(doc, dict):
        _fail(p, f"{what} must be a JSON object")
    return doc


def _parse_config(p, meta: dict) -> SalsaConfig:
    missing = [k for k in REQUIRED_METADATA if k not in meta]
    if missing:
        _fail(p, f"metadata lacks {missing}")
    if not isinstance(meta["config"], dict):
        _fail(p, "metadata 'config' must be an object")
    try:
        return SalsaConfig(**meta["config"])
    except (TypeError, ValueError) as e:
        _fail(p, f"invalid config: {str(e)[:300]}")


def _read_npz(p: Path, zf: zipfile.ZipFile) -> tuple[SalsaConfig, dict, dict]:
    infos = {i.filename: i for i in zf.infolist()}
    fmt = _parse_json(p, _read_member(zf, infos["__format__.npy"], p, 4096).tobytes(), "format header")
    if fmt.get("format") != FORMAT:
        _fail(p, f"not a salsa_ros model (format {fmt.get('format')!r})")
    if fmt.get("schema_version") != SCHEMA_VERSION:
        raise ModelFileError(f"model file {p} has schema version {fmt.get('schema_version')!r}; this salsa_ros "
                             f"{__version__} reads {SUPPORTED_SCHEMA_VERSIONS}")
    if "__metadata__.npy" not in infos:
        _fail(p, "no metadata entry")
    meta = _parse_json(p, _read_member(zf, infos["__metadata__.npy"], p, LIMITS["metadata_bytes"]).tobytes(),
                       "metadata")
    cfg = _parse_config(p, meta)
    shapes = cfg.weight_shapes()
    names = {k[:-4] for k in infos if k.endswith(".npy")} - {"__format__", "__metadata__"}
    missing, unexpected = sorted(set(shapes) - names), sorted(names - set(shapes))
    if missing or unexpected or len(infos) != len(shapes) + 2:
        _fail(p, f"weights do not match its config (missing {missing[:4]}, unexpected {unexpected[:4]})")
    arrays = {}
    for name, shape in shapes.items():
        arrays[name] = _read_member(zf, infos[name + ".npy"], p, 8 * int(np.prod(shape)) + 4096, shape)
    return cfg, meta, arrays


def _read_torch(p: Path) -> tuple[SalsaConfig, dict, dict]:
    """Read schema 1 (torch file): needs torch; return (config, metadata, numpy arrays in their stored dtype)."""
    try:
        import torch
    except ImportError:
        raise ModelFileError(f"model file {p} is a schema-1 torch file; this process has no torch. Convert it once "
                             f"with `salsa-convert-model {p.name}` (where torch is installed)") from None
    import pickle
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, OSError, ValueError,
            AttributeError, TypeError, KeyError, IndexError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"model file {p} is corrupt, truncated or not a salsa_ros model "
                             f"(torch.load with weights_only=True refused it: {first[:200]})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        _fail(p, f"not a salsa_ros model (no format={FORMAT!r} marker)")
    if blob.get("schema_version") != 1:
        raise ModelFileError(f"model file {p} has schema version {blob.get('schema_version')!r}; this salsa_ros "
                             f"{__version__} reads {SUPPORTED_SCHEMA_VERSIONS}")
    text = blob.get("metadata", "")
    meta = _parse_json(p, text.encode() if isinstance(text, str) else b"", "metadata")
    state = blob.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        _fail(p, "state_dict must map names to tensors")
    cfg = _parse_config(p, meta)
    shapes = cfg.weight_shapes()
    missing, unexpected = sorted(set(shapes) - set(state)), sorted(set(state) - set(shapes))
    if missing or unexpected:
        _fail(p, f"weights do not match its config (missing {missing[:4]}, unexpected {unexpected[:4]})")
    arrays = {}
    for k, shape in shapes.items():
        t = state[k]
        if t.is_complex() or not t.is_floating_point() or t.dtype not in (torch.float32, torch.float64):
            _fail(p, f"weight {k!r} has dtype {t.dtype}; only float32/float64 are accepted")
        if tuple(t.shape) != shape:
            _fail(p, f"weight {k!r} has shape {tuple(t.shape)}, its config implies {shape}")
        arrays[k] = t.detach().cpu().contiguous().numpy().copy()
    return cfg, meta, arrays


def read_model_file(path) -> tuple[SalsaConfig, dict, dict]:
    """Read and validate a model file; returns (config, metadata, arrays). See the module docstring."""
    p = resolve_model_path(path)
    if not p.exists():
        raise ModelFileError(f"model file not found: {p} (shipped models: {', '.join(shipped_models()) or 'none'})")
    if not p.is_file():
        raise ModelFileError(f"model path is not a file: {p}")
    try:
        size = p.stat().st_size
        if size > LIMITS["file_bytes"]:
            _fail(p, f"{size} bytes, more than the {LIMITS['file_bytes']} a model file may have")
        with open(p, "rb") as fh, zipfile.ZipFile(fh) as zf:
            names = zf.namelist()
            legacy = "__format__.npy" not in names
            if not legacy:
                cfg, meta, arrays = _read_npz(p, zf)
            elif not any(n.endswith("data.pkl") for n in names):
                _fail(p, "not a salsa_ros model (a zip without its format entry)")
        if legacy:  # torch.load opens the file itself
            cfg, meta, arrays = _read_torch(p)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, NotImplementedError, KeyError,
            RuntimeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"model file {p} is corrupt, truncated or not a salsa_ros model ({first[:200]})") from None
    for k, v in arrays.items():
        if not np.isfinite(v).all():
            _fail(p, f"weight {k!r} contains NaN or Inf")
    for name in ("action_low", "action_high", "obs_offset", "obs_scale"):
        stored = arrays[name].astype(np.float64)
        want = np.asarray(getattr(cfg, name), dtype=arrays[name].dtype).astype(np.float64)
        if not np.array_equal(stored, want):
            _fail(p, f"metadata {name} {getattr(cfg, name)!r} contradicts the weights' {stored.tolist()!r}")
    stored_id = meta.get("model_id")
    actual = compute_model_id(arrays, meta)
    if stored_id != actual:
        _fail(p, f"model id mismatch: stored {stored_id!r}, the metadata and weights give {actual!r} "
                 f"(the file was changed after it was written)")
    return cfg, meta, arrays


def load_model(path, expected_obs_dim: int | None = None, expected_action_dim: int | None = None,
               expected_env_id: str | None = None) -> SalsaModel:
    """Load a SALSA model file safely (never executes code from the file; numpy only for schema 2).

    Raises ModelFileError with one clear message for a missing, corrupt,
    truncated, oversized or altered file, an unknown schema version,
    inconsistent weights, or dimensions that differ from the ``expected_*`` arguments.
    """
    cfg, meta, arrays = read_model_file(path)
    for name, want, got in (("obs_dim", expected_obs_dim, cfg.obs_dim),
                            ("action_dim", expected_action_dim, cfg.action_dim)):
        if want is not None and int(want) != got:
            raise ModelFileError(f"model file {path} has {name}={got}, expected {want}")
    if expected_env_id is not None and meta["env_id"] != expected_env_id:
        raise ModelFileError(f"model file {path} is for env {meta['env_id']!r}, expected {expected_env_id!r}")
    return SalsaModel(cfg, arrays, meta)


def convert_model(src, dst=None) -> Path:
    """Rewrite any readable model file (schema 1 .pt included) as schema 2; metadata and model id kept."""
    cfg, meta, arrays = read_model_file(src)
    dst = Path(dst) if dst else resolve_model_path(src).with_suffix(SUFFIX)
    new_id = write_model_file(dst, cfg, arrays, {k: v for k, v in meta.items() if k not in ("config", "model_id")})
    if new_id != meta["model_id"]:  # cannot happen unless the digest changed; refuse to lose provenance
        raise ModelFileError(f"conversion changed the model id ({meta['model_id']} -> {new_id})")
    return dst


def convert_main(argv=None) -> int:
    """salsa-convert-model SRC.pt [DST.npz]: rewrite a model file in the torch-free format."""
    import argparse
    ap = argparse.ArgumentParser(prog="salsa-convert-model", description=convert_main.__doc__)
    ap.add_argument("src")
    ap.add_argument("dst", nargs="?")
    a = ap.parse_args(argv)
    try:
        out = convert_model(a.src, a.dst)
    except ModelFileError as e:
        print(f"salsa-convert-model: {e}")
        return 1
    print(f"salsa-convert-model: wrote {out} (model_id {load_model(out).model_id})")
    return 0


def model_summary(model: SalsaModel) -> dict[str, Any]:
    """Return the metadata a user wants to see at a glance."""
    m = model.metadata
    return {"model_id": model.model_id, "env_id": m.get("env_id"), "obs_dim": model.obs_dim,
            "action_dim": model.action_dim, "latent_dim": model.latent_dim,
            "library_version": m.get("library_version"), "provenance": m.get("provenance", {})}
