# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Nominal Pendulum recordings as logged arrays: what salsa-fit-plant and salsa-calibrate read.

    .venv/bin/python bench/pendulum_recordings.py --n 200 --seed0 7000000 --out runs/pendulum_nominal.npz
    .venv/bin/python bench/pendulum_recordings.py --n 1100 --seed0 7300000 --out runs/pendulum_cal6h.npz \
        --forecast-plant salsa_ros/models/plants/pendulum_h3.npz --forecast-greybox-window 40 --workers 2

The shipped model in closed loop on the harm-aware benchmark's nominal family (salsa_ros.tools.harm_scenarios:
Pendulum-v1 with its unmeasured torque disturbance and sensor noise), episodes seed0 .. seed0 + n - 1
(the benchmark's calibration seeds by default), 400 steps each. Keys: obs (what the controller saw),
action (the executed action), episode, dt. With ``--forecast-plant`` also forecast_exit_probability, the
danger forecast as the monitor with those parameters (safe set pendulum, H 25, K 8) records it, so
salsa-calibrate reads it as recorded instead of replaying it; NaN outside the safe set. Under the plant
file's "inside" arm rule it is computed only where the detector is armed (elsewhere its score is 0 whatever
the forecast says) and 0 elsewhere inside; under "held" at every step inside (the rule reads it to arm).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools import ew_scenarios as S  # noqa: E402
from salsa_ros.tools import harm_benchmark as HB  # noqa: E402
from salsa_ros.tools import harm_scenarios as HS  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default=HB.DEFAULT_MODEL)
    p.add_argument("--n", type=int, default=200)
    p.add_argument("--seed0", type=int, default=HB.SEED_CAL)
    p.add_argument("--out", default="runs/pendulum_nominal.npz")
    p.add_argument("--forecast-plant", default="")
    p.add_argument("--forecast-greybox-window", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    a = p.parse_args()
    model = load_model(a.model)
    ep = HS.simulate_family("nominal", model, a.seed0 + np.arange(a.n))
    N, T = ep.obs.shape[:2]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    extra = {}
    if a.forecast_plant:
        from salsa_ros.runtime.forecast import load_forecaster
        fc = load_forecaster(model, a.forecast_plant, "pendulum", 25, 8, greybox_window=a.forecast_greybox_window)
        inside_rule = fc.arm_rule == "inside"  # the held rule reads p before it arms: compute it everywhere inside
        p_exit = HB.forecast_scores(fc, ep, np.zeros(N, int), label="recording",
                                    arm_steps=fc.arm_steps if inside_rule else None,
                                    workers=a.workers)
        extra["forecast_exit_probability"] = p_exit.reshape(N * T)
    np.savez(a.out, obs=ep.obs.reshape(N * T, 3), action=ep.action.reshape(N * T, 1),
             episode=np.repeat(ep.seeds, T), dt=S.DT, **extra)
    print(f"{N} episodes x {T} steps -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
