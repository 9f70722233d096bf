# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Requested vs achieved false-alarm rates of salsa-calibrate on held-out nominal episodes (BENCHMARKS.md).

    nice -n 5 .venv/bin/python bench/calibration_rates.py --splits 20

The shipped Pendulum model (salsa_ros/models/pendulum_h3.npz) in closed loop in the batched simulator
(salsa_ros.tools.ew_scenarios.simulate, 'pendulum_nominal': the benchmark's torque disturbance and sensor
noise), 2400 episodes of 400 steps (20 s each: swing-up from a random reset, then balancing: ALL nominal
operation, 13.3 h), seeds 300000-302399, written as a logged-array recording; then, for each of --splits hold-out
draws (--seed 0..N-1, half of the episodes held out), the exact command

    salsa-calibrate salsa_ros/models/pendulum_h3.npz runs/calibration_rates/nominal.npz --detector all \
        --rate-per-hour 1 | --rate-per-episode 0.05 --seed S --out runs/calibration_rates/cal_<rate>_<S>.yaml

Writes bench/results/calibration_rates.json and docs/figures/calibration_rates.png, with how often over the draws
the exact interval and the band a calibration at the request gives 95% of the time hold the request / the
held-out rate (a perfect procedure: about 83% and 95%). The built-in defaults of
the uncalibrated monitor (old: rho(I+A) > 1.0 for 3 steps; new: 1.40 for 3 steps) are measured on the same
held-out episodes of draw 0 with the same flag code.

The data are replayed once; each draw then runs salsa-calibrate's own steps (read_recordings, split_episodes,
calibrate_detector: what ``salsa-calibrate ... --seed S`` runs); a draw whose file
runs/calibration_rates/cal_<rate>_<S>.yaml exists (written by that command, or by an earlier run of this
script) is read instead of recomputed.
"""
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from salsa_ros import load_model  # noqa: E402
from salsa_ros.runtime import detectors as D  # noqa: E402
from salsa_ros.tools import calibrate as C  # noqa: E402
from salsa_ros.tools.ew_scenarios import DT, simulate  # noqa: E402

MODEL = "salsa_ros/models/pendulum_h3.npz"
SEEDS = np.arange(300000, 302400)


def main() -> int:
    import argparse
    import yaml
    ap = argparse.ArgumentParser()
    ap.add_argument("--rates", default="hour,episode")
    ap.add_argument("--splits", type=int, default=20, help="hold-out draws 0 .. N-1 per rate")
    a = ap.parse_args()
    t0 = time.time()
    out_dir = REPO / "runs" / "calibration_rates"
    out_dir.mkdir(parents=True, exist_ok=True)
    model = load_model(REPO / MODEL)
    npz = out_dir / "nominal.npz"
    if not npz.exists():
        ep = simulate("pendulum_nominal", model, SEEDS)
        np.savez(npz, obs=ep.obs, action=ep.action, dt=DT, model_id=model.model_id)
    t_sim = time.time() - t0
    res = {"command": f"nice -n 5 .venv/bin/python bench/calibration_rates.py --splits {a.splits}", "model": MODEL,
           "model_id": model.model_id, "seeds": f"{SEEDS[0]}-{SEEDS[-1]}", "episodes": len(SEEDS),
           "steps_per_episode": 400, "hours": len(SEEDS) * 400 * DT / 3600,
           "machine": f"{platform.machine()}, {os.cpu_count()} cores shared, Python {platform.python_version()}",
           "load_average_at_start": round(os.getloadavg()[0], 1),
           "simulate_s": round(t_sim, 1), "runs": []}
    # one replay; each draw then runs salsa-calibrate's own steps (read, split, fit, threshold, hold-out)
    args = C.build_parser().parse_args([MODEL, str(npz), "--rate-per-hour", "1", "--out", "x"])
    recs = C.read_recordings([str(npz)], model, args)
    eps = [e for r in recs for e in r.episodes]
    t1 = time.time()
    rp = C.replay(model, eps, progress=False)
    res["replay_s"] = round(time.time() - t1, 1)
    for name in a.rates.split(","):
        req = 1.0 if name == "hour" else 0.05
        for s in range(a.splits):
            path = out_dir / f"cal_{name}_{s}.yaml"
            t1 = time.time()
            if path.exists():  # written by this draw's salsa-calibrate command before (same code, same seeds)
                dets = yaml.safe_load(path.read_text())["detectors"]
            else:
                split = C.split_episodes(recs, eps, 0.5, "episode", s)
                dets = {}
                for n in D.CALIBRATABLE:
                    if n == "danger":
                        continue
                    r = C.calibrate_detector(n, model, eps, rp, split, name, req, 3, 5, 10)
                    dets[n] = {"threshold": r["config"].raise_threshold,
                               "achieved": {"calibration": r["calibration"], "holdout": r["holdout"]}}
                path.write_text(yaml.safe_dump({"detectors": dets}))
            res["runs"].append({"rate": name, "requested": req, "split_seed": s, "wall_s": round(time.time() - t1, 1),
                                "command": f"salsa-calibrate {MODEL} runs/calibration_rates/nominal.npz --detector all "
                                           f"--rate-per-{name} {req:g} --seed {s}",
                                "detectors": {k: {"threshold": v["threshold"], **v["achieved"]}
                                              for k, v in dets.items()}})
            print(f"[{time.time() - t0:7.1f}s] {name} draw {s}", flush=True)
    # the uncalibrated monitor's defaults on the held-out episodes of draw 0 (same flag code as the calibration)
    split = C.split_episodes(recs, eps, 0.5, "episode", 0)
    sc = C.score_all(D.PersistenceDetector("rho", 3, name="rho_persistence"), rp, 3)
    hours = C._hours(eps, split.holdout)
    res["defaults"] = {}
    for label, thr in (("old 1.0 x 3", 1.0), ("new 1.40 x 3", 1.40)):
        on = C.count_onsets(sc, split.holdout, C.risk_config(thr, 3, 5))[split.holdout]
        res["defaults"][label] = {"episodes_alarmed": int((on > 0).sum()), "episodes": int(split.holdout.sum()),
                                  "onsets": int(on.sum()), "hours": hours, "per_hour": float(on.sum() / hours),
                                  "per_hour_ci95": C.poisson_interval(int(on.sum()), hours),
                                  "per_episode_ci95": C.clopper_pearson(int((on > 0).sum()), int(split.holdout.sum()))}
    res["coverage"] = coverage(res)
    res["load_average_at_end"] = round(os.getloadavg()[0], 1)
    res["wall_s"] = round(time.time() - t0, 1)
    (REPO / "bench" / "results" / "calibration_rates.json").write_text(json.dumps(res, indent=1) + "\n")
    plot(res, REPO / "docs" / "figures" / "calibration_rates.png")
    print(json.dumps({k: v for k, v in res.items() if k != "runs"}, indent=1))
    return 0


def coverage(res: dict) -> dict:
    """Per rate and detector: in how many draws the exact interval holds the request, and the band the rate."""
    out = {}
    for r in res["runs"]:
        for n, d in r["detectors"].items():
            h = d["holdout"]
            if h.get("consistent_with_request") is None:
                continue
            lo, hi = h["per_hour_ci95"] if r["rate"] == "hour" else h["per_episode_ci95"]
            c = out.setdefault(r["rate"], {}).setdefault(n, dict(draws=0, exact_interval_covers=0, in_band=0))
            c["draws"] += 1
            c["exact_interval_covers"] += int(lo <= r["requested"] <= hi)
            c["in_band"] += int(bool(h["consistent_with_request"]))
    return out


def plot(res: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    names = list(res["runs"][0]["detectors"])
    for k, (rate, unit, req) in enumerate((("hour", "false alarms per hour", 1.0),
                                           ("episode", "share of episodes alarmed", 0.05))):
        ax = fig.add_subplot(1, 2, k + 1)
        runs = [r for r in res["runs"] if r["rate"] == rate]
        for i, n in enumerate(names):
            for j, r in enumerate(runs):
                h = r["detectors"][n]["holdout"]
                got = h["per_hour"] if rate == "hour" else h["per_episode"]
                lo, hi = h["per_hour_ci95"] if rate == "hour" else h["per_episode_ci95"]
                band = h["expected95_if_calibrated"]
                x = i + (j - (len(runs) - 1) / 2) * min(0.12, 0.8 / len(runs))
                ax.plot([x, x], band, color="0.8", lw=max(1.5, 6 * min(1.0, 5 / len(runs))), solid_capstyle="butt")
                ax.errorbar([x], [got], yerr=[[got - lo], [hi - got]], fmt="o", ms=3, color=f"C{i}", capsize=1)
        ax.axhline(req, color="k", ls="--", lw=1, label=f"requested {req:g}")
        ax.set_xticks(range(len(names)), names, rotation=15)
        ax.set_ylabel(f"held out: {unit}")
        ax.set_title(f"{'1 per hour' if rate == 'hour' else '5% of episodes'}: {len(runs)} hold-out draws")
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle("salsa-calibrate, Pendulum, all nominal operation: achieved (exact 95% CI) and, grey, where a "
                 "calibration at the request puts it 95% of the time", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
