"""The learning curve of a salsa-train run directory (progress.csv): episode return and periodic evaluations.

Usage: ``.venv/bin/python bench/learning_curve.py runs/bipedal_h4_s1 docs/figures/bipedal_h4_learning_curve.png``
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__)
        return 2
    run, out = Path(argv[0]), Path(argv[1])
    rows = list(csv.DictReader(open(run / "progress.csv")))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def col(name):
        return [(float(r["time/total_timesteps"]), float(r[name])) for r in rows if r.get(name)]
    ep, ev = col("rollout/ep_rew_mean"), col("eval/mean_return")
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(*zip(*ep), lw=0.8, label="training episodes (mean of the last 100)")
    if ev:
        ax.plot(*zip(*ev), "o-", label="periodic evaluation (seeds 1000+)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(run.name)
    ax.grid(alpha=0.3)
    ax.legend()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}: {len(ep)} rows, {len(ev)} evaluations, last step {ep[-1][0]:.0f}" if ep else out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
