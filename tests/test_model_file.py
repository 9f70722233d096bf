# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Model file: round trip, and every way a file can be bad gives one clear error (and no allocation, no code)."""
import json
import os
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import salsa_ros
from salsa_ros import ModelFileError, load_model, save_model
from salsa_ros.runtime.model_file import FORMAT, LIMITS, compute_model_id, convert_model

REPO = Path(__file__).resolve().parents[1]


def test_round_trip_keeps_weights_and_metadata(small_net, tmp_path, rng):
    net, info = small_net
    prov = {"command": "salsa-train --config x", "seed": 3, "steps": 1234,
            "eval": {"mean": -150.0, "std": 80.0, "seeds": [0, 1]}, "recon_mse": info["recon_mse"]}
    mid = save_model(tmp_path / "m.npz", net, "Pendulum-v1", provenance=prov)
    m = load_model(tmp_path / "m.npz")
    assert m.model_id == mid and len(mid) == 12
    assert m.metadata["provenance"] == prov
    assert m.metadata["env_id"] == "Pendulum-v1"
    assert m.metadata["library_version"] == salsa_ros.__version__
    assert m.metadata["config"]["latent_dim"] == 3
    assert (m.obs_dim, m.action_dim, m.latent_dim) == (3, 1, 3)
    obs, prev = rng.normal(size=(9, 3)), rng.uniform(-2, 2, (9, 1))
    with torch.no_grad():
        ref = net.double().step(torch.tensor(obs), torch.tensor(prev))
    net.float()
    np.testing.assert_allclose(m.act(obs, prev), ref.action.numpy(), rtol=0, atol=1e-12)
    # Saving the same net again gives the same id; one changed weight gives another.
    assert save_model(tmp_path / "m2.npz", net, "Pendulum-v1", provenance=prov) == mid
    arrays = dict(m.arrays)
    arrays["decoder.0.bias"] = arrays["decoder.0.bias"].copy()
    arrays["decoder.0.bias"][0] += np.float32(1e-3)
    assert compute_model_id(arrays, m.metadata) != mid


def test_writer_refuses_other_suffixes(small_net, tmp_path):
    with pytest.raises(ValueError, match=r"\.npz"):
        save_model(tmp_path / "m.pt", small_net[0], "Pendulum-v1")


# --- building bad files -----------------------------------------------------------------------------------
def _entries(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _meta(entries) -> dict:
    return json.loads(entries["__metadata__"].tobytes())


def _write(path, entries, meta=None, fix_id=True):
    """Write a model file from raw entries; with ``fix_id`` the stored id is recomputed so that only the
    defect under test is present."""
    e = dict(entries)
    if meta is not None:
        if fix_id:
            weights = {k: v for k, v in e.items() if not k.startswith("__")}
            meta = dict(meta, model_id=compute_model_id(weights, meta))
        e["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **e)
    return path


def _expect(path, *fragments):
    with pytest.raises(ModelFileError) as e:
        load_model(path)
    msg = str(e.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, msg
    return msg


def test_missing_file_and_missing_directory(tmp_path):
    _expect(tmp_path / "nope.npz", "not found")
    # A directory in the path that does not exist is an error, not the shipped model of that name.
    _expect("no_such_dir/pendulum_h3.npz", "not found", "no_such_dir")
    assert load_model("pendulum_h3.npz").model_id == load_model(REPO / "salsa_ros/models/pendulum_h3.npz").model_id


def test_directory_is_not_a_model(tmp_path):
    _expect(tmp_path, "not a file")


def test_corrupt_and_truncated(small_model_path, tmp_path):
    (tmp_path / "junk.npz").write_bytes(os.urandom(2000))
    _expect(tmp_path / "junk.npz", "corrupt")
    data = small_model_path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    _expect(tmp_path / "trunc.npz", "corrupt")
    (tmp_path / "empty.npz").write_bytes(b"")
    _expect(tmp_path / "empty.npz", "corrupt")


def test_a_flipped_byte_in_a_weight_is_refused(small_model_path, tmp_path):
    e = _entries(small_model_path)
    w = e["dynamics_net.2.weight"].copy()
    w.view(np.uint8)[5] ^= 0x10
    e["dynamics_net.2.weight"] = w
    _expect(_write(tmp_path / "flip.npz", e), "model id mismatch", _meta(e)["model_id"])
    # ... and so is a changed metadata field under the old id.
    e = _entries(small_model_path)
    meta = _meta(e)
    meta["env_id"] = "CartPole-v1"
    _expect(_write(tmp_path / "env.npz", e, meta, fix_id=False), "model id mismatch")


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ['SALSA_EVIL_MARKER']}",))


def test_loading_never_executes_code(small_model_path, tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.setenv("SALSA_EVIL_MARKER", str(marker))
    # a pickled object array inside an npz (np.load would need allow_pickle=True to run it)
    e = _entries(small_model_path)
    e["encoder.0.bias"] = np.array([_Evil()], dtype=object)
    _expect(_write(tmp_path / "evil.npz", e), "encoder.0.bias")
    # a torch file whose pickle would run code, and a bare pickle
    torch.save({"format": FORMAT, "schema_version": 1, "evil": _Evil()}, tmp_path / "evil.pt")
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps(_Evil()))
    _expect(tmp_path / "evil.pt", "corrupt")
    _expect(tmp_path / "evil.pkl", "corrupt")
    assert not marker.exists()


def test_not_a_salsa_file(tmp_path):
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    _expect(tmp_path / "other.npz", "not a salsa_ros model")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    _expect(tmp_path / "other.pt", "not a salsa_ros model")


def test_unknown_schema_version(small_model_path, tmp_path):
    e = _entries(small_model_path)
    e["__format__"] = np.frombuffer(json.dumps({"format": FORMAT, "schema_version": 99}).encode(), dtype=np.uint8)
    _expect(_write(tmp_path / "v99.npz", e), "schema version 99")


def test_metadata_problems(small_model_path, tmp_path):
    e = _entries(small_model_path)
    e["__metadata__"] = np.frombuffer(b"{not json", dtype=np.uint8)
    _expect(_write(tmp_path / "badjson.npz", e), "unreadable metadata")
    e = _entries(small_model_path)
    meta = _meta(e)
    del meta["provenance"]
    _expect(_write(tmp_path / "noprov.npz", e, meta), "provenance")
    meta = _meta(e)
    meta["config"]["latent_dim"] = -1
    _expect(_write(tmp_path / "badcfg.npz", e, meta), "invalid config", "latent_dim")


@pytest.mark.parametrize("field,value,fragment", [
    ("dynamics_hidden", [20000, 20000], "exceeds the limits"),
    ("dynamics_hidden", [10 ** 7, 10 ** 7], "exceeds the limits"),
    ("dynamics_hidden", [4096] * 8, "parameters"),
    ("latent_dim", 10 ** 4, "exceeds the limit"),
    ("obs_dim", 10 ** 13, "exceeds the limit"),
    ("obs_dim", 10 ** 8, "exceeds the limit"),
    ("obs_dim", 3.0, "positive int"),
    ("reset_action", [1e6], "outside the action box"),
    ("dynamics_uses_prev_action", "yes", "true or false"),
])
def test_config_that_would_allocate_or_lie_is_refused_before_anything_is_built(small_model_path, tmp_path,
                                                                               field, value, fragment):
    e = _entries(small_model_path)
    meta = _meta(e)
    meta["config"][field] = value
    _expect(_write(tmp_path / "big.npz", e, meta), "invalid config", fragment)


def test_metadata_that_contradicts_the_weights(small_model_path, tmp_path):
    e = _entries(small_model_path)
    meta = _meta(e)
    meta["config"]["action_low"] = None  # the config then defaults to -1, the weights' box says -2
    _expect(_write(tmp_path / "low.npz", e, meta), "action_low", "contradicts")


def test_weights_that_do_not_match_the_config(small_model_path, tmp_path):
    e = _entries(small_model_path)
    meta = _meta(e)
    meta["config"]["latent_dim"] = 4  # weights are for h = 3
    _expect(_write(tmp_path / "h4.npz", e, meta), "shape")
    e = _entries(small_model_path)
    del e["decoder.0.weight"]
    _expect(_write(tmp_path / "missing.npz", e), "missing", "decoder.0.weight")
    e = _entries(small_model_path)
    e["encoder.0.bias"] = e["encoder.0.bias"].copy()
    e["encoder.0.bias"][0] = np.nan
    _expect(_write(tmp_path / "nan.npz", e), "NaN")
    e = _entries(small_model_path)
    e["encoder.0.bias"] = e["encoder.0.bias"].astype(np.complex128) + 1j
    _expect(_write(tmp_path / "complex.npz", e), "dtype", "float32/float64")


def test_a_zip_bomb_is_refused_before_it_is_inflated(small_model_path, tmp_path):
    """A weight entry that declares 1 GiB (zeros: compresses to about 1 MB) is refused from its zip header."""
    e = _entries(small_model_path)
    meta = _meta(e)
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in e.items():
            if k == "encoder.0.weight":
                continue
            with zf.open(k + ".npy", "w") as fh:
                np.lib.format.write_array(fh, v, allow_pickle=False)
        with zf.open("encoder.0.weight.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (2 ** 28,)})
            chunk = bytes(2 ** 24)
            for _ in range(64):
                fh.write(chunk)
    assert path.stat().st_size < 5 * 2 ** 20
    _expect(path, "encoder.0.weight", "declares")
    assert meta["model_id"]


def test_expected_dimensions(small_model_path):
    load_model(small_model_path, expected_obs_dim=3, expected_action_dim=1)
    with pytest.raises(ModelFileError, match="obs_dim=3, expected 4"):
        load_model(small_model_path, expected_obs_dim=4)
    with pytest.raises(ModelFileError, match="action_dim=1, expected 2"):
        load_model(small_model_path, expected_action_dim=2)
    with pytest.raises(ModelFileError, match="CartPole"):
        load_model(small_model_path, expected_env_id="CartPole")


def test_bad_inputs_to_the_model_name_the_argument(small_model):
    with pytest.raises(ValueError, match="obs must have last dimension 3"):
        small_model.act(np.zeros(4), np.zeros(1))
    with pytest.raises(ValueError, match="obs contains NaN"):
        small_model.act(np.array([0.0, np.nan, 0.0]), np.zeros(1))
    with pytest.raises(ValueError, match="prev_action"):
        small_model.act(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="batch shapes"):
        small_model.act(np.zeros((2, 3)), np.zeros((3, 1)))


# --- schema 1 (torch files) and conversion ------------------------------------------------------------------
def _legacy_file(small_model, path):
    """A schema-1 file as salsa_ros 0.1 wrote it: torch.save of a dict, float32 tensors, the same id digest."""
    meta = {k: v for k, v in small_model.metadata.items()}
    state = {k: torch.from_numpy(np.array(v)) for k, v in small_model.arrays.items()}
    torch.save({"format": FORMAT, "schema_version": 1, "metadata": json.dumps(meta), "state_dict": state}, path)
    return path


def test_legacy_torch_file_loads_and_converts_with_its_id(small_model, tmp_path, rng):
    old = _legacy_file(small_model, tmp_path / "old.pt")
    m_old = load_model(old)
    assert m_old.model_id == small_model.model_id
    new = convert_model(old, tmp_path / "new.npz")
    m_new = load_model(new)
    assert m_new.model_id == small_model.model_id and m_new.metadata["provenance"] == small_model.metadata["provenance"]
    obs, prev = rng.normal(size=(5, 3)), rng.uniform(-2, 2, (5, 1))
    np.testing.assert_array_equal(m_new.act(obs, prev), m_old.act(obs, prev))
    # a legacy file altered after writing is refused too
    b = torch.load(old, weights_only=True)
    b["state_dict"]["encoder.0.bias"][0] += 0.5
    torch.save(b, tmp_path / "old_bad.pt")
    _expect(tmp_path / "old_bad.pt", "model id mismatch")


def test_the_monitor_side_loads_a_model_without_torch(tmp_path):
    """Runtime path: a process where `import torch` fails loads the shipped model and evaluates a step."""
    code = ("import sys, importlib.abc\n"
            "class NoTorch(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name.split('.')[0] == 'torch':\n"
            "            raise ImportError('torch is blocked in this test')\n"
            "sys.meta_path.insert(0, NoTorch())\n"
            "import numpy as np, salsa_ros\n"
            "from salsa_ros.runtime.monitor_core import StabilityMonitor\n"
            "m = salsa_ros.load_model('pendulum_h3.npz')\n"
            "mon = StabilityMonitor(m, kreiss_every=0)\n"
            "r = mon.on_observation(np.array([1.0, 0.0, 0.0]), 0.0)\n"
            "assert r.spectral_radius > 0 and np.isfinite(r.manifold_gap), r\n"
            "try:\n"
            "    salsa_ros.load_model(sys.argv[1])\n"
            "except salsa_ros.ModelFileError as e:\n"
            "    print('REFUSED', e)\n"
            "assert 'torch' not in sys.modules\n")
    legacy = tmp_path / "legacy.pt"
    torch.save({"format": FORMAT, "schema_version": 1, "metadata": "{}", "state_dict": {}}, legacy)
    out = subprocess.run([sys.executable, "-c", code, str(legacy)], capture_output=True, text=True, cwd=tmp_path,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "REFUSED" in out.stdout and "salsa-convert-model" in out.stdout, out.stdout


def test_limits_are_documented_numbers():
    assert LIMITS["parameters"] * 8 <= 200 * 2 ** 20  # the largest model a file may declare fits in 200 MB (float64)
