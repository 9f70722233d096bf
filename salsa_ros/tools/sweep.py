# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-sweep``: a grid of salsa-train runs (environments x variants x seeds) on Ray.

    salsa-sweep config/sweeps/latent_ablation.yaml [--address ray://host:10001] [--num-cpus N]
                [--out DIR] [--dry-run] [--no-progress]

A sweep file names the grid:

    name: latent_ablation
    out: runs/sweeps/latent_ablation        # one folder per run below it: <env>_<variant>_s<seed>
    seeds: [0, 1, 2]
    envs:                                   # name: a training config (config/train/*.yaml)
      pendulum: config/train/pendulum_ppo.yaml
    variants:                               # name: TrainConfig fields that differ from the config
      h3: {latent_dim: 3}
      h8: {latent_dim: 8}
    overrides: {steps: 100000}              # applied to every run (before the variant's)
    cpus_per_run: 1

Each run is ``salsa_ros.tools.train.train`` in a Ray task (one torch thread), in its own run folder
with the provenance salsa-train writes; its command is recorded as the salsa-train command that
reproduces it. Without ``--address`` a local Ray instance is started (``--num-cpus``, default all);
with it the sweep joins that cluster, whose workers must have salsa_ros installed and see ``out``
(a shared file system). Resumable: a run whose model.npz holds its final evaluation is skipped, one
with a checkpoint resumes from it (``--resume``), the others start. The sweep ends with
``results.md`` / ``results.json`` (the final 100-seed evaluation of every run: per variant the mean of
the seeds' means and its spread over seeds) and ``curves.png`` (training-episode returns against steps,
mean over seeds with the min-max band, one panel per environment) in ``out``.
"""
from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

__all__ = ["SweepSpec", "RunSpec", "load_sweep", "expand", "run_status", "run_one", "run_sweep", "collect",
           "write_results", "plot_curves", "main"]


@dataclass
class RunSpec:
    """One cell of the grid."""

    env: str
    """The sweep's name of the environment (its training config)."""
    variant: str
    """The variant's name."""
    seed: int
    """Training seed."""
    config: str
    """Training config file (absolute)."""
    settings: dict
    """The TrainConfig fields set on top of the config (overrides, then the variant, then seed and out)."""
    out: str
    """The run folder (absolute)."""

    @property
    def name(self) -> str:
        return f"{self.env}_{self.variant}_s{self.seed}"

    def command(self) -> str:
        """Return the salsa-train command that reproduces this run."""
        sets = [f"--set={k}={json.dumps(v)}" for k, v in self.settings.items()
                if k not in ("seed", "out", "progress_bar")]
        return shlex.join(["salsa-train", "--config", self.config, "--seed", str(self.seed), *sets,
                           "--out", self.out, "--no-progress"])


@dataclass
class SweepSpec:
    """A sweep file, its paths made absolute."""

    name: str
    out: str
    seeds: list
    envs: dict
    variants: dict = field(default_factory=lambda: {"default": {}})
    overrides: dict = field(default_factory=dict)
    cpus_per_run: float = 1.0
    source: str = ""


def load_sweep(path, out: str | None = None) -> SweepSpec:
    """Read and check a sweep file; relative paths are taken from the working directory."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sweep file not found: {path}")
    d = yaml.safe_load(path.read_text()) or {}
    if not isinstance(d, dict):
        raise ValueError(f"sweep file {path}: expected a mapping, got {type(d).__name__}")
    known = {"name", "out", "seeds", "envs", "variants", "overrides", "cpus_per_run"}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"sweep file {path}: unknown keys {unknown}; known: {sorted(known)}")
    for key in ("seeds", "envs"):
        if not d.get(key):
            raise ValueError(f"sweep file {path}: '{key}' is required and must not be empty")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in d["seeds"]):
        raise ValueError(f"sweep file {path}: seeds must be integers, got {d['seeds']!r}")
    envs = {}
    for name, cfg in dict(d["envs"]).items():
        p = Path(cfg).resolve()
        if not p.is_file():
            raise ValueError(f"sweep file {path}: env {name!r}: training config {cfg} not found")
        envs[str(name)] = str(p)
    variants = dict(d.get("variants") or {"default": {}})
    for name, v in variants.items():
        if not isinstance(v, dict):
            raise ValueError(f"sweep file {path}: variant {name!r} must map TrainConfig fields to values")
    folder = Path(out or d.get("out") or f"runs/sweeps/{path.stem}").resolve()
    spec = SweepSpec(name=str(d.get("name") or path.stem), out=str(folder),
                     seeds=list(d["seeds"]), envs=envs, variants={str(k): v for k, v in variants.items()},
                     overrides=dict(d.get("overrides") or {}), cpus_per_run=float(d.get("cpus_per_run", 1.0)),
                     source=str(path.resolve()))
    from salsa_ros.tools.train import load_config
    for run in expand(spec):  # every cell must be a valid TrainConfig before anything starts
        try:
            load_config(run.config, run.settings)
        except (TypeError, ValueError) as e:
            raise ValueError(f"sweep file {path}: run {run.name}: {e}") from None
    return spec


def expand(spec: SweepSpec) -> list[RunSpec]:
    """Return the grid's runs, environments x variants x seeds, in that order."""
    runs = []
    for (env, cfg), (variant, v), seed in itertools.product(spec.envs.items(), spec.variants.items(), spec.seeds):
        out = str(Path(spec.out) / f"{env}_{variant}_s{seed}")
        settings = {**spec.overrides, **v, "seed": int(seed), "out": out, "progress_bar": False}
        runs.append(RunSpec(env, variant, int(seed), cfg, settings, out))
    return runs


def run_status(run: RunSpec) -> str:
    """Return 'finished' (model.npz with its final evaluation), 'interrupted' (a checkpoint) or 'new'."""
    out = Path(run.out)
    model = out / "model.npz"
    if model.is_file():
        from salsa_ros import ModelFileError, load_model
        try:
            if load_model(model).metadata["provenance"].get("evaluation") is not None:
                return "finished"
        except ModelFileError:
            pass
    from salsa_ros.tools.checkpoints import latest_checkpoint
    if (out / "config.yaml").is_file() and latest_checkpoint(out / "checkpoints") is not None:
        return "interrupted"
    return "new"


def run_one(run: RunSpec) -> dict:
    """Train one run in this process (a Ray task calls this); returns its record for the results."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    torch.set_num_threads(1)
    from salsa_ros import load_model
    from salsa_ros.tools.train import load_config, train
    status = run_status(run)
    rec = {"name": run.name, "env": run.env, "variant": run.variant, "seed": run.seed, "out": run.out,
           "before": status}
    if status != "finished":
        Path(run.out).mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        with open(Path(run.out) / "train.log", "a") as log, contextlib.redirect_stdout(log), \
                contextlib.redirect_stderr(log):
            train(load_config(run.config, run.settings), command=run.command(), resume=status == "interrupted")
        rec["wall_s"] = time.time() - t0
    prov = load_model(Path(run.out) / "model.npz").metadata["provenance"]
    ev = prov["evaluation"]
    rec.update(mean=ev["mean"], std=ev["std"], eval_seeds=len(ev["seeds"]), steps=prov["steps"],
               train_wall_s=prov.get("train_wall_s"), model_id=load_model(Path(run.out) / "model.npz").model_id)
    return rec


def run_sweep(spec: SweepSpec, address: str | None = None, num_cpus: int | None = None, progress: bool = True,
              log=print) -> list[dict]:
    """Run every cell of the grid on Ray (skipping the finished ones); returns one record per run.

    A run that raises is recorded with its error (the others go on) and the sweep's exit status says so.
    """
    import ray
    runs = expand(spec)
    todo = [r for r in runs if run_status(r) != "finished"]
    log(f"[sweep] {spec.name}: {len(runs)} runs, {len(runs) - len(todo)} finished already, {len(todo)} to run "
        f"-> {spec.out}")
    records = {r.name: None for r in runs}
    for r in runs:
        if r not in todo:
            records[r.name] = run_one(r)  # reads the finished run's file; trains nothing
    if todo:
        # the workers import this salsa_ros (a source tree or an install), one torch/BLAS thread each
        pkg_root = str(Path(__file__).resolve().parents[2])
        env_vars = {"OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(
            p for p in (pkg_root, os.environ.get("PYTHONPATH", "")) if p)}
        kw = dict(runtime_env={"env_vars": env_vars}, log_to_driver=False)
        if address:
            ray.init(address=address, **kw)
        else:
            # Ray starts its workers 15 nice levels below the driver by default: a sweep started with
            # `nice -n 10` would train at 19 (last in line); the workers keep the driver's level instead
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(num_cpus=num_cpus, include_dashboard=False, **kw)
        try:
            task = ray.remote(num_cpus=spec.cpus_per_run)(run_one)
            pending = {task.remote(r): r for r in todo}
            bar = None
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=len(todo), desc=f"sweep {spec.name}", unit="run", file=sys.stderr)
            while pending:
                # a timeout, so that Ctrl-C reaches Python (and the finally: ray.shutdown) while runs train
                done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                if not done:
                    continue
                r = pending.pop(done[0])
                try:
                    records[r.name] = ray.get(done[0])
                    log(f"[sweep] {r.name}: {records[r.name]['mean']:.1f} ± {records[r.name]['std']:.1f}")
                except Exception as e:  # noqa: BLE001 - a failed run is recorded, never lost
                    first = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                    records[r.name] = {"name": r.name, "env": r.env, "variant": r.variant, "seed": r.seed,
                                       "out": r.out, "error": first[:300]}
                    log(f"[sweep] {r.name} failed: {first[:300]} (log: {r.out}/train.log)")
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        finally:
            ray.shutdown()
    return [records[r.name] for r in runs]


# --------------------------------------------------------------------------- results
def collect(records: list[dict]) -> list[dict]:
    """Return one row per (env, variant): each seed's mean, the mean over seeds and its spread (sd, ddof 0)."""
    rows = {}
    for rec in records:
        key = (rec["env"], rec["variant"])
        row = rows.setdefault(key, {"env": key[0], "variant": key[1], "seeds": {}, "failed": []})
        if "error" in rec:
            row["failed"].append(rec["seed"])
        else:
            row["seeds"][rec["seed"]] = rec["mean"]
            row["steps"] = rec["steps"]
    for row in rows.values():
        m = list(row["seeds"].values())
        row["mean"] = float(np.mean(m)) if m else float("nan")
        row["sd_over_seeds"] = float(np.std(m)) if m else float("nan")
    return list(rows.values())


def write_results(spec: SweepSpec, records: list[dict], command: str) -> Path:
    """Write results.json and results.md to the sweep's folder; return the markdown's path."""
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = collect(records)
    (out / "results.json").write_text(json.dumps({"sweep": spec.name, "source": spec.source, "command": command,
                                                  "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "rows": rows,
                                                  "runs": records}, indent=1, default=str))
    lines = [f"# Sweep {spec.name}", "", f"`{command}`", "",
             f"Final evaluation of each run's model.npz (its provenance's 'evaluation'); seeds {spec.seeds}.", "",
             "| env | variant | steps | " + " | ".join(f"seed {s}" for s in spec.seeds) +
             " | mean ± sd over seeds |", "|---|---|---|" + "---|" * (len(spec.seeds) + 1)]
    for row in rows:
        cells = [f"{row['seeds'][s]:.1f}" if s in row["seeds"] else ("failed" if s in row["failed"] else "-")
                 for s in spec.seeds]
        lines.append(f"| {row['env']} | {row['variant']} | {row.get('steps', '-')} | " + " | ".join(cells) +
                     f" | {row['mean']:.1f} ± {row['sd_over_seeds']:.1f} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    return out / "results.md"


def plot_curves(spec: SweepSpec, path: Path | None = None, points: int = 50) -> Path:
    """Plot training-episode returns against steps: per env a panel, per variant mean over seeds and min-max."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from salsa_ros.tools.checkpoints import read_progress
    path = Path(path or Path(spec.out) / "curves.png")
    envs = list(spec.envs)
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs):
        for variant in spec.variants:
            curves = []
            for seed in spec.seeds:
                run = Path(spec.out) / f"{env}_{variant}_s{seed}"
                try:
                    rows = [r for r in read_progress(run) if r.get("rollout/ep_rew_mean", "") != ""]
                except FileNotFoundError:
                    continue
                if rows:
                    curves.append((np.array([float(r["time/total_timesteps"]) for r in rows]),
                                   np.array([float(r["rollout/ep_rew_mean"]) for r in rows])))
            if not curves:
                continue
            end = min(c[0][-1] for c in curves)
            grid = np.linspace(min(c[0][0] for c in curves), end, points)
            ys = np.array([np.interp(grid, x, y) for x, y in curves])
            ax.plot(grid, ys.mean(0), label=f"{variant} ({len(curves)} seeds)")
            ax.fill_between(grid, ys.min(0), ys.max(0), alpha=0.2)
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("training episode return", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle(f"sweep {spec.name}: mean over seeds, band min-max", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- CLI
def main(argv=None) -> int:
    """``salsa-sweep``: run a sweep file's grid on Ray, then write its results table and learning curves."""
    p = argparse.ArgumentParser(prog="salsa-sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", help="sweep file (config/sweeps/*.yaml)")
    p.add_argument("--address", help="an existing Ray cluster (e.g. ray://head:10001 or auto); default: a local one")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local instance (default: all)")
    p.add_argument("--out", help="sweep folder instead of the file's 'out'")
    p.add_argument("--dry-run", action="store_true", help="list the runs and their status; train nothing")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    argv_list = sys.argv[1:] if argv is None else list(argv)
    command = "salsa-sweep " + shlex.join(argv_list)
    try:
        spec = load_sweep(a.sweep, a.out)
    except ValueError as e:
        print(f"salsa-sweep: {e}", file=sys.stderr)
        return 2
    if a.dry_run:
        for r in expand(spec):
            print(f"{run_status(r):>11}  {r.name}  {r.command()}")
        return 0
    try:
        import ray  # noqa: F401
    except ImportError:
        print("salsa-sweep: needs ray (pip install ray, or salsa_ros[sweep])", file=sys.stderr)
        return 2
    records = run_sweep(spec, a.address, a.num_cpus, progress=not a.no_progress)
    md = write_results(spec, records, command)
    fig = plot_curves(spec)
    print(md.read_text())
    print(f"[sweep] wrote {md}, {md.with_suffix('.json')}, {fig}")
    failed = [r["name"] for r in records if "error" in r]
    if failed:
        print(f"salsa-sweep: {len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
