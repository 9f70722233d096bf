# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The monitor at robot scale: per-observation cost at h = 32, 64, 128 with the paper's Humanoid networks.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_robot_scale.py [--n 600] [--json out.json]

Models: random weights (torch's default init; the dynamics network's last layer scaled so that
rho(I + A_t) is about 1-1.5 on the stream) in the shapes of the paper's Humanoid row: 348-dim state,
17 actions, dynamics [400, 200, 100] -> h^2, encoder and decoder [256, 256]; written as model files
and read back (the model-file limits admit h = 128). Observations: a Humanoid-v5 episode stream under
a smooth random policy (AR(1) actions, one observation per 15 ms MuJoCo step) when MuJoCo is installed,
else an AR(1) random walk; the model's obs_offset / obs_scale are the stream's mean and std (as a
trained model's normalisation would be).

Rows, one observation at a time on one core, in one process; wall time (time.perf_counter_ns) and the
thread's CPU time (time.thread_time_ns: what the call costs when it has the core, the figure to read on a
shared machine):

  kernel      Kernel.evaluate, one row, diagnostics on, full dgeev (the baseline)
  kernel_trk  the same with Kernel.eig_route = DominantEig(h) (runtime/stability/dominant_eig.py)
  pipe        MonitorPipeline.observation with config/pendulum.yaml's monitor features (action
              diagnostics, kreiss_every and its worker process) and detector rho_persistence
              (a calibrated detector exists for the shipped Pendulum model only), full dgeev
  pipe_trk    the same with the tracked route

and, for the tracked route, its error against the full solve on every observation of the stream
(max |drho|, |drho_a|, |dIm|), the largest reported backward-error bound, and how many steps fell
back to the full solve.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench_core import shipped_params, stats  # noqa: E402  (bench/ is on sys.path when run as a script)

HUMANOID = dict(obs_dim=348, action_dim=17, low=-0.4, high=0.4, dynamics=[400, 200, 100], ae=[256, 256])


def observation_stream(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, str]:
    """(obs (n, 348), executed actions (n, 17), source): Humanoid-v5 under AR(1) actions, or a random walk."""
    rng = np.random.default_rng(seed)
    m = HUMANOID["action_dim"]
    try:
        import gymnasium as gym
        env = gym.make("Humanoid-v5")
    except Exception as e:  # noqa: BLE001 - no MuJoCo: any import or build error means the same
        x = np.cumsum(rng.normal(0, 0.05, (n, HUMANOID["obs_dim"])), axis=0)
        a = np.clip(np.cumsum(rng.normal(0, 0.02, (n, m)), axis=0), -0.4, 0.4)
        return x, a, f"AR(1) random walk (Humanoid-v5 unavailable: {type(e).__name__})"
    obs, acts = [], []
    o, _ = env.reset(seed=seed)
    a = np.zeros(m)
    for _ in range(n):
        a = np.clip(0.9 * a + 0.1 * rng.uniform(-0.4, 0.4, m), -0.4, 0.4)
        obs.append(o)
        acts.append(a.copy())
        o, _, term, trunc, _ = env.step(a)
        if term or trunc:
            o, _ = env.reset(seed=int(rng.integers(1 << 30)))
    env.close()
    return np.asarray(obs), np.asarray(acts), "Humanoid-v5, AR(1) actions a <- 0.9 a + 0.1 U(-0.4, 0.4)"


def humanoid_model(h: int, obs: np.ndarray, d: str, seed: int = 0):
    """Write a random-weight Humanoid-shaped SALSA model file at latent size h and load it back."""
    import torch

    from salsa_ros import load_model, save_model
    from salsa_ros.tools.model import SalsaConfig, SalsaNet
    torch.manual_seed(seed + h)
    c = HUMANOID
    cfg = SalsaConfig(obs_dim=c["obs_dim"], action_dim=c["action_dim"], latent_dim=h,
                      action_low=[c["low"]] * c["action_dim"], action_high=[c["high"]] * c["action_dim"],
                      encoder_hidden=list(c["ae"]), decoder_hidden=list(c["ae"]), dynamics_hidden=list(c["dynamics"]),
                      obs_offset=obs.mean(0).astype(np.float32).tolist(),
                      obs_scale=np.maximum(obs.std(0), 1e-3).astype(np.float32).tolist())
    net = SalsaNet(cfg)
    with torch.no_grad():  # entries of A of order 1 / sqrt(h): a spectrum of radius about 0.5 around 1
        net.dynamics_net[-1].weight.mul_(1.5 / np.sqrt(h))
        net.dynamics_net[-1].bias.zero_()
    save_model(f"{d}/humanoid_h{h}.npz", net, "Humanoid-v5", provenance={"note": "random weights, benchmark"})
    return load_model(f"{d}/humanoid_h{h}.npz")


def _clocks(fn, n: int) -> tuple[list, list]:
    """Call fn(i) for i < n; return (wall us, CPU us of this thread) per call.

    Under contention (other processes on the cores) the wall time includes the time the thread waited for
    a core; the CPU time does not.
    """
    wall, cpu = [], []
    for i in range(n):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        fn(i)
        c1, t1 = time.thread_time_ns(), time.perf_counter_ns()
        wall.append((t1 - t0) / 1e3)
        cpu.append((c1 - c0) / 1e3)
    return wall, cpu


def time_kernel(model, obs, act, route=None) -> tuple[dict, list]:
    """Kernel.evaluate on the stream, one row, diagnostics on; (timings, (rho, rho_a, max_imag) per step)."""
    k = model.fast
    k.eig_route = route
    out = []
    prevs = np.vstack([model.reset_action[None], act[:-1]])

    def one(i):
        r = k.evaluate(obs[i][None], prevs[i][None], True)
        out.append((float(r.spectral_radius[0]), float(r.spectral_radius_a[0]), float(r.max_imag[0])))
    try:
        wall, cpu = _clocks(one, len(obs))
    finally:
        k.eig_route = None
    return {"wall": stats(wall), "cpu": stats(cpu), "backend": k.backend}, out


def time_pipe(model, params, obs, act, route=None, warmup: int = 50) -> dict:
    """MonitorPipeline.observation on the stream (its executed actions in between, not timed)."""
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.pipeline import MonitorPipeline
    from salsa_ros.runtime.risk import RiskConfig
    model.fast.eig_route = route
    mon = StabilityMonitor(model, RiskConfig(params["raise_threshold"], params["clear_threshold"],
                                             params["raise_steps"], params["clear_steps"]),
                           kreiss_every=params["kreiss_every"], detector=params["detector"],
                           action_diagnostics=params["action_diagnostics"])
    pipe = MonitorPipeline(mon)

    def one(i):
        pipe.observation(obs[i], i * 0.015)
    try:
        for i in range(warmup):
            one(i)
            pipe.action(act[i], i * 0.015)
        wall, cpu = [], []
        for i in range(warmup, len(obs)):
            w, c = _clocks(lambda _: one(i), 1)
            wall += w
            cpu += c
            pipe.action(act[i], i * 0.015)
    finally:
        pipe.close()
        model.fast.eig_route = None
    return {"wall": stats(wall), "cpu": stats(cpu)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=600, help="observations in the stream (each timed once per row)")
    ap.add_argument("--h", default="32,64,128")
    ap.add_argument("--json", help="write results here")
    a = ap.parse_args()
    from salsa_ros.runtime.stability.dominant_eig import DominantEig
    obs, act, source = observation_stream(a.n)
    p = dict(shipped_params(), detector="rho_persistence", raise_threshold=1.1315, clear_threshold=1.1315,
             calibration_file="")
    rows = {}
    with tempfile.TemporaryDirectory() as td:
        for h in [int(x) for x in a.h.split(",")]:
            model = humanoid_model(h, obs, td)
            kernel, exact = time_kernel(model, obs, act)
            route = DominantEig(h)
            bounds = []

            def tracked(M, route=route, bounds=bounds):
                r = route(M)
                bounds.append(r.bound)
                return r
            kernel_trk, approx = time_kernel(model, obs, act, tracked)
            err = np.abs(np.asarray(approx) - np.asarray(exact)).max(axis=0)
            rows[f"h{h}"] = {
                "kernel": kernel, "kernel_trk": kernel_trk,
                "pipe": time_pipe(model, p, obs, act), "pipe_trk": time_pipe(model, p, obs, act, DominantEig(h)),
                "rho_range": [float(np.min(np.asarray(exact)[:, 0])), float(np.max(np.asarray(exact)[:, 0]))],
                "trk_max_err": {"rho": float(err[0]), "rho_a": float(err[1]), "max_imag": float(err[2])},
                "trk_max_bound": float(max(bounds)), "trk_counts": dict(route.counts)}
    machine = f"{platform.machine()} cpus={os.cpu_count()} numpy {np.__version__}, load {os.getloadavg()[0]:.1f}"
    print(f"machine: {machine}; stream: {source}, {len(obs)} observations")
    print(f"{'h':>5} {'row':>10} {'wall median us':>15} {'wall p99':>9} {'CPU median us':>14} {'CPU p99':>8}")
    for name, r in rows.items():
        for k in ("kernel", "kernel_trk", "pipe", "pipe_trk"):
            w, c = r[k]["wall"], r[k]["cpu"]
            print(f"{name:>5} {k:>10} {w['median_us']:>15.0f} {w['p99_us']:>9.0f} {c['median_us']:>14.0f} "
                  f"{c['p99_us']:>8.0f}")
        print(f"{name:>5} rho in [{r['rho_range'][0]:.3f}, {r['rho_range'][1]:.3f}]; tracked vs full: max |drho| "
              f"{r['trk_max_err']['rho']:.1e}, |drho_a| {r['trk_max_err']['rho_a']:.1e}, |dIm| "
              f"{r['trk_max_err']['max_imag']:.1e}, max bound {r['trk_max_bound']:.1e}, {r['trk_counts']}")
    if a.json:
        Path(a.json).write_text(json.dumps({"command": " ".join(sys.argv), "machine": machine, "stream": source,
                                            "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
