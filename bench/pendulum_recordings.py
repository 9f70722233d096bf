# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Nominal Pendulum recordings as logged arrays: what salsa-fit-plant and salsa-calibrate read.

    .venv/bin/python bench/pendulum_recordings.py --n 200 --seed0 7000000 --out runs/pendulum_nominal.npz

The shipped model in closed loop on the harm-aware benchmark's nominal family (salsa_ros.tools.harm_scenarios:
Pendulum-v1 with its unmeasured torque disturbance and sensor noise), episodes seed0 .. seed0 + n - 1
(the benchmark's calibration seeds by default), 400 steps each. Keys: obs (what the controller saw),
action (the executed action), episode, dt.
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
    a = p.parse_args()
    ep = HS.simulate_family("nominal", load_model(a.model), a.seed0 + np.arange(a.n))
    N, T = ep.obs.shape[:2]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez(a.out, obs=ep.obs.reshape(N * T, 3), action=ep.action.reshape(N * T, 1),
             episode=np.repeat(ep.seeds, T), dt=S.DT)
    print(f"{N} episodes x {T} steps -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
