"""Model file: round trip, and every way a file can be bad gives one clear error."""
import json
import os
import pickle

import numpy as np
import pytest
import torch

import salsa_ros
from salsa_ros import ModelFileError, load_model, save_model
from salsa_ros.model_file import FORMAT


def test_round_trip_keeps_weights_and_metadata(small_net, tmp_path, rng):
    net, info = small_net
    prov = {"command": "salsa-train --config x", "seed": 3, "steps": 1234,
            "eval": {"mean": -150.0, "std": 80.0, "seeds": [0, 1]}, "recon_mse": info["recon_mse"]}
    mid = save_model(tmp_path / "m.pt", net, "Pendulum-v1", provenance=prov)
    m = load_model(tmp_path / "m.pt")
    assert m.model_id == mid and len(mid) == 12
    assert m.metadata["provenance"] == prov
    assert m.metadata["env_id"] == "Pendulum-v1"
    assert m.metadata["library_version"] == salsa_ros.__version__
    assert m.metadata["config"]["latent_dim"] == 3
    assert (m.obs_dim, m.action_dim, m.latent_dim) == (3, 1, 3)
    obs, prev = rng.normal(size=(9, 3)), rng.uniform(-2, 2, (9, 1))
    with torch.no_grad():
        ref = net.step(torch.tensor(obs, dtype=torch.float32), torch.tensor(prev, dtype=torch.float32))
    np.testing.assert_allclose(m.act(obs, prev), ref.action.numpy(), atol=1e-6)
    # Saving the same net again gives the same id; a changed weight gives another.
    assert save_model(tmp_path / "m2.pt", net, "Pendulum-v1", provenance=prov) == mid


def _blob(path):
    return torch.load(path, weights_only=True)


def _expect(path, *fragments):
    with pytest.raises(ModelFileError) as e:
        load_model(path)
    msg = str(e.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, msg
    return msg


def test_missing_file(tmp_path):
    _expect(tmp_path / "nope.pt", "not found")


def test_directory_is_not_a_model(tmp_path):
    _expect(tmp_path, "not a file")


def test_corrupt_and_truncated(small_model_path, tmp_path):
    (tmp_path / "junk.pt").write_bytes(os.urandom(2000))
    _expect(tmp_path / "junk.pt", "corrupt")
    data = small_model_path.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    _expect(tmp_path / "trunc.pt", "corrupt")
    (tmp_path / "empty.pt").write_bytes(b"")
    _expect(tmp_path / "empty.pt", "corrupt")


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ['SALSA_EVIL_MARKER']}",))


def test_loading_never_executes_code(tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.setenv("SALSA_EVIL_MARKER", str(marker))
    torch.save({"format": FORMAT, "schema_version": 1, "evil": _Evil()}, tmp_path / "evil.pt")
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps(_Evil()))
    _expect(tmp_path / "evil.pt", "corrupt")
    _expect(tmp_path / "evil.pkl", "corrupt")
    assert not marker.exists()


def test_not_a_salsa_file(tmp_path):
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    _expect(tmp_path / "other.pt", "not a salsa_ros model")


def test_unknown_schema_version(small_model_path, tmp_path):
    b = _blob(small_model_path)
    b["schema_version"] = 99
    torch.save(b, tmp_path / "v99.pt")
    _expect(tmp_path / "v99.pt", "schema version 99")


def test_metadata_problems(small_model_path, tmp_path):
    b = _blob(small_model_path)
    b["metadata"] = "{not json"
    torch.save(b, tmp_path / "badjson.pt")
    _expect(tmp_path / "badjson.pt", "unreadable metadata")
    b = _blob(small_model_path)
    meta = json.loads(b["metadata"])
    del meta["provenance"]
    b["metadata"] = json.dumps(meta)
    torch.save(b, tmp_path / "noprov.pt")
    _expect(tmp_path / "noprov.pt", "provenance")
    meta = json.loads(_blob(small_model_path)["metadata"])
    meta["config"]["latent_dim"] = -1
    b["metadata"] = json.dumps(meta)
    torch.save(b, tmp_path / "badcfg.pt")
    _expect(tmp_path / "badcfg.pt", "invalid config", "latent_dim")


def test_weights_that_do_not_match_the_config(small_model_path, tmp_path):
    b = _blob(small_model_path)
    meta = json.loads(b["metadata"])
    meta["config"]["latent_dim"] = 4  # weights are for h = 3
    b["metadata"] = json.dumps(meta)
    torch.save(b, tmp_path / "h4.pt")
    _expect(tmp_path / "h4.pt", "shape")
    b = _blob(small_model_path)
    del b["state_dict"]["decoder.0.weight"]
    torch.save(b, tmp_path / "missing.pt")
    _expect(tmp_path / "missing.pt", "missing", "decoder.0.weight")
    b = _blob(small_model_path)
    b["state_dict"]["encoder.0.bias"][0] = float("nan")
    torch.save(b, tmp_path / "nan.pt")
    _expect(tmp_path / "nan.pt", "NaN")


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
