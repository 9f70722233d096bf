# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-eval: the episode loop, evaluation over seeds, parsing, the command line."""
import json
from pathlib import Path

import numpy as np
import pytest
from salsa_ros import load_model, save_model
from salsa_ros.tools.envs import make_env
from salsa_ros.tools.evaluate import (ZOO_HYPERPARAMS, evaluate_model, evaluate_policy, main, parse_env_kwargs,
                                      parse_seeds, run_episode)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    from conftest import _small_net
    net, _ = _small_net(ae_steps=300)
    net.config.reset_action = [0.5]   # off-centre, so the test can see where prev_action starts
    path = tmp_path_factory.mktemp("m") / "pend.npz"
    save_model(path, net, "salsa/Pendulum-v0", provenance={"test": True})
    return path


class Recorder:
    """A policy that records the prev_action it is given and returns a fixed, out-of-box action."""

    def __init__(self, value):
        self.value, self.prevs = value, []

    def __call__(self, obs, prev):
        self.prevs.append(np.array(prev))
        return np.array([self.value])


def test_run_episode_shapes_clipping_and_feedback():
    env = make_env("salsa/Pendulum-v0")
    pol = Recorder(5.0)   # clipped to 2.0
    ep = run_episode(pol, env, seed=3)
    assert ep["length"] == 200 and ep["truncated"] and not ep["terminated"]
    assert ep["observations"].shape == (201, 3) and ep["actions"].shape == (200, 1)
    assert ep["rewards"].shape == (200,) and ep["return"] == pytest.approx(ep["rewards"].sum())
    np.testing.assert_array_equal(ep["actions"], 2.0)
    np.testing.assert_array_equal(pol.prevs[0], [0.0])           # zeros for a plain callable
    np.testing.assert_array_equal(np.array(pol.prevs[1:]), 2.0)  # the executed, clipped action
    np.testing.assert_array_equal(ep["prev_actions"], np.array(pol.prevs).reshape(200, 1))  # what it saw
    first_obs, _ = make_env("salsa/Pendulum-v0").reset(seed=3)
    np.testing.assert_allclose(ep["observations"][0], first_obs)


def test_run_episode_rejects_bad_actions():
    env = make_env("salsa/Pendulum-v0")
    with pytest.raises(ValueError, match="expected 1 finite"):
        run_episode(lambda o, p: np.array([np.nan]), env, seed=0)
    with pytest.raises(ValueError, match="expected 1 finite"):
        run_episode(lambda o, p: np.zeros(2), env, seed=0)
    with pytest.raises(TypeError, match="policy"):
        run_episode(42, env, seed=0)


def test_salsa_model_loop_starts_at_reset_action_and_reencodes_executed(model_path):
    model = load_model(model_path)
    env = make_env("salsa/Pendulum-v0")
    ep = run_episode(model, env, seed=1)
    prev = model.reset_action
    assert prev.tolist() == [0.5]
    for t in range(ep["length"]):   # replay: each action is act(obs_t, executed a_{t-1})
        a = np.clip(model.act(ep["observations"][t], prev), -2, 2)
        np.testing.assert_allclose(ep["actions"][t], a, rtol=1e-6, atol=1e-7)
        prev = ep["actions"][t]


def test_evaluate_model_is_deterministic_and_env_kwargs_matter(model_path):
    r1 = evaluate_model(model_path, None, [0, 1, 2])
    r2 = evaluate_model(load_model(model_path), "salsa/Pendulum-v0", [0, 1, 2])
    assert r1["returns"] == r2["returns"] and r1["env_id"] == "salsa/Pendulum-v0"
    assert set(r1) >= {"mean", "std", "returns", "lengths", "seeds", "env_id", "env_kwargs"}
    assert r1["mean"] == pytest.approx(np.mean(r1["returns"])) and r1["std"] == pytest.approx(np.std(r1["returns"]))
    assert r1["lengths"] == [200, 200, 200] and r1["seeds"] == [0, 1, 2]
    heavy = evaluate_model(model_path, None, [0, 1, 2], env_kwargs={"g": 15.0, "m": 1.1})
    assert heavy["env_kwargs"] == {"g": 15.0, "m": 1.1} and heavy["returns"] != r1["returns"]


def test_evaluate_salsa_net_leaves_it_trainable(model_path):
    model = load_model(model_path)
    from salsa_ros.tools.model import SalsaNet
    net = SalsaNet(model.config)
    from salsa_ros.tools.model import torch_net
    net.load_state_dict(torch_net(model).state_dict())
    net.train()
    r = evaluate_model(net, "salsa/Pendulum-v0", [0, 1])
    assert r["returns"] == evaluate_model(model, None, [0, 1])["returns"]
    assert net.training and all(p.requires_grad for p in net.parameters())


def test_same_seeds_give_same_initial_states_for_any_policy():
    a = evaluate_policy(lambda o, p: np.zeros(1), "salsa/Pendulum-v0", [4, 5], keep_episodes=True)
    b = evaluate_policy(lambda o, p: np.ones(1), "salsa/Pendulum-v0", [4, 5], keep_episodes=True)
    for ea, eb in zip(a["episodes"], b["episodes"]):
        np.testing.assert_array_equal(ea["observations"][0], eb["observations"][0])


@pytest.mark.parametrize("text,expected", [("0-4", [0, 1, 2, 3, 4]), ("3", [3]), ("1,5,7", [1, 5, 7]),
                                           ("0-1,10", [0, 1, 10]), ("-2", [-2])])
def test_parse_seeds(text, expected):
    assert parse_seeds(text) == expected


@pytest.mark.parametrize("bad", ["", "a-b", "5-1", ","])
def test_parse_seeds_rejects(bad):
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds(bad)


def test_parse_env_kwargs():
    assert parse_env_kwargs("g=15,m=1.1") == {"g": 15, "m": 1.1}
    assert parse_env_kwargs("enable_wind=true, wind_power=5.5") == {"enable_wind": True, "wind_power": 5.5}
    assert parse_env_kwargs(None) == {}
    with pytest.raises(ValueError, match="key=value"):
        parse_env_kwargs("g15")


def test_cli_model_writes_json(model_path, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["--model", str(model_path), "--seeds", "0-2", "--env-kwargs", "g=15,m=1.1",
                 "--json", str(out), "--quiet"]) == 0
    assert "mean +- std over 3 episodes" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["seeds"] == [0, 1, 2] and d["env_kwargs"] == {"g": 15, "m": 1.1} and len(d["returns"]) == 3
    assert d["model_id"] == load_model(model_path).model_id and d["command"].startswith("salsa-eval")
    direct = evaluate_model(model_path, None, [0, 1, 2], env_kwargs={"g": 15, "m": 1.1})
    assert d["returns"] == direct["returns"]


def test_sb3_model_and_baseline_command(tmp_path, capsys):
    from stable_baselines3 import TD3
    env = make_env("salsa/Pendulum-v0")
    zip_path = tmp_path / "td3.zip"
    TD3("MlpPolicy", env, learning_starts=50, seed=0, device="cpu",
        policy_kwargs=dict(net_arch=[16, 16])).learn(60).save(str(zip_path))
    out = tmp_path / "r.json"
    assert main(["--sb3", str(zip_path), "--algo", "td3", "--env", "salsa/Pendulum-v0", "--seeds", "0-1",
                 "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    model = TD3.load(str(zip_path), device="cpu")
    direct = evaluate_policy(model, "salsa/Pendulum-v0", [0, 1])
    assert d["returns"] == direct["returns"] and d["algo"] == "td3"
    # the baseline command: zoo hyperparameters, results next to the zip, never in a model file
    base = tmp_path / "bl" / "pend.zip"
    assert main(["baseline", "--env", "Pendulum-v1", "--algo", "td3", "--steps", "200", "--seed", "0",
                 "--out", str(base), "--eval-seeds", "0-1", "--no-progress"]) == 0
    rec = json.loads(base.with_suffix(".json").read_text())
    hp = ZOO_HYPERPARAMS[("td3", "Pendulum-v1")]
    assert rec["train_steps"] == 200 and rec["train_seed"] == 0 and base.is_file()
    assert rec["hyperparams"]["gamma"] == hp["gamma"] == 0.98
    assert rec["hyperparams"]["policy_kwargs"] == {"net_arch": [400, 300]}
    assert rec["evaluation"]["seeds"] == [0, 1] and "baseline" in rec["command"]


def test_zoo_linear_learning_rate_and_net_arch_override(tmp_path):
    """The zoo's 'lin_7.3e-4' is a linear decay to 0 (SB3 passes the remaining progress, 1 -> 0);
    --net-arch replaces the zoo's layers and the record says so."""
    from salsa_ros.tools.evaluate import train_baseline
    hp = dict(ZOO_HYPERPARAMS[("sac", "LunarLanderContinuous-v3")], buffer_size=1000,
              policy_kwargs={"net_arch": [8, 8]})
    model, used, _ = train_baseline("LunarLanderContinuous-v3", "sac", 20, 0, tmp_path / "s.zip", hyperparams=hp,
                                    progress=False)
    assert used["learning_rate"] == "lin_7.3e-4"  # recorded as the zoo writes it
    assert model.lr_schedule(1.0) == pytest.approx(7.3e-4, rel=1e-12)
    assert model.lr_schedule(0.25) == pytest.approx(7.3e-4 / 4, rel=1e-12)
    with pytest.raises(ValueError, match="lin_"):
        train_baseline("Pendulum-v1", "sac", 10, 0, tmp_path / "x.zip", hyperparams={"learning_rate": "exp_1e-3"},
                       progress=False)
    base = tmp_path / "bl" / "pend_sac.zip"
    assert main(["baseline", "--env", "Pendulum-v1", "--algo", "sac", "--steps", "50", "--seed", "0", "--out",
                 str(base), "--eval-seeds", "0", "--net-arch", "16,8", "--no-progress"]) == 0
    rec = json.loads(base.with_suffix(".json").read_text())
    assert rec["hyperparams"]["policy_kwargs"] == {"net_arch": [16, 8]}
    assert "net_arch [16, 8] instead of the zoo's" in rec["hyperparams_source"]
    assert "50 steps instead of the zoo's 20000" in rec["hyperparams_source"]


def test_baseline_checkpoints_and_resume_continue_the_run(tmp_path):
    """A resumed baseline continues the step count, the replay buffer and the zoo's linear schedule."""
    from salsa_ros.tools.evaluate import baseline_checkpoint_dir, train_baseline
    out = tmp_path / "bl" / "sac.zip"
    hp = dict(learning_rate="lin_1e-3", buffer_size=1000, learning_starts=50, batch_size=32,
              policy_kwargs={"net_arch": [8, 8]})
    train_baseline("Pendulum-v1", "sac", 300, 0, out, hyperparams=hp, progress=False, checkpoint_every=100)
    ck = baseline_checkpoint_dir(out)
    assert ck == tmp_path / "bl" / "sac_checkpoints"
    assert sorted(p.name for p in ck.glob("sb3_*_steps.zip")) == [f"sb3_{n}_steps.zip" for n in (100, 200, 300)]
    assert [p.name for p in ck.glob("*.pkl")] == ["sb3_replay_buffer_300_steps.pkl"]  # only the newest buffer
    assert not list(ck.glob("*.tmp"))
    with pytest.raises(FileExistsError, match="--resume"):  # never mixes two runs' checkpoints
        train_baseline("Pendulum-v1", "sac", 300, 0, out, hyperparams=hp, progress=False, checkpoint_every=100)
    model, _, _ = train_baseline("Pendulum-v1", "sac", 500, 0, out, hyperparams=hp, progress=False, resume=True)
    assert model.num_timesteps == 500
    # the buffer was loaded and grew by 200: SB3 calls the callback before it stores the step's own
    # transition, so the checkpoint at step 300 holds 299 (without the buffer the count would be 200)
    assert model.replay_buffer.pos == 499
    # progress runs 1 -> 0 over the whole 500 steps: the last update used lr 1e-3 * (1 - 500/500)
    assert model.lr_schedule(0.5) == pytest.approx(5e-4, rel=1e-12)
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-15)
    # the learning curve: a row per finished episode (Pendulum: 200 steps), the first segment's kept
    import csv
    first = list(csv.DictReader((ck / "progress_until_300.csv").open()))
    second = list(csv.DictReader((ck / "progress.csv").open()))
    assert [int(r["time/total_timesteps"]) for r in first] == [200]
    assert [int(r["time/total_timesteps"]) for r in second] == [500]  # the env restarted at 300
    # the command line records every segment
    base = tmp_path / "cli" / "p.zip"
    args = ["baseline", "--env", "Pendulum-v1", "--algo", "sac", "--seed", "0", "--out", str(base), "--eval-seeds",
            "0", "--net-arch", "8,8", "--no-progress", "--checkpoint-every", "60"]
    assert main(args + ["--steps", "60"]) == 0
    assert main(args + ["--steps", "120", "--resume"]) == 0
    rec = json.loads(base.with_suffix(".json").read_text())
    assert rec["train_steps"] == 120 and "--resume" not in rec["command"]
    assert len(rec["resumed_with"]) == 1 and "--resume" in rec["resumed_with"][0]


def test_walker_baseline_uses_the_salsa_walker_recipe_values():
    """The plain BipedalWalker baseline and config/train/bipedalwalker.yaml share RL Zoo's TD3 entry.

    The reward table compares the two; a drift in either (gamma, buffer, noise, lr, update
    schedule) would make that comparison one of hyperparameters.
    """
    import yaml
    cfg = yaml.safe_load((ROOT / "config" / "train" / "bipedalwalker.yaml").read_text())
    hp = ZOO_HYPERPARAMS[("td3", "BipedalWalker-v3")]
    assert cfg["env_id"] == "BipedalWalker-v3" and cfg["steps"] == hp["n_timesteps"] == 1_000_000
    for key in ("gamma", "buffer_size", "learning_starts", "learning_rate", "train_freq", "gradient_steps"):
        assert cfg[key] == hp[key], key
    assert cfg["action_noise"] == hp["noise_std"] == 0.1 and hp["noise_type"] == "normal"
    assert hp["policy_kwargs"]["net_arch"] == cfg["actor"] == cfg["critic"] == [400, 300]


def test_baseline_for_an_env_outside_the_zoo_table_uses_sb3_defaults_and_the_command_line(tmp_path, capsys):
    """MountainCarContinuous has no zoo entry: SB3's TD3 defaults with the --hyperparams given on top, recorded
    as such; without --steps, or with a keyword TD3 does not take, one line and exit 2."""
    from stable_baselines3 import TD3
    base = tmp_path / "mc.zip"
    assert main(["baseline", "--env", "MountainCarContinuous-v0", "--steps", "120", "--net-arch", "8,8",
                 "--hyperparams", "{learning_starts: 40, gamma: 0.9, noise_type: normal, noise_std: 0.2}",
                 "--checkpoint-every", "0", "--out", str(base), "--eval-seeds", "0", "--no-progress"]) == 0
    rec = json.loads(base.with_suffix(".json").read_text())
    assert rec["hyperparams"] == {"learning_starts": 40, "gamma": 0.9, "noise_type": "normal", "noise_std": 0.2,
                                  "policy_kwargs": {"net_arch": [8, 8]}}
    assert rec["hyperparams_source"].startswith("Stable-Baselines3 TD3 defaults (no zoo entry)")
    assert "--hyperparams ['gamma', 'learning_starts', 'noise_std', 'noise_type']" in rec["hyperparams_source"]
    model = TD3.load(str(base), device="cpu")
    assert model.gamma == 0.9 and model.learning_starts == 40 and model.batch_size == 256  # 256: SB3's default
    capsys.readouterr()
    for extra, words in ((["--hyperparams", "{no_such_arg: 1}"], "no_such_arg"), ([], "--steps is required")):
        args = ["baseline", "--env", "MountainCarContinuous-v0", "--out", str(tmp_path / "y.zip"), "--no-progress"]
        with pytest.raises(SystemExit) as e:
            main(args + extra + (["--steps", "10"] if extra else []))
        err = capsys.readouterr().err
        last = err.strip().splitlines()[-1]
        assert e.value.code == 2 and last.startswith("salsa-eval baseline: error:") and words in last, err
        assert err.count("error:") == 1 and "Traceback" not in err


def test_save_episodes_writes_each_step_as_logged_arrays(model_path, tmp_path):
    """salsa-eval --save-episodes: s_t, the executed a_t and the a_{t-1} the policy saw, per step, as run_episode
    has them, with the env's dt; what salsa-calibrate and salsa-distill read."""
    out = tmp_path / "eps.npz"
    assert main(["--model", str(model_path), "--env", "salsa/Pendulum-v0", "--seeds", "3,4",
                 "--save-episodes", str(out), "--quiet"]) == 0
    z = np.load(out, allow_pickle=False)
    model = load_model(model_path)
    env = make_env("salsa/Pendulum-v0")
    eps = [run_episode(model, env, s) for s in (3, 4)]
    np.testing.assert_array_equal(z["obs"], np.concatenate([e["observations"][:-1] for e in eps]))
    np.testing.assert_array_equal(z["action"], np.concatenate([e["actions"] for e in eps]))
    np.testing.assert_array_equal(z["prev_action"][200], model.reset_action)  # episode 1 starts afresh
    np.testing.assert_array_equal(z["prev_action"][1:200], z["action"][:199])
    assert z["episode"].tolist() == [0] * 200 + [1] * 200 and z["seed"][[0, 399]].tolist() == [3, 4]
    assert float(z["dt"]) == 0.05 and str(z["model_id"]) == model.model_id
