# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""Foreign policies (not SALSA) loaded from files, as ``policy(obs, prev_action) -> action``.

Used by salsa-distill (to roll a policy out and fit a SALSA model to it) and by the
controller node's ``policy_file`` parameter (to run it in ROS with step tags while the
monitor watches its distilled model). Kinds, from the file name unless given:

``sb3`` (``.zip``)
    A Stable-Baselines3 model; the algorithm is read from the zip's ``data`` JSON (the
    policy class's module) unless given. SB3's loader unpickles the objects stored in
    that JSON (spaces, schedules) with cloudpickle, which runs code from the file: load
    only zips you trust.
``torchscript`` (``.pt``, ``.pth``, ``.ts``, ``.jit``)
    ``torch.jit.load``: a TorchScript archive holds TorchScript code and tensors and is
    not unpickled as arbitrary Python, so it is the preferred way to hand over a torch
    policy (``torch.jit.script(module).save(path)`` or ``torch.jit.trace``).
``torch`` (``state_dict`` + ``torch_class``)
    A ``state_dict`` read with ``torch.load(weights_only=True)`` (tensors only), loaded into
    ``torch_class`` (``module:Name``, called with no arguments). A whole pickled module
    (``torch.save(module)``) needs ``trust_pickle=True``: ``torch.load(weights_only=False)``
    executes whatever code the pickle names.
``onnx`` (``.onnx``)
    An ONNX graph run by onnxruntime (CPU). The first input takes the observation batch
    (N, n) in float32, the first output is the action.

Every kind takes the observation alone (a foreign policy does not see a_{t-1}) and is
expected to return the action in environment units; ``action_low``/``action_high`` clip it
where given (the SB3 kinds clip to their own action space, as ``predict`` does).
"""
from __future__ import annotations

import hashlib
import importlib
import json
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

KINDS = ("sb3", "torchscript", "torch", "onnx")
_SUFFIX_KIND = {".zip": "sb3", ".onnx": "onnx", ".pt": "torchscript", ".pth": "torchscript", ".ts": "torchscript",
                ".jit": "torchscript"}


class PolicyFileError(ValueError):
    """A policy file that cannot be loaded or run; the message is one line."""


def file_id(path) -> str:
    """Return the first 12 hex digits of the file's sha256 (names a foreign policy as a model id names a model)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def sb3_algo_of(path) -> str:
    """Read the algorithm of an SB3 zip from its ``data`` JSON without unpickling anything.

    The JSON names the policy class's module, e.g. ``stable_baselines3.td3.policies``.
    """
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PolicyFileError(f"{path} is not a Stable-Baselines3 zip ({type(e).__name__}: {e})") from None
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    parts = module.split(".")
    if len(parts) >= 2 and parts[0] == "stable_baselines3" and parts[1] in ("td3", "sac", "ddpg", "ppo", "a2c"):
        return parts[1]
    if "salsa" in module:
        raise PolicyFileError(f"{path} is a SALSA SB3 checkpoint ({module}); use its model file (.npz) instead")
    raise PolicyFileError(f"{path}: cannot tell the SB3 algorithm from its policy class module {module!r}; "
                          f"pass the algorithm (--algo / policy_algo)")


class ForeignPolicy:
    """A loaded foreign policy: call it with one observation (n,) or a batch (N, n).

    Attributes
    ----------
    kind : str
        One of ``KINDS``.
    path : str
        The file it came from.
    policy_id : str
        ``file_id`` of the file.
    action_low, action_high : ndarray or None
        The clip applied to its output (None: none).

    """

    def __init__(self, kind: str, path, fn, action_low=None, action_high=None, obs_dim: int | None = None):
        self.kind, self.path, self._fn = kind, str(path), fn
        self.policy_id = file_id(path)
        self.obs_dim = obs_dim
        self.action_low = None if action_low is None else np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.action_high = None if action_high is None else np.asarray(action_high, dtype=np.float64).reshape(-1)

    def __call__(self, obs, prev_action=None) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        single = o.ndim == 1
        batch = o.reshape(1, -1) if single else o.reshape(-1, o.shape[-1])
        if self.obs_dim is not None and batch.shape[-1] != self.obs_dim:
            raise PolicyFileError(f"{self.kind} policy {self.path} takes {self.obs_dim} observation values, "
                                  f"got {batch.shape[-1]}")
        try:
            a = np.asarray(self._fn(batch), dtype=np.float64)
        except PolicyFileError:
            raise
        except Exception as e:  # the user's graph or module failed on this input: one line
            raise PolicyFileError(f"{self.kind} policy {self.path} failed on an observation of shape "
                                  f"{batch.shape}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                                  ) from None
        a = a.reshape(batch.shape[0], -1)
        if self.action_low is not None:
            a = np.clip(a, self.action_low, self.action_high)
        return a[0] if single else a.reshape(o.shape[:-1] + (a.shape[-1],))


def _torch_fn(module):
    import torch

    def fn(batch):
        with torch.no_grad():
            out = module(torch.as_tensor(batch))
        if isinstance(out, (tuple, list)):  # e.g. (action, state): the first output is the action
            out = out[0]
        return out.detach().cpu().numpy()
    return fn


def load_policy(path, kind: str | None = None, algo: str | None = None, torch_class: str | None = None,
                trust_pickle: bool = False, action_low=None, action_high=None) -> ForeignPolicy:
    """Load a foreign policy file (see the module docstring for the kinds and what each may execute).

    Parameters
    ----------
    path : path
        The file.
    kind : str, optional
        One of ``KINDS``; default from the suffix (``torch`` when ``torch_class`` is given).
    algo : str, optional
        The SB3 algorithm (default: read from the zip).
    torch_class : str, optional
        ``module:Name`` of the torch module class a ``state_dict`` file is loaded into.
    trust_pickle : bool
        Allow ``torch.load(weights_only=False)`` of a whole pickled module (runs code from the file).
    action_low, action_high : array_like, optional
        Clip the output to this box (SB3: its own action space unless given).

    Raises
    ------
    PolicyFileError
        One line: missing file, unknown kind, a file that is not of its kind, a pickled module
        without ``trust_pickle``, a missing onnxruntime.

    """
    p = Path(path)
    if not p.is_file():
        raise PolicyFileError(f"policy file not found: {p}")
    if kind is None:
        kind = "torch" if torch_class else _SUFFIX_KIND.get(p.suffix.lower())
        if kind is None:
            raise PolicyFileError(f"cannot tell the kind of policy file {p} from its suffix; name one of {KINDS}")
    if kind not in KINDS:
        raise PolicyFileError(f"policy kind must be one of {KINDS}, got {kind!r}")
    if kind == "sb3":
        return _load_sb3(p, algo, action_low, action_high)
    if kind == "onnx":
        return _load_onnx(p, action_low, action_high)
    import torch
    if kind == "torchscript":
        try:
            module = torch.jit.load(str(p), map_location="cpu")
        except RuntimeError as e:
            hint = ("; a state_dict needs torch_class (--torch-class module:Name), a pickled whole module "
                    "trust_pickle (--trust-pickle)") if zipfile.is_zipfile(p) else ""
            raise PolicyFileError(f"{p} is not a TorchScript archive ({str(e).splitlines()[0]}){hint}") from None
        module.eval()
        return ForeignPolicy(kind, p, _torch_fn(module), action_low, action_high)
    # kind == "torch": a state_dict into a class, or (trusted) a whole pickled module
    if torch_class:
        mod_name, _, cls_name = torch_class.rpartition(":")
        try:
            cls = getattr(importlib.import_module(mod_name), cls_name)
        except (ImportError, AttributeError, ValueError) as e:
            raise PolicyFileError(f"torch_class {torch_class!r}: {type(e).__name__}: {e}") from None
        try:
            state = torch.load(str(p), map_location="cpu", weights_only=True)
            module = cls()
            module.load_state_dict(state)
        except Exception as e:
            raise PolicyFileError(f"{p} into {torch_class}: {type(e).__name__}: "
                                  f"{str(e).splitlines()[0] if str(e) else ''}") from None
    elif trust_pickle:
        module = torch.load(str(p), map_location="cpu", weights_only=False)
        if not callable(module):
            raise PolicyFileError(f"{p} holds a {type(module).__name__}, not a module; a state_dict needs "
                                  f"torch_class (--torch-class module:Name)")
    else:
        raise PolicyFileError(f"{p}: a torch file other than TorchScript is read either as a state_dict into "
                              f"--torch-class module:Name (tensors only) or, with --trust-pickle, as a whole "
                              f"pickled module, which executes code from the file; prefer TorchScript")
    module.eval()
    return ForeignPolicy(kind, p, _torch_fn(module), action_low, action_high)


def _load_sb3(p: Path, algo, action_low, action_high) -> ForeignPolicy:
    import stable_baselines3 as sb3
    algo = (algo or sb3_algo_of(p)).lower()
    if algo not in ("td3", "sac", "ddpg", "ppo", "a2c"):
        raise PolicyFileError(f"SB3 algorithm must be td3, sac, ddpg, ppo or a2c, got {algo!r}")
    try:
        model = getattr(sb3, algo.upper()).load(str(p), device="cpu")
    except Exception as e:
        raise PolicyFileError(f"{p} does not load as SB3 {algo.upper()}: {type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''}") from None
    space = model.action_space
    low = space.low if action_low is None else action_low
    high = space.high if action_high is None else action_high

    def fn(batch):
        a, _ = model.predict(batch, deterministic=True)
        return a
    pol = ForeignPolicy("sb3", p, fn, low, high, obs_dim=int(np.prod(model.observation_space.shape)))
    pol.algo = algo
    return pol


def _load_onnx(p: Path, action_low, action_high) -> ForeignPolicy:
    try:
        import onnxruntime as ort
    except ImportError:
        raise PolicyFileError("ONNX policies need onnxruntime (pip install onnxruntime)") from None
    try:
        sess = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
    except Exception as e:
        raise PolicyFileError(f"{p} is not an ONNX model onnxruntime can run: {type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''}") from None
    inp = sess.get_inputs()[0]
    width = inp.shape[-1] if inp.shape and isinstance(inp.shape[-1], int) else None

    def fn(batch):
        return sess.run(None, {inp.name: batch.astype(np.float32)})[0]
    return ForeignPolicy("onnx", p, fn, action_low, action_high, obs_dim=width)


class PolicyStep(NamedTuple):
    action: np.ndarray


class PolicyController:
    """A foreign policy behind the controller node's model interface (``fast.step``, ``reset_action``, ...).

    The node steps ``act(obs, prev)`` (or ``fast.step(obs, prev).action``) and resets ``prev`` to ``reset_action`` at
    episode starts exactly as for a SALSA model, so its step tags, re-publication and episode
    handling are unchanged; the foreign policy ignores ``prev``. ``model`` (the SALSA model the
    monitor watches, optional) supplies the action box and the expected dimensions.
    """

    def __init__(self, policy: ForeignPolicy, model=None, obs_dim: int | None = None):
        self.policy = policy
        if model is not None:
            policy.action_low = np.asarray(model.action_low, dtype=np.float64)
            policy.action_high = np.asarray(model.action_high, dtype=np.float64)
            policy.obs_dim = policy.obs_dim or model.obs_dim
        policy.obs_dim = policy.obs_dim or obs_dim
        if policy.obs_dim is None:
            raise PolicyFileError(f"{policy.kind} policy {policy.path} does not say how many observation values it "
                                  f"takes: give the model file it is watched with (model_file) or expected_obs_dim")
        self.obs_dim = policy.obs_dim
        probe = policy(np.zeros(self.obs_dim, dtype=np.float32))  # fails here, at start, on a wrong width
        self.action_dim = probe.size
        if model is not None and probe.size != model.action_dim:
            raise PolicyFileError(f"policy {policy.path} returns {probe.size} action values, model "
                                  f"{model.model_id} has action_dim {model.action_dim}")
        low = policy.action_low
        self.reset_action = np.zeros(self.action_dim) if low is None else (low + policy.action_high) / 2
        self.model_id = f"{policy.kind}:{policy.policy_id}"
        self.metadata = {"env_id": model.metadata.get("env_id") if model is not None else "",
                         "policy_file": policy.path}
        self.fast = self

    def act(self, obs, prev=None) -> np.ndarray:
        """Return the policy's (clipped) action for one observation; ``prev`` is ignored."""
        return np.asarray(self.policy(obs), dtype=np.float64).reshape(-1)

    def step(self, obs, prev=None) -> PolicyStep:
        return PolicyStep(self.act(obs, prev))


def policy_controller(policy_file, model_file: str = "", expected_obs_dim: int = 0) -> PolicyController:
    """Build the controller node's ``policy_file`` path: the foreign policy, bounded by ``model_file`` if given."""
    model = None
    if model_file:
        from salsa_ros.runtime.model_file import load_model
        model = load_model(model_file, expected_obs_dim=expected_obs_dim or None)
    return PolicyController(load_policy(policy_file), model, obs_dim=expected_obs_dim or None)
