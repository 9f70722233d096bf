# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
r"""Learning curves of training runs: episode return and periodic evaluations, one figure.

Usage::

    .venv/bin/python bench/learning_curve.py RUN [RUN ...] OUT.png
    .venv/bin/python bench/learning_curve.py runs/bipedal_h6_s1 runs/baselines/walker_td3_s1_checkpoints \
        docs/figures/bipedal_learning_curves.png

RUN is a salsa-train run directory or a ``salsa-eval baseline`` checkpoint folder; resumed
segments are joined (``salsa_ros.tools.checkpoints.read_progress``).
"""
from __future__ import annotations

import sys
from pathlib import Path


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__)
        return 2
    runs, out = [Path(a) for a in argv[:-1]], Path(argv[-1])
    from salsa_ros.tools.checkpoints import read_progress
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for i, run in enumerate(runs):
        rows = read_progress(run)

        def col(name):
            return [(float(r["time/total_timesteps"]), float(r[name])) for r in rows if r.get(name)]
        ep, ev = col("rollout/ep_rew_mean"), col("eval/mean_return")
        colour = f"C{i}"
        if ep:
            ax.plot(*zip(*ep), lw=0.8, color=colour, label=f"{run.name}: training episodes (mean of the last 100)")
        if ev:
            ax.plot(*zip(*ev), "o-", ms=3, color=colour, alpha=0.6,
                    label=f"{run.name}: periodic evaluation (seeds 1000+)")
        last = ep[-1][0] if ep else 0
        print(f"{run}: {len(ep)} rows, {len(ev)} evaluations, last step {last:.0f}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
