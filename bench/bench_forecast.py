# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Cost per observation of the danger forecast, against the monitor's own step, in one run.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_forecast.py --n 1000 --json bench/results/forecast_cost.json
        [--model M --plant P]   (default: config/pendulum.yaml's monitor model_file and forecast_plant)

What is timed (one observation at a time, one core): the CPU time of the calling thread
(time.thread_time_ns) around one call, and the wall time (time.perf_counter_ns) beside it. On a shared
machine (load above the core count) the wall time measures the queue for the core; the thread's CPU
time is what the call costs a core of its own. On the
recorded closed-loop run tests/fixtures/pre_lean_run.npz with its executed actions:

  kernel        Kernel.evaluate of the shipped model (one row, diagnostics on): the monitor's floor
  monitor       StabilityMonitor.on_observation, no forecast: detector salsa where config/early_warning.yaml
                was fitted for the model (pendulum_h3.npz), else rho_persistence
  forecast      Forecaster.forecast alone (the plant, safe set pendulum, H = 25, K = 8)
  monitor+fc    StabilityMonitor.on_observation with that forecaster, every observation (forecast_every 1)
  monitor+fc/2  the same with forecast_every 2 (the mean over observations halves; the max does not)
  greybox       GreyBoxForecaster.observe + forecast (torque gain and offset identified over 40 steps)
  monitor+gb    StabilityMonitor.on_observation with the grey-box forecaster, every observation
  monitor+file  StabilityMonitor.on_observation with the forecaster config/pendulum.yaml builds (its grey-box and
                hold windows: since 2026-12-21 forecast_hold_window 20), every observation: what ships

The target (issue 27): the forecast's cost per observation at the shipped rate <= 10% of the control
period (Pendulum: 5 ms of 50 ms).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

PARAMS = REPO / "config" / "pendulum.yaml"


def shipped() -> tuple[Path, Path, dict]:
    """(model file, plant file, forecaster windows) of config/pendulum.yaml's monitor: what ships."""
    from salsa_ros.runtime.params_file import node_params
    mon = node_params(PARAMS, "monitor")
    return REPO / mon["model_file"], REPO / mon["forecast_plant"], {
        "greybox_window": mon.get("forecast_greybox_window", 0), "hold_window": mon.get("forecast_hold_window", 0)}


def stats(t) -> dict:
    t = np.asarray(t, dtype=float)
    return {"median_us": float(np.median(t)), "mean_us": float(t.mean()), "p99_us": float(np.percentile(t, 99)),
            "max_us": float(t.max()), "n": int(t.size)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--json", default="")
    p.add_argument("--model", default="", help="model file (default: config/pendulum.yaml's)")
    p.add_argument("--plant", default="", help="plant file (default: config/pendulum.yaml's forecast_plant)")
    a = p.parse_args()
    model_path, plant_path, windows = shipped()
    model_path, plant_path = Path(a.model or model_path), Path(a.plant or plant_path)
    from salsa_ros import load_model
    from salsa_ros.runtime import forecast as F
    from salsa_ros.runtime.monitor_core import StabilityMonitor
    from salsa_ros.runtime.risk import RiskConfig
    from salsa_ros.runtime import detectors as D
    model = load_model(model_path)
    try:
        D.load_calibration(None, model_id=model.model_id)
        detector = "salsa"
    except ValueError:  # config/early_warning.yaml belongs to another model
        detector = "rho_persistence"
    d = np.load(REPO / "tests" / "fixtures" / "pre_lean_run.npz")
    obs, act = d["obs"], d["act"]
    fc = F.load_forecaster(model, plant_path, "pendulum", horizon=25, members=8)
    gb = F.load_forecaster(model, plant_path, "pendulum", horizon=25, members=8, greybox_window=F.GREYBOX_WINDOW)
    as_file = F.load_forecaster(model, plant_path, "pendulum", horizon=25, members=8, **windows)
    n = a.n

    def loop(fn, warm=100):
        ts, ws = [], []
        for i in range(n + warm):
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            fn(i)
            if i >= warm:
                ts.append((time.thread_time_ns() - c0) / 1e3)
                ws.append((time.perf_counter_ns() - t0) / 1e3)
        return ts, ws

    prevs = np.vstack([model.reset_action[None], act[:-1]])
    out, wall = {}, {}
    cases = {"kernel": lambda i: model.fast.evaluate(obs[i % len(obs)][None], prevs[i % len(obs)][None]),
             "forecast": lambda i: fc.forecast(obs[i % len(obs)], prevs[i % len(obs)]),
             "greybox": lambda i: (gb.observe(obs[i % len(obs)], prevs[i % len(obs)]),
                                   gb.forecast(obs[i % len(obs)], prevs[i % len(obs)]))}
    for label, kw in (("monitor", {}), ("monitor+fc", {"forecaster": fc}),
                      ("monitor+fc/2", {"forecaster": fc, "forecast_every": 2}), ("monitor+gb", {"forecaster": gb}),
                      ("monitor+file", {"forecaster": as_file})):
        mon = StabilityMonitor(model, RiskConfig(0.7148, 0.7148, 1, 5), kreiss_every=0, detector=detector, **kw)

        def one(i, mon=mon):  # the action of the step before, then s_t (only the observation is evaluated)
            mon.on_action(prevs[i % len(obs)], i * 0.05)
            mon.on_observation(obs[i % len(obs)], i * 0.05)
        cases[label] = one
    for label, fn in cases.items():
        cpu, w = loop(fn)
        out[label], wall[label] = stats(cpu), stats(w)
    share = (out["monitor+fc"]["mean_us"] - out["monitor"]["mean_us"]) / 50_000.0
    share_gb = (out["monitor+gb"]["mean_us"] - out["monitor"]["mean_us"]) / 50_000.0
    res = {"model": str(model_path.relative_to(REPO) if model_path.is_relative_to(REPO) else model_path),
           "model_id": model.model_id, "plant": str(plant_path.name), "monitor_detector": detector,
           "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}, "
                      f"numpy {np.__version__}", "n": n, "load_avg": os.getloadavg(), "cpu_us": out, "wall_us": wall,
           "forecast_share_of_50ms_mean": share, "greybox_share_of_50ms_mean": share_gb,
           "greybox_over_forecast_median": out["greybox"]["median_us"] / out["forecast"]["median_us"],
           "forecast_over_kernel_median": out["forecast"]["median_us"] / out["kernel"]["median_us"],
           "file_windows": windows, "file_over_fc_mean": out["monitor+file"]["mean_us"] / out["monitor+fc"]["mean_us"]}
    for k, v in out.items():
        print(f"{k:14s} CPU median {v['median_us']:9.1f}  mean {v['mean_us']:9.1f}  p99 {v['p99_us']:9.1f} us"
              f"   (wall median {wall[k]['median_us']:9.1f} us)")
    print(f"forecast / kernel (CPU medians): {res['forecast_over_kernel_median']:.1f}; the forecast adds "
          f"{100 * share:.1f}% of the 50 ms control period to the monitor (CPU means), the grey-box one "
          f"{100 * share_gb:.1f}% (grey-box / nominal forecast, CPU medians: "
          f"{res['greybox_over_forecast_median']:.2f}); "
          f"load {res['load_avg']}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
