# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Foreign policies from files (TorchScript, state_dict, pickled module, ONNX, SB3) and salsa-distill from each."""
import json
import zipfile

import numpy as np
import pytest
import torch

from salsa_ros import load_model
from salsa_ros.tools.distill import load_npz, main as distill_main
from salsa_ros.tools.policies import (PolicyController, PolicyFileError, load_policy, policy_controller,
                                      sb3_algo_of)

K = np.array([[-1.0, -0.5, -0.8]])
"""Pendulum policy a = K s (clipped to [-2, 2] by the box)."""


class Linear(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(3, 1, bias=False)
        with torch.no_grad():
            self.lin.weight.copy_(torch.as_tensor(K, dtype=torch.float32))

    def forward(self, x):
        return self.lin(x)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("policies")
    m = Linear().eval()
    torch.jit.script(m).save(str(d / "lin.pt"))
    torch.save(m.state_dict(), d / "lin_state.pth")
    torch.save(m, d / "lin_module.pth")
    torch.onnx.export(m, (torch.zeros(1, 3),), str(d / "lin.onnx"), input_names=["obs"], output_names=["action"],
                      dynamic_axes={"obs": {0: "batch"}}, dynamo=False)
    return d


OBS = np.random.default_rng(0).normal(size=(6, 3)) * 2


@pytest.mark.parametrize("name, kw", [("lin.pt", {}), ("lin.onnx", {}),
                                      ("lin_state.pth", {"torch_class": "test_policies:Linear"}),
                                      ("lin_module.pth", {"kind": "torch", "trust_pickle": True})])
def test_every_kind_computes_the_policy_and_clips_to_the_box(files, name, kw):
    pol = load_policy(files / name, action_low=[-2.0], action_high=[2.0], **kw)
    want = np.clip(OBS @ K.T, -2, 2)
    np.testing.assert_allclose(pol(OBS), want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pol(OBS[0]), want[0], rtol=1e-5, atol=1e-6)  # one observation: the caller's shape
    assert pol(OBS[0]).shape == (1,) and len(pol.policy_id) == 12


def test_a_pickled_module_is_refused_without_trust_and_a_wrong_file_is_one_line(files, tmp_path):
    with pytest.raises(PolicyFileError, match="executes code from the file; prefer TorchScript"):
        load_policy(files / "lin_module.pth", kind="torch")
    with pytest.raises(PolicyFileError, match="not a TorchScript archive"):
        load_policy(files / "lin_module.pth")
    (tmp_path / "x.onnx").write_bytes(b"not a graph")
    with pytest.raises(PolicyFileError, match="not an ONNX model") as e:
        load_policy(tmp_path / "x.onnx")
    assert "\n" not in str(e.value)
    with pytest.raises(PolicyFileError, match="takes 3 observation values, got 4"):
        load_policy(files / "lin.onnx")(np.zeros(4))
    with pytest.raises(PolicyFileError, match="cannot tell the kind"):
        load_policy(_copy(files / "lin.pt", tmp_path / "lin.weights"))


def _copy(src, dst):
    dst.write_bytes(src.read_bytes())
    return dst


def test_sb3_algorithm_is_read_from_the_zip_without_unpickling(tmp_path):
    for algo, module in (("td3", "stable_baselines3.td3.policies"), ("sac", "stable_baselines3.sac.policies")):
        with zipfile.ZipFile(tmp_path / f"{algo}.zip", "w") as z:
            z.writestr("data", json.dumps({"policy_class": {":type:": "<class 'abc.ABCMeta'>",
                                                            ":serialized:": "gARzb21lIGNvZGU=",
                                                            "__module__": module}}))
        assert sb3_algo_of(tmp_path / f"{algo}.zip") == algo
    with zipfile.ZipFile(tmp_path / "salsa.zip", "w") as z:
        z.writestr("data", json.dumps({"policy_class": {"__module__": "salsa_ros.tools.sb3_salsa"}}))
    with pytest.raises(PolicyFileError, match="SALSA SB3 checkpoint"):
        sb3_algo_of(tmp_path / "salsa.zip")


def test_policy_controller_steps_like_a_model_bounded_by_the_watched_model(files, tmp_path):
    from ros_utils import make_small_model
    make_small_model(tmp_path / "m.npz")  # Pendulum dims, box [-2, 2]
    ctl = policy_controller(str(files / "lin.onnx"), str(tmp_path / "m.npz"))
    model = load_model(tmp_path / "m.npz")
    assert ctl.obs_dim == 3 and ctl.action_dim == 1 and ctl.model_id.startswith("onnx:")
    np.testing.assert_array_equal(ctl.reset_action, (model.action_low + model.action_high) / 2)
    s = np.array([3.0, 0.0, 0.0])
    np.testing.assert_allclose(ctl.fast.step(s, ctl.reset_action).action, [-2.0])  # K s = -3, clipped
    with pytest.raises(PolicyFileError, match="does not say how many observation values"):
        PolicyController(load_policy(files / "lin.pt"))
    assert PolicyController(load_policy(files / "lin.pt"), obs_dim=3).action_dim == 1


def test_distill_from_torchscript_and_onnx_fits_the_policy(files, tmp_path, capsys):
    """A linear policy distilled from either file: the same collected data, a student that follows it."""
    outs = {}
    for flag, name in (("--torchscript", "lin.pt"), ("--onnx", "lin.onnx")):
        out = tmp_path / f"{name}.npz"
        assert distill_main([flag, str(files / name), "--env", "Pendulum-v1", "--episodes", "6", "--steps", "400",
                             "--ae-steps", "300", "--eval-seeds", "0-1", "--save-data", str(out) + ".data.npz",
                             "--out", str(out), "--no-progress"]) == 0
        outs[name] = out
        prov = load_model(out).metadata["provenance"]
        assert prov["source"]["kind"] == flag[2:] and prov["source"]["sha256"]
        assert len(prov["returns"]["source"]["returns"]) == 2
    a, b = (load_npz(str(outs[n]) + ".data.npz") for n in ("lin.pt", "lin.onnx"))
    np.testing.assert_allclose(a.actions, np.clip(a.obs @ K.T, -2, 2), atol=1e-5)
    np.testing.assert_allclose(a.obs, b.obs, atol=1e-4)


def test_distill_from_logged_arrays_without_an_env(tmp_path, capsys):
    """Custom key names, no --env: the action box from the flags or from the data, no evaluation."""
    rng = np.random.default_rng(1)
    states = rng.normal(size=(400, 2))
    cmds = np.clip(states @ np.array([[0.5], [-0.3]]), -0.7, 0.9)
    np.savez(tmp_path / "robot.npz", states=states, commands=cmds, run=np.repeat(np.arange(8), 50))
    out = tmp_path / "m.npz"
    args = ["--npz", str(tmp_path / "robot.npz"), "--obs-key", "states", "--action-key", "commands",
            "--episode-key", "run", "--steps", "50", "--ae-steps", "50", "--out", str(out), "--no-progress"]
    assert distill_main(args) == 0
    m = load_model(out)
    np.testing.assert_allclose([m.action_low[0], m.action_high[0]], [cmds.min(), cmds.max()])
    assert m.metadata["env_id"] == "" and "returns" not in m.metadata["provenance"]
    assert m.metadata["provenance"]["source"]["keys"] == {"obs": "states", "action": "commands", "episode": "run"}
    assert "closed-loop evaluation skipped" in capsys.readouterr().err
    assert distill_main(args + ["--action-low", "-1", "--action-high", "1.5"]) == 0
    m = load_model(out)
    np.testing.assert_allclose([m.action_low[0], m.action_high[0]], [-1.0, 1.5])
    with pytest.raises(SystemExit) as e:
        distill_main(args[:2] + ["--out", str(out)])  # the default names are not in this file
    assert e.value.code == 2
    assert "no action array: expected one of ['action', 'actions'] or --action-key NAME" in capsys.readouterr().err


def test_observations_actions_keys_are_found_by_default(tmp_path):
    np.savez(tmp_path / "a.npz", observations=np.zeros((4, 3)), actions=np.ones((4, 1)))
    d = load_npz(tmp_path / "a.npz")
    assert d.obs.shape == (4, 3) and d.actions.shape == (4, 1) and d.episode_starts.tolist() == [1, 0, 0, 0]
