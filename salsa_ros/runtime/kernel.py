# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The per-step kernel: one SALSA step and everything the monitor reads from it, in numpy.

From the model's arrays, s_t and the executed a_{t-1}, ``Kernel.evaluate``
computes, once:

    A_t = 2 tanh(N(s_t[, u_{t-1}]))      u = a in normalised units [-1, 1]
    z   = Enc(u_{t-1})                   tanh output
    z'  = (I + A_t) z
    raw = Dec(z'),  a_t = clip(raw)      in environment units after clipping
    eigenvalues of I + A_t (descending modulus), rho(I + A_t), rho(A_t), max |Im lambda|
    J_t = d a_t / d a_{t-1} at fixed s_t (environment units; rows of clipped components are 0), rho(J_t)
    manifold gap ||Enc(Dec(z')) - z'||

batched over leading dimensions (the benchmark and analysis pass whole runs;
the monitor passes one row). The torch ``SalsaNet`` (salsa_ros.tools.model) stays
the training-time definition; tests hold this kernel to it at 1e-9 in float64.

Nothing here imports torch or ROS: the monitor process loads a model file
with numpy alone (salsa_ros.runtime.model_file).

The one-row step has two backends with the same values (tests hold them to 1e-12): ``"c"``, the
compiled step in ``salsa_ros.runtime._ckernel`` (built by setup.py when a C compiler is there; the
eigenvalues still come from numpy's LAPACK), and ``"numpy"``, the reference and the fallback.
``Kernel.backend`` says which one a kernel uses; ``SALSA_ROS_KERNEL=numpy`` in the environment, or
``kernel.set_backend("numpy")``, turns the compiled one off.
"""
from __future__ import annotations

import math
import os
from typing import NamedTuple, Optional

import numpy as np

try:  # numpy's own LAPACK dgeev as a gufunc: no argument checks, and no scipy in the monitor process
    from numpy.linalg._umath_linalg import eigvals as _eigvals_gufunc
except ImportError:  # pragma: no cover - a numpy without the private module
    _eigvals_gufunc = None

try:  # the compiled one-row step (setup.py builds it; absent from a source tree nobody built)
    from salsa_ros.runtime import _ckernel
except ImportError:  # pragma: no cover - depends on the build
    _ckernel = None

Layers = list  # [(W^T (d_in, d_out), b (d_out,)), ...], float64

BACKENDS = ("c", "numpy")


def compiled_available() -> bool:
    """Whether the compiled step was built and imports here (``Kernel.backend`` can be ``"c"``)."""
    return _ckernel is not None and _eigvals_gufunc is not None


def mlp_forward(layers: Layers, x: np.ndarray) -> np.ndarray:
    """Evaluate a ReLU MLP with a linear last layer, batched over leading dimensions of x."""
    last = len(layers) - 1
    for i, (wt, b) in enumerate(layers):
        x = x @ wt
        x += b
        if i < last:
            np.maximum(x, 0.0, out=x)
    return x


def mlp_forward_jac(layers: Layers, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Output (B, d_out) and its Jacobian transposed, d out / d x as (B, d_in, d_out), of a ReLU MLP.

    The Jacobian is carried in row form (d_in first) so each layer is one
    broadcast matmul with W^T and one mask on the last axis.
    """
    jt = None
    last = len(layers) - 1
    for i, (wt, b) in enumerate(layers):
        x = x @ wt
        x += b
        jt = np.broadcast_to(wt, (x.shape[0],) + wt.shape) if jt is None else jt @ wt
        if i < last:
            mask = x > 0.0
            x = np.where(mask, x, 0.0)
            jt = jt * mask[:, None, :]
    return x, jt


def _mlp_jac_one(layers: Layers, x: np.ndarray, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One input: output (d_out,) and d out / d x transposed (d_in, d_out), in one matmul per layer.

    Row 0 carries the activation and rows 1.. the Jacobian (started at the
    identity); a ReLU zeroes the same columns in both, so one multiply by the
    mask does both (row 0 times its own mask is the ReLU).
    """
    X = np.concatenate([x[None], eye])
    last = len(layers) - 1
    for i, (wt, b) in enumerate(layers):
        X = X @ wt
        X[0] += b
        if i < last:
            X *= X[0] > 0.0
    return X[0], X[1:]


class KernelStep(NamedTuple):
    """One evaluated step; every field keeps the caller's leading shape."""

    A: np.ndarray
    """A_t, (..., h, h)."""
    eigenvalues: np.ndarray
    """Eigenvalues of I + A_t, complex, descending modulus (stable order), (..., h)."""
    spectral_radius: np.ndarray
    """rho(I + A_t), (...)."""
    spectral_radius_a: np.ndarray
    """rho(A_t) (paper Algorithm 2), (...)."""
    max_imag: np.ndarray
    """max |Im lambda(I + A_t)| (equal to that of A_t), (...)."""
    z: np.ndarray
    """Enc(a_{t-1}), (..., h)."""
    z_next: np.ndarray
    """z' = (I + A_t) z, (..., h)."""
    raw_action_unit: np.ndarray
    """Dec(z') before clipping, normalised units, (..., m)."""
    action: np.ndarray
    """The predicted (clipped) a_t, environment units, (..., m)."""
    jacobian: Optional[np.ndarray]
    """d a_t / d a_{t-1}, environment units, (..., m, m); None without diagnostics."""
    action_spectral_radius: np.ndarray
    """rho(J_t), (...); NaN without diagnostics."""
    manifold_gap: np.ndarray
    """||Enc(Dec(z')) - z'||, (...); NaN without diagnostics."""
    raw_action_spectral_radius: np.ndarray
    """rho(d raw_t / d a_{t-1}): the Jacobian before clipping (saturated rows kept), (...); NaN without
    diagnostics. Where the action saturates J_t has zero rows and says "stable"; this says whether the
    policy's command (before the actuator limit) is amplifying."""


def _sorted_eigenvalues_one(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eigenvalues by descending modulus, their moduli) of one real n x n matrix.

    numpy's dgeev gufunc directly: np.linalg.eigvals spends most of its time on a 3x3 matrix in
    argument checks and dispatch (9 us against 2). A failed solve comes back as NaN from the
    gufunc; np.linalg.eigvals then repeats it and raises LinAlgError as before.
    """
    if _eigvals_gufunc is None:
        eig = np.linalg.eigvals(M)
    else:
        eig = _eigvals_gufunc(M, signature="d->D")  # an errstate context would cost 10 us here
    mod = np.abs(eig)
    total = mod.sum()
    if total != total:  # NaN: LAPACK did not converge; np.linalg.eigvals raises LinAlgError
        eig = np.linalg.eigvals(M)
        mod = np.abs(eig)
    order = (-mod).argsort(kind="stable")
    return eig[order], mod[order]


def sorted_eigenvalues(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of (..., n, n) matrices, complex, descending modulus (stable order)."""
    if M.ndim == 3 and M.shape[0] == 1 and not np.iscomplexobj(M):
        return _sorted_eigenvalues_one(M[0])[0][None]
    eig = np.linalg.eigvals(M).astype(np.complex128, copy=False)
    order = np.argsort(-np.abs(eig), axis=-1, kind="stable")
    return np.take_along_axis(eig, order, axis=-1)


class Kernel:
    """The float64 arrays of one SALSA model and its per-step evaluation.

    Build it with ``Kernel.from_state(config, arrays)`` from a model file's
    weights (salsa_ros.runtime.model_file does this on load); ``model.fast`` is one.
    """

    def __init__(self, enc: Layers, dec: Layers, dyn: Layers, h: int, m: int, n: int, uses_prev: bool,
                 low, high, obs_offset, obs_scale):
        self.enc, self.dec, self.dyn = enc, dec, dyn
        self.h, self.m, self.n, self.uses_prev = int(h), int(m), int(n), bool(uses_prev)
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.obs_offset = np.asarray(obs_offset, dtype=np.float64)
        self.inv_obs_scale = 1.0 / np.asarray(obs_scale, dtype=np.float64)
        self._half_range = 0.5 * (self.high - self.low)
        self._eye = np.eye(self.h)
        self._eye_m = np.eye(self.m)
        self._to_unit_scale = 2.0 / (self.high - self.low)
        self._eig_route = None
        self._plan = None
        self.backend = "numpy"
        """Which one-row step runs: "c" (compiled) or "numpy" (see the module docstring)."""
        want = os.environ.get("SALSA_ROS_KERNEL", "c").strip().lower() or "c"
        if want not in BACKENDS:
            raise ValueError(f"SALSA_ROS_KERNEL must be one of {BACKENDS}, got {want!r}")
        self.set_backend(want, strict=False)

    @property
    def eig_route(self):
        """Return the spectrum's route on the one-row path: None, a full dgeev per step, or a callable.

        The callable, M -> (eigenvalues, rho, rho_a, max_imag, ...), replaces the full solve on the
        one-row path (the monitor's), e.g. a DominantEig(h) where dgeev is too slow at large h. Setting
        one puts the kernel on the numpy backend (the compiled step solves the full problem); clearing
        it restores the backend it had.
        """
        return self._eig_route

    @eig_route.setter
    def eig_route(self, route) -> None:
        if route is not None and self._eig_route is None:
            self._backend_before_route = self.backend
            self.set_backend("numpy")
        elif route is None and self._eig_route is not None:
            self.set_backend(self._backend_before_route, strict=False)
        self._eig_route = route

    def set_backend(self, name: str, strict: bool = True) -> str:
        """Use the ``"c"`` or ``"numpy"`` one-row step; returns the backend in use.

        ``"c"`` needs the compiled module, a network that does not see a_{t-1} and finite weights
        (the compiled loops skip zero inputs, which is exact only then); with ``strict`` a kernel that
        cannot use it raises ValueError, otherwise it stays on numpy.
        """
        if name not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
        self._plan, self.backend = None, "numpy"
        if name == "numpy":
            return self.backend
        nets = (self.dyn, self.enc, self.dec)
        why = ("the compiled step is not built" if not compiled_available() else
               "the dynamics network sees a_{t-1}" if self.uses_prev else
               "the weights are not all finite" if not all(np.isfinite(a).all() for net in nets for ly in net
                                                           for a in ly) else "")
        if why:
            if strict:
                raise ValueError(f"backend 'c' unavailable: {why}")
            return self.backend
        h, m = self.h, self.m
        self._M, self._J2 = np.zeros((h, h)), np.zeros((2, m, m))  # scratch the C step hands to LAPACK
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731 - float32 converts exactly
        from salsa_ros.runtime.stability.lapack import address
        geev = () if os.environ.get("SALSA_ROS_KERNEL_EIG") == "gufunc" else (address("dgeev") or ())
        self._plan = _ckernel.Plan(*[[(f64(wt), f64(b), wt.shape[0], wt.shape[1]) for wt, b in net] for net in nets],
                                   h, m, self.n, self.low, self.high, self.obs_offset, self.inv_obs_scale,
                                   self._M, self._J2, _eigvals_gufunc, *geev)
        self.compiled_eig = "dgeev" if geev else "gufunc"
        """How the compiled step gets the eigenvalues of I + A_t: numpy's dgeev called from C, or its gufunc."""
        self._out_len = h * h + 2 * h + 2 * m + m * m + 6
        # the index of each KernelStep field in the step's (1, L) buffer, made once: per step only views
        i, j = h * h, h * h + 2 * h + 2 * m
        k, col = j + m * m, slice(None)
        vec = [slice(a, b) for a, b in ((i, i + h), (i + h, i + 2 * h), (j - 2 * m, j - m), (j - m, j))]
        self._ix_one = ((0, slice(0, i)), (1, h, h), (0, slice(j, k)), (1, m, m),
                        [(col, c) for c in range(k, k + 6)], [(col, v) for v in vec])
        self._ix_vec = ((0, slice(0, i)), (h, h), (0, slice(j, k)), (m, m),
                        [(0, c, Ellipsis) for c in range(k, k + 6)], [(0, v) for v in vec])
        self._ix_action = (0, vec[3])
        self.backend = "c"
        return self.backend

    @staticmethod
    def _layers(arrays: dict, prefix: str) -> Layers:
        """[(W^T, b)] of an nn.Sequential saved as ``prefix.<i>.weight`` / ``.bias`` (Linear layers only)."""
        idx = sorted({int(k[len(prefix) + 1:].split(".")[0]) for k in arrays if k.startswith(prefix + ".")})
        # y = x W^T + b; W^T is kept contiguous so x @ W^T is one BLAS call.
        return [(np.ascontiguousarray(np.asarray(arrays[f"{prefix}.{i}.weight"], dtype=np.float64).T),
                 np.asarray(arrays[f"{prefix}.{i}.bias"], dtype=np.float64).copy()) for i in idx]

    @classmethod
    def from_state(cls, config, arrays: dict) -> "Kernel":
        """From a SalsaConfig and the state-dict arrays (names as in salsa_ros.tools.model.SalsaNet)."""
        f = lambda k: np.asarray(arrays[k], dtype=np.float64)  # noqa: E731
        return cls(cls._layers(arrays, "encoder"), cls._layers(arrays, "decoder"), cls._layers(arrays, "dynamics_net"),
                   config.latent_dim, config.action_dim, config.obs_dim, config.dynamics_uses_prev_action,
                   f("action_low"), f("action_high"), f("obs_offset"), f("obs_scale"))

    # --- pieces ---------------------------------------------------------------------------------------
    def to_unit(self, a):
        """Environment units -> [-1, 1]."""
        return 2.0 * (a - self.low) / (self.high - self.low) - 1.0

    def from_unit(self, u):
        """[-1, 1] -> environment units."""
        return self.low + (u + 1.0) * self._half_range

    def dynamics_input(self, obs, prev_action=None) -> np.ndarray:
        """Build the dynamics network's input: (s - obs_offset) / obs_scale, then u_{t-1} if N sees it."""
        x = (np.asarray(obs, dtype=np.float64) - self.obs_offset) * self.inv_obs_scale
        if self.uses_prev:
            if prev_action is None:
                raise ValueError("this model's dynamics network needs prev_action")
            u = self.to_unit(np.asarray(prev_action, dtype=np.float64))
            lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
            x = np.concatenate([np.broadcast_to(x, lead + x.shape[-1:]), np.broadcast_to(u, lead + u.shape[-1:])],
                               axis=-1)
        return x

    def dynamics(self, obs, prev_action=None) -> np.ndarray:
        """A_t = 2 tanh(N(s_t)), (..., h, h)."""
        if self._plan is not None and np.ndim(obs) == 1:  # one observation: the compiled network
            A = np.empty((self.h, self.h))
            try:
                if self._plan.dynamics(obs, A) == 0:
                    return A
            except (BufferError, ValueError):
                pass
        out = mlp_forward(self.dyn, self.dynamics_input(obs, prev_action))
        return 2.0 * np.tanh(out).reshape(out.shape[:-1] + (self.h, self.h))

    def propagator(self, obs, prev_action=None) -> np.ndarray:
        """M_t = I + A_t."""
        return self._eye + self.dynamics(obs, prev_action)

    def encode(self, action) -> np.ndarray:
        """Enc(a) for actions in environment units."""
        return np.tanh(mlp_forward(self.enc, self.to_unit(np.asarray(action, dtype=np.float64))))

    def decode_unit(self, z) -> np.ndarray:
        """Dec(z), normalised units, not clipped."""
        return mlp_forward(self.dec, np.asarray(z, dtype=np.float64))

    def step(self, obs, prev_action) -> KernelStep:
        """One control step without the action diagnostics (the controller's path)."""
        return self.evaluate(obs, prev_action, diagnostics=False)

    # --- the step ---------------------------------------------------------------------------------------
    def evaluate(self, obs, prev_action, diagnostics: bool = True) -> KernelStep:
        """Everything of one step (see the module docstring), batched over leading dimensions.

        ``obs`` (..., n) and ``prev_action`` (..., m) in environment units, broadcast
        against each other. Inputs are not validated here (the monitor and
        SalsaModel validate at their edges).
        """
        obs = np.asarray(obs, dtype=np.float64)
        prev = np.asarray(prev_action, dtype=np.float64)
        if obs.ndim == 2 and prev.ndim == 2 and obs.shape[0] == 1 and prev.shape[0] == 1 and not self.uses_prev:
            if self._plan is not None:  # the compiled step reads the (1, n) rows as they are
                r = self._compiled(obs, prev, 2 if diagnostics else 1)
                if r is not None:
                    return self._views(r[0], r[1], diagnostics, True)
            return self._evaluate_one_numpy(obs[0], prev[0], diagnostics)
        if obs.ndim == 1 and prev.ndim == 1 and self._plan is not None:  # one vector each: no leading dimension
            r = self._compiled(obs, prev, 2 if diagnostics else 1)
            if r is not None:
                return self._views(r[0], r[1], diagnostics, False)
        lead = np.broadcast_shapes(obs.shape[:-1], prev.shape[:-1])
        B = int(np.prod(lead, dtype=np.int64))
        o = np.broadcast_to(obs, lead + (self.n,)).reshape(B, self.n)
        p = np.broadcast_to(prev, lead + (self.m,)).reshape(B, self.m)
        h, m = self.h, self.m
        u = self.to_unit(p)
        x = (o - self.obs_offset) * self.inv_obs_scale
        if self.uses_prev:
            x = np.concatenate([x, u], axis=-1)
        if diagnostics and self.uses_prev:
            pre_a, jn_t = mlp_forward_jac(self.dyn, x)          # jn_t: (B, n + m, h*h)
        else:
            pre_a, jn_t = mlp_forward(self.dyn, x), None
        A = 2.0 * np.tanh(pre_a).reshape(B, h, h)
        M = A + self._eye
        eig = sorted_eigenvalues(M)
        rho = np.abs(eig[:, 0])
        rho_a = np.abs(eig - 1.0).max(axis=-1)
        max_imag = np.abs(eig.imag).max(axis=-1)
        if diagnostics:
            pre_z, je_t = mlp_forward_jac(self.enc, u)         # je_t: (B, m, h)
            z = np.tanh(pre_z)
            z_next = z + (A @ z[:, :, None])[:, :, 0]
            raw, jd_t = mlp_forward_jac(self.dec, z_next)      # jd_t: (B, h, m)
            # d z' / d u (B, h, m) = M diag(1 - z^2) dEnc/du, plus the path through A_t(s, u) if N sees u.
            dzn = M @ ((1.0 - z * z)[:, :, None] * je_t.transpose(0, 2, 1))
            if self.uses_prev:
                dA = (2.0 * (1.0 - (A.reshape(B, -1) / 2.0) ** 2))[:, None, :] * jn_t[:, self.n:, :]  # (B, m, h*h)
                dzn = dzn + np.einsum("bkij,bj->bik", dA.reshape(B, m, h, h), z)
            # d a / d a_prev = diag((hi-lo)/2) . d raw / d u . diag(2/(hi-lo))
            J = self._half_range[:, None] * (jd_t.transpose(0, 2, 1) @ dzn) / self._half_range[None, :]
            raw_rho = np.abs(J[:, 0, 0]) if m == 1 else np.abs(np.linalg.eigvals(J)).max(axis=-1)
            J = np.where((np.abs(raw) > 1.0)[:, :, None], 0.0, J)
            jac_rho = np.abs(J[:, 0, 0]) if m == 1 else np.abs(np.linalg.eigvals(J)).max(axis=-1)
            back = np.tanh(mlp_forward(self.enc, raw))
            gap = np.sqrt(((back - z_next) ** 2).sum(axis=-1))
            jac = J.reshape(lead + (m, m))
        else:
            z = np.tanh(mlp_forward(self.enc, u))
            z_next = z + (A @ z[:, :, None])[:, :, 0]
            raw = mlp_forward(self.dec, z_next)
            jac = None
            jac_rho = gap = raw_rho = np.full(B, np.nan)
        action = self.from_unit(np.clip(raw, -1.0, 1.0))
        return KernelStep(A.reshape(lead + (h, h)), eig.reshape(lead + (h,)), rho.reshape(lead),
                          rho_a.reshape(lead), max_imag.reshape(lead), z.reshape(lead + (h,)),
                          z_next.reshape(lead + (h,)), raw.reshape(lead + (m,)), action.reshape(lead + (m,)),
                          jac, np.reshape(jac_rho, lead), np.reshape(gap, lead), np.reshape(raw_rho, lead))

    def _compiled(self, obs: np.ndarray, prev: np.ndarray, mode: int):
        """Run the compiled step; (out (1, L), eig (1, h)), or None where numpy must take the row (see _ckernel.c)."""
        out = np.empty((1, self._out_len))
        eig = np.empty((1, self.h), dtype=np.complex128) if mode else None
        try:
            status = self._plan.step(obs, prev, mode, out, eig)
        except (BufferError, ValueError):  # a non-contiguous or non-float64 row: numpy takes it
            return None
        return (out, eig) if status == 0 else None

    def _views(self, out: np.ndarray, eig: np.ndarray, diagnostics: bool, one: bool) -> KernelStep:
        """Return the KernelStep over the compiled step's buffers: leading shape (1,) if ``one``, else ()."""
        a, a_shape, j, j_shape, (rho, rho_a, imag, jac_rho, gap, raw_rho), (z, zn, raw, act) = (
            self._ix_one if one else self._ix_vec)
        return tuple.__new__(KernelStep, (  # the NamedTuple's own __new__ is a Python function: slower
            out[a].reshape(a_shape), eig if one else eig[0], out[rho], out[rho_a], out[imag], out[z], out[zn],
            out[raw], out[act], out[j].reshape(j_shape) if diagnostics else None, out[jac_rho], out[gap],
            out[raw_rho]))

    def _evaluate_one(self, obs: np.ndarray, prev: np.ndarray, diagnostics: bool) -> KernelStep:
        """``evaluate`` for one (s_t, a_{t-1}) pair (the monitor's hot path): the compiled step, else numpy."""
        if self._plan is not None:
            r = self._compiled(obs, prev, 2 if diagnostics else 1)
            if r is not None:
                return self._views(r[0], r[1], diagnostics, True)
        return self._evaluate_one_numpy(obs, prev, diagnostics)

    def compiled_step(self, obs: np.ndarray, prev: np.ndarray, diagnostics: bool = True) -> Optional[KernelStep]:
        """Run the compiled step on one (n,) observation and one (m,) action (fields without a leading dimension).

        None where it cannot run: the numpy backend, an input that is not finite or not a contiguous
        float64 vector of the right length (the caller validates and takes ``evaluate``).
        """
        if self._plan is None:
            return None
        r = self._compiled(obs, prev, 2 if diagnostics else 1)
        return None if r is None else self._views(r[0], r[1], diagnostics, False)

    def compiled_row(self, obs: np.ndarray, prev: np.ndarray, diagnostics: bool = True) -> Optional[KernelStep]:
        """Run the compiled step on one (n,) observation and (m,) action; the KernelStep with batch one.

        What ``evaluate(obs[None], prev[None], diagnostics)`` returns on the compiled backend, without its
        entry (the monitor's hot path, which has validated both); None as ``compiled_step``.
        """
        if self._plan is None:
            return None
        r = self._compiled(obs, prev, 2 if diagnostics else 1)
        return None if r is None else self._views(r[0], r[1], diagnostics, True)

    def compiled_action(self, obs: np.ndarray, prev: np.ndarray) -> Optional[np.ndarray]:
        """Return a_t (m,), clipped, by the compiled step (no eigenvalues or diagnostics); None as ``compiled_step``."""
        if self._plan is None:
            return None
        r = self._compiled(obs, prev, 0)
        return None if r is None else r[0][self._ix_action]

    def _evaluate_one_numpy(self, obs: np.ndarray, prev: np.ndarray, diagnostics: bool) -> KernelStep:
        """Run the numpy one-row step (reference and fallback), same values as the batched path, fewer calls.

        Only for networks that do not see a_{t-1} (the general path handles those);
        tests hold it to the batched path.
        """
        h = self.h
        u = (prev - self.low) * self._to_unit_scale - 1.0
        A = 2.0 * np.tanh(mlp_forward(self.dyn, (obs - self.obs_offset) * self.inv_obs_scale)).reshape(h, h)
        M = A + self._eye
        if self.eig_route is None:
            eig, mod = _sorted_eigenvalues_one(M)
            rho = mod[0]
            rho_a = np.abs(eig - 1.0).max()
            max_imag = np.abs(eig.imag).max()
        else:  # large h: tracked exterior eigenvalues, e.g. runtime/stability/dominant_eig.DominantEig
            eig, rho, rho_a, max_imag = self.eig_route(M)[:4]
        if diagnostics:
            pre_z, je_t = _mlp_jac_one(self.enc, u, self._eye_m)      # je_t: (m, h)
            z = np.tanh(pre_z)
            z_next = z + A @ z
            raw, jd_t = _mlp_jac_one(self.dec, z_next, self._eye)      # jd_t: (h, m)
            # J = diag(half) . dDec . M . diag(1 - z^2) . dEnc . diag(1/half); clipped rows are 0.
            J = (jd_t.T @ (M @ ((1.0 - z * z)[:, None] * je_t.T))) * (self._half_range[:, None] / self._half_range)
            raw_rho = abs(J[0, 0]) if self.m == 1 else np.abs(np.linalg.eigvals(J)).max()
            J[np.abs(raw) > 1.0] = 0.0
            jac_rho = abs(J[0, 0]) if self.m == 1 else np.abs(np.linalg.eigvals(J)).max()
            d = np.tanh(mlp_forward(self.enc, raw)) - z_next
            gap = math.sqrt(d @ d)
            jac = J[None]
        else:
            z = np.tanh(mlp_forward(self.enc, u))
            z_next = z + A @ z
            raw = mlp_forward(self.dec, z_next)
            jac, jac_rho, gap, raw_rho = None, math.nan, math.nan, math.nan
        action = self.low + (np.clip(raw, -1.0, 1.0) + 1.0) * self._half_range
        return KernelStep(A[None], eig[None], np.array([rho]), np.array([rho_a]), np.array([max_imag]), z[None],
                          z_next[None], raw[None], action[None], jac, np.array([jac_rho]), np.array([gap]),
                          np.array([raw_rho]))
