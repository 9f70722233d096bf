# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""A training run's folder: SB3 checkpoints, their replay buffers, and the learning curve (progress.csv).

salsa-train and ``salsa-eval baseline`` both write and resume run folders through these helpers, so
neither tool imports the other for them.
"""
from __future__ import annotations

from pathlib import Path


def latest_checkpoint(ck_dir: Path):
    """Return the newest ``sb3_<N>_steps.zip`` in ``ck_dir`` (SB3's checkpoint names), or None."""
    ck = sorted(ck_dir.glob("sb3_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    return ck[-1] if ck else None


def replay_buffer_of(ck: Path) -> Path:
    """Return the replay buffer SB3 saves beside checkpoint ``ck`` (``sb3_replay_buffer_<N>_steps.pkl``)."""
    return ck.with_name(ck.name.replace("sb3_", "sb3_replay_buffer_").replace(".zip", ".pkl"))


def log_progress_to(model, folder, resumed: bool) -> None:
    """Send ``model``'s SB3 log to ``folder/progress.csv``, the learning curve ``read_progress`` reads.

    SB3's CSV logger truncates the file, so a resumed run first renames the earlier part to
    ``progress_until_<N>.csv`` (N: the step it resumes from).
    """
    from stable_baselines3.common.logger import configure
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if resumed and (folder / "progress.csv").exists():
        (folder / "progress.csv").rename(folder / f"progress_until_{model.num_timesteps}.csv")
    model.set_logger(configure(str(folder), ["csv"]))


def read_progress(folder) -> list[dict]:
    """Return the learning-curve rows of a run folder, its resumed segments joined, in step order.

    A resumed run renames the ``progress.csv`` it found to ``progress_until_<N>.csv`` (N: the
    checkpoint it resumed from) and starts a new one. The old file can hold rows logged after
    step N, before the interruption; the resumed run redid those steps, so they are left out.
    Each row gets ``segment``: the index of the file it came from, oldest first.
    Works on a salsa-train run directory and on a ``salsa-eval baseline`` checkpoint folder.
    """
    import csv
    folder = Path(folder)
    ends = sorted((int(p.stem.rsplit("_", 1)[1]), p) for p in folder.glob("progress_until_*.csv"))
    segments = ends + ([(float("inf"), folder / "progress.csv")] if (folder / "progress.csv").exists() else [])
    if not segments:
        raise FileNotFoundError(f"no progress.csv in {folder}")
    rows, start = [], -1.0
    for i, (end, path) in enumerate(segments):
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                step = float(r["time/total_timesteps"])
                if start < step <= end:
                    rows.append(dict(r, segment=i))
        start = end
    return rows
