# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-sweep: a tiny grid (two seeds, a few hundred steps) on a local Ray instance, its results table and
curves, each run's provenance, and the resume rules (finished runs skipped, an interrupted one resumed)."""
import json
from pathlib import Path

import pytest
import yaml

pytest.importorskip("ray")
pytest.importorskip("stable_baselines3")

from salsa_ros import load_model  # noqa: E402
from salsa_ros.tools.sweep import expand, load_sweep, main, run_status  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _sweep(tmp_path) -> Path:
    doc = {"name": "tiny", "out": str(tmp_path / "sweep"), "seeds": [0, 1],
           "envs": {"pendulum": str(REPO / "config/train/pendulum_ppo.yaml")},
           "variants": {"h2": {"latent_dim": 2}},
           "overrides": {"steps": 512, "ae_steps": 100, "eval_freq": 0, "final_eval_seeds": 2,
                         "checkpoint_freq": 256, "actor": [16, 16], "critic": [16, 16], "encoder": [16],
                         "decoder": [16], "ppo": {"n_envs": 2, "n_steps": 128, "batch_size": 64, "n_epochs": 1}}}
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_tiny_sweep_runs_writes_its_table_and_resumes(tmp_path):
    sweep = _sweep(tmp_path)
    assert main([str(sweep), "--num-cpus", "2", "--no-progress"]) == 0
    out = tmp_path / "sweep"
    runs = {r.seed: Path(r.out) for r in expand(load_sweep(sweep))}
    ids = {}
    for seed, run in runs.items():
        m = load_model(run / "model.npz")
        prov = m.metadata["provenance"]
        assert prov["seed"] == seed and prov["steps"] == 512 and m.latent_dim == 2
        assert prov["command"].startswith("salsa-train --config") and f"--seed {seed}" in prov["command"]
        ids[seed] = m.model_id
    res = json.loads((out / "results.json").read_text())
    (row,) = res["rows"]
    means = [load_model(runs[s] / "model.npz").metadata["provenance"]["evaluation"]["mean"] for s in (0, 1)]
    assert row["seeds"] == {"0": means[0], "1": means[1]} or row["seeds"] == {0: means[0], 1: means[1]}
    assert row["mean"] == pytest.approx(sum(means) / 2)
    assert f"{means[0]:.1f}" in (out / "results.md").read_text()
    assert (out / "curves.png").stat().st_size > 1000
    # again: both finished, nothing is trained (the logs do not grow), the files stay
    sizes = {s: (r / "train.log").stat().st_size for s, r in runs.items()}
    assert main([str(sweep), "--num-cpus", "2", "--no-progress"]) == 0
    assert {s: (r / "train.log").stat().st_size for s, r in runs.items()} == sizes
    assert {s: load_model(r / "model.npz").model_id for s, r in runs.items()} == ids
    # seed 1 interrupted after its first checkpoint: it resumes from there, seed 0 is skipped
    (runs[1] / "model.npz").unlink()
    (runs[1] / "checkpoints" / "sb3_512_steps.zip").unlink()
    assert [run_status(r) for r in expand(load_sweep(sweep))] == ["finished", "interrupted"]
    assert main([str(sweep), "--num-cpus", "2", "--no-progress"]) == 0
    prov = load_model(runs[1] / "model.npz").metadata["provenance"]
    assert prov["resumed_with"] and "[resume] from" in (runs[1] / "train.log").read_text()
    assert (runs[0] / "train.log").stat().st_size == sizes[0]


def test_a_bad_sweep_file_is_refused_in_one_line(tmp_path, capsys):
    sweep = _sweep(tmp_path)
    doc = yaml.safe_load(sweep.read_text())
    doc["variants"] = {"bad": {"latent_dims": 3}}
    sweep.write_text(yaml.safe_dump(doc))
    assert main([str(sweep)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "run pendulum_bad_s0" in err and "latent_dims" in err
    doc["variants"] = {"ok": {}}
    doc["seeds"] = []
    sweep.write_text(yaml.safe_dump(doc))
    assert main([str(sweep)]) == 2
    assert "'seeds' is required" in capsys.readouterr().err
