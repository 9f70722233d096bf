# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Training pipeline: autoencoder, SB3 actor export, seeding, a short learning run."""
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from salsa_ros import load_model, save_model  # noqa: E402
from salsa_ros.tools.model import SalsaConfig, SalsaNet, pretrain_autoencoder  # noqa: E402
from salsa_ros.tools.sb3_salsa import PrevActionWrapper, export_salsa_net  # noqa: E402
from salsa_ros.tools.train import (TrainConfig, build_algo, make_raw_env, salsa_config_for,  # noqa: E402
                                   seed_everything, train)

torch.set_num_threads(1)


def _cfg(tmp_path, **kw):
    base = dict(env_id="Pendulum-v1", steps=600, seed=0, actor=[32, 32], critic=[64, 64], encoder=[16, 16],
                decoder=[32, 32], ae_steps=300, ae_batch_size=256, learning_starts=200, batch_size=64,
                eval_freq=0, final_eval_seeds=0, checkpoint_freq=100000, progress_bar=False,
                out=str(tmp_path / "run"))
    base.update(kw)
    return TrainConfig.from_dict(base)


def test_autoencoder_reaches_low_mse_on_uniform_actions():
    torch.manual_seed(0)
    net = SalsaNet(SalsaConfig(obs_dim=3, action_dim=1, action_low=[-2.0], action_high=[2.0]))
    info = pretrain_autoencoder(net, steps=1500, batch_size=512, seed=0)
    assert info["recon_mse"] < 1e-4
    assert info["zero_latent"]["ok"]


def test_wrapper_carries_executed_action():
    env = PrevActionWrapper(make_raw_env("Pendulum-v1"), reset_action=[1.0])
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4,) and obs[-1] == pytest.approx(0.5)  # 1.0 N·m of [-2, 2]
    obs, *_ = env.step(np.array([5.0]))  # clipped to 2.0 before it is executed
    assert obs[-1] == pytest.approx(1.0)
    obs, *_ = env.step(np.array([-1.0]))
    assert obs[-1] == pytest.approx(-0.5)
    obs, _ = env.reset(seed=1)
    assert obs[-1] == pytest.approx(0.5)


@pytest.mark.parametrize("algo", ["td3", "ddpg", "sac"])
def test_sb3_actor_export_matches_load_model(tmp_path, algo):
    cfg = _cfg(tmp_path, algo=algo, reset_action=[0.7], manifold_penalty=1.0, spectral_penalty=0.1)
    env = PrevActionWrapper(make_raw_env(cfg.env_id), reset_action=[0.7])
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    ae = SalsaNet(scfg)
    pretrain_autoencoder(ae, steps=200, batch_size=256)
    model = build_algo(cfg, env, scfg, ae)
    model.learn(400)  # some gradient steps so the weights are not the initial ones
    # The frozen autoencoder really is frozen.
    for a, b in zip(ae.encoder.state_dict().values(), model.actor.salsa.encoder.state_dict().values()):
        assert torch.equal(a, b)
    path = tmp_path / "m.npz"
    save_model(path, export_salsa_net(model), cfg.env_id, provenance={})
    loaded = load_model(path)
    assert loaded.reset_action.tolist() == pytest.approx([0.7])
    obs, _ = env.reset(seed=3)
    for _ in range(50):
        a_sb3, _ = model.predict(obs, deterministic=True)
        s = obs[:3]
        prev_env = env.prev_action
        a_lm = loaded.act(s, prev_env)
        tol = 1e-5 if algo != "sac" else 3e-6 * 2.0 + 1e-5  # SAC mode is u*(1-1e-6)
        np.testing.assert_allclose(a_sb3, a_lm, atol=tol, rtol=0)
        assert np.all(np.abs(a_sb3) <= 2.0)
        obs, *_ = env.step(a_sb3 + 0.3)  # off-policy previous actions too
    # A batch straight through the actor. load_model evaluates in float64, the SB3 actor in
    # float32, so the two agree to float32 rounding (1e-5 here), not bit for bit.
    obs_b = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (64, 4)), dtype=torch.float32)
    with torch.no_grad():
        if algo == "sac":
            u = model.actor(obs_b, deterministic=True)
        else:
            u = model.actor(obs_b)
        ref = export_salsa_net(model).step_unit(obs_b[:, :3], obs_b[:, 3:])[0]  # float32, as in the actor
        from salsa_ros.tools.model import torch_net
        ref64 = torch_net(loaded).step_unit(obs_b[:, :3].double(), obs_b[:, 3:].double())[0]  # load_model: float64
    scale = 1.0 if algo != "sac" else 1 - 1e-6
    torch.testing.assert_close(u, ref * scale, atol=1e-6 if algo != "sac" else 2e-6, rtol=0)
    torch.testing.assert_close(u.double(), ref64 * scale, atol=1e-5, rtol=0)


def test_salsa_net_mode_switch_reaches_every_layer_through_the_sb3_policy(tmp_path):
    # SalsaNet.train sets the flag without nn.Module's recursion; every layer must still get it.
    cfg = _cfg(tmp_path)
    env = PrevActionWrapper(make_raw_env(cfg.env_id))
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    model = build_algo(cfg, env, scfg, SalsaNet(scfg))
    layers = list(model.actor.salsa.modules())
    assert len(layers) > 10  # the net, three Sequentials and their layers
    for mode in (True, False, True):
        model.policy.set_training_mode(mode)
        assert [m.training for m in layers] == [mode] * len(layers)
    model.actor_target.set_training_mode(False)
    assert not any(m.training for m in model.actor_target.salsa.modules())
    with pytest.raises(ValueError, match="boolean"):
        model.actor.salsa.train(1)


def test_td3_soft_update_averages_the_trained_weights_and_keeps_the_autoencoder_equal(tmp_path):
    cfg = _cfg(tmp_path, manifold_penalty=1.0)
    env = PrevActionWrapper(make_raw_env(cfg.env_id))
    scfg = salsa_config_for(cfg, make_raw_env(cfg.env_id))
    ae = SalsaNet(scfg)
    pretrain_autoencoder(ae, steps=50, batch_size=64)
    model = build_algo(cfg, env, scfg, ae)
    model.learn(300)  # 200 random steps, then some updates
    actor, target = model.actor.salsa, model.actor_target.salsa
    before = {k: v.clone() for k, v in target.state_dict().items()}
    model._n_updates = model.policy_delay - 1  # the next gradient step updates the actor and the targets
    model.train(gradient_steps=1, batch_size=cfg.batch_size)
    tau = model.tau
    for name, new in target.state_dict().items():
        if name.startswith(("encoder.", "decoder.")):
            assert torch.equal(new, actor.state_dict()[name]), name  # frozen, identical in both
        elif name.startswith("dynamics_net."):
            want = (1 - tau) * before[name] + tau * actor.state_dict()[name]
            torch.testing.assert_close(new, want, atol=1e-7, rtol=0)
            assert not torch.equal(new, before[name]), name


def _actions_after_short_run(tmp_path, name):
    cfg = _cfg(tmp_path, out=str(tmp_path / name))
    train(cfg, log=lambda *_: None)
    m = load_model(tmp_path / name / "model.npz")
    obs = np.random.default_rng(1).uniform(-1, 1, (32, 3))
    prev = np.random.default_rng(2).uniform(-2, 2, (32, 1))
    return m.act(obs, prev)


def test_seeding_is_deterministic(tmp_path):
    a = _actions_after_short_run(tmp_path, "a")
    b = _actions_after_short_run(tmp_path, "b")
    np.testing.assert_array_equal(a, b)


def test_seed_everything_seeds_env_and_action_space():
    e1, e2 = make_raw_env("Pendulum-v1"), make_raw_env("Pendulum-v1")
    seed_everything(5, e1)
    x1 = (np.random.rand(), torch.rand(1).item(), e1.action_space.sample())
    seed_everything(5, e2)
    x2 = (np.random.rand(), torch.rand(1).item(), e2.action_space.sample())
    assert x1[0] == x2[0] and x1[1] == x2[1] and np.array_equal(x1[2], x2[2])


def _random_returns(seeds):
    env = make_raw_env("Pendulum-v1")
    out = []
    for s in seeds:
        env.reset(seed=s)
        env.action_space.seed(s)
        done, ret = False, 0.0
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret += r
            done = term or trunc
        out.append(ret)
    return np.array(out)


@pytest.mark.slow
def test_short_training_beats_random_policy(tmp_path):
    seeds = list(range(10))
    # Measured: -335 on these seeds against about -1150 for uniform random actions.
    cfg = _cfg(tmp_path, steps=3500, learning_starts=500, ae_steps=1000, batch_size=128, policy_delay=1,
               learning_rate=2e-3, action_noise=0.2, actor=[64, 64], critic=[64, 64], final_eval_seeds=10)
    prov = train(cfg, log=lambda *_: None)
    trained = np.array(prov["evaluation"]["returns"])
    assert prov["evaluation"]["seeds"] == seeds
    rand = _random_returns(seeds)
    # Random Pendulum play scores about -1200; a clear margin is 300 per episode on average.
    assert trained.mean() > rand.mean() + 300, (trained.mean(), rand.mean())


def test_resume_continues_from_checkpoint(tmp_path):
    cfg = _cfg(tmp_path, steps=400, checkpoint_freq=200)
    train(cfg, log=lambda *_: None)
    cfg2 = _cfg(tmp_path, steps=600, checkpoint_freq=200)
    msgs = []
    prov = train(cfg2, resume=True, log=msgs.append)
    assert any("[resume]" in m and "400" in m for m in msgs)
    assert prov["steps"] == 600


def test_resume_from_the_cli_keeps_the_runs_settings_and_reports_changes(tmp_path, capsys):
    from pathlib import Path

    import yaml

    from salsa_ros.tools.train import main
    cfg = _cfg(tmp_path, steps=400, checkpoint_freq=200, gamma=0.97)
    train(cfg, log=lambda *_: None)
    # `--resume --out RUN --steps N` without --config: the run's own config.yaml, gamma 0.97 kept
    main(["--resume", "--out", cfg.out, "--steps", "600", "--no-progress"])
    resumed = yaml.safe_load((Path(cfg.out) / "config_resume.yaml").read_text())
    assert resumed["gamma"] == 0.97 and resumed["steps"] == 600
    assert "settings differ" not in capsys.readouterr().out
    # a changed setting is allowed but named
    main(["--resume", "--out", cfg.out, "--steps", "800", "--set", "gamma=0.9", "--no-progress"])
    assert "settings differ from the run's first segment: gamma 0.97 -> 0.9" in capsys.readouterr().out


def test_read_progress_joins_resumed_segments_without_the_redone_steps(tmp_path):
    """A run interrupted at 165k and resumed from its 160k checkpoint: the first file's rows after
    160k were redone by the resumed run and must not appear twice in the learning curve."""
    from salsa_ros.tools.train import read_progress

    def write(name, steps):
        lines = ["time/total_timesteps,rollout/ep_rew_mean"] + [f"{s},{s / 1000}" for s in steps]
        (tmp_path / name).write_text("\n".join(lines) + "\n")
    write("progress_until_160000.csv", [1600, 80000, 159000, 161000, 165000])
    write("progress_until_200000.csv", [161500, 199000, 201000])
    write("progress.csv", [200500, 230000])
    steps = [int(r["time/total_timesteps"]) for r in read_progress(tmp_path)]
    assert steps == [1600, 80000, 159000, 161500, 199000, 200500, 230000]
    assert read_progress(tmp_path)[3]["rollout/ep_rew_mean"] == "161.5"  # the resumed run's row, not the old one
    with pytest.raises(FileNotFoundError, match="progress.csv"):
        read_progress(tmp_path / "missing")


def test_train_wall_to_sums_the_segments_of_a_resumed_run():
    """SB3's time/time_elapsed restarts at a resume: 30 s to step 300, then 12 s, then 2 s (segments from
    read_progress, not from the elapsed time falling, which a segment shorter than the next one's first
    logged time would hide)."""
    from salsa_ros.tools.train import train_wall_to
    rows = [{"time/total_timesteps": str(s), "time/time_elapsed": str(t), "segment": g}
            for s, t, g in [(100, 10, 0), (300, 30, 0), (350, 5, 1), (400, 12, 1), (450, 2, 2), (500, 9, 2)]]
    assert train_wall_to(rows, 450) == 30 + 12 + 2
    assert train_wall_to(rows, 320) == 30  # a step between two logged episodes: the last logged one
    assert train_wall_to(rows, 1000) == 30 + 12 + 9
    # a first segment of 3 s, then one whose first episode ends 4 s in: still two segments
    short = [{"time/total_timesteps": "100", "time/time_elapsed": "3", "segment": 0},
             {"time/total_timesteps": "200", "time/time_elapsed": "4", "segment": 1}]
    assert train_wall_to(short, 200) == 7


def test_best_weights_survive_a_run_killed_before_its_end(tmp_path, monkeypatch):
    """state.json records the best periodic evaluation when best.npz is written, so a resumed run compares
    with it instead of starting again from -inf (which let a worse evaluation replace best.npz)."""
    import json
    from pathlib import Path

    import salsa_ros.tools.train as tr
    calls, real = [], tr.quick_eval

    def eval_then_die(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the session's stop, between two periodic evaluations
        return real(*a, **k)
    monkeypatch.setattr(tr, "quick_eval", eval_then_die)
    cfg = _cfg(tmp_path, steps=600, eval_freq=200, eval_episodes=1, checkpoint_freq=200)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, log=lambda *_: None)
    state = json.loads((Path(cfg.out) / "state.json").read_text())
    best = load_model(Path(cfg.out) / "best.npz").metadata["provenance"]
    assert state["best_step"] == best["step"] == 200 and state["best_mean"] == best["eval_seeds_1000"]


def test_package_best_writes_the_runs_best_weights_with_full_provenance(tmp_path, capsys):
    """The packaged file holds best.npz's weights, the provenance the shipped-model test requires and an
    evaluation equal to the one salsa-train writes when the same run ends with ship=best."""
    from salsa_ros.tools.train import main, package_best
    cfg = _cfg(tmp_path, steps=600, eval_freq=200, eval_episodes=1, final_eval_seeds=2, ship="best")
    own = train(cfg, log=lambda *_: None)
    prov = package_best(cfg.out, tmp_path / "packaged.npz", command="salsa-train --package-best x", log=lambda *_: None)
    run = tmp_path / "run"
    best, packaged, end = (load_model(p) for p in (run / "best.npz", tmp_path / "packaged.npz", run / "model.npz"))
    for a, b in ((best, packaged), (end, packaged)):
        assert sorted(a.arrays) == sorted(b.arrays)
        for name in a.arrays:
            np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)
    assert prov["evaluation"]["returns"] == pytest.approx(own["evaluation"]["returns"], rel=1e-9)
    assert prov["best_periodic_eval"]["best_step"] == own["best_periodic_eval"]["best_step"]
    assert prov["trained_steps_when_packaged"] <= 600 and prov["steps"] == 600 and prov["seed"] == 0
    assert 0 <= prov["train_wall_s"] <= own["train_wall_s"]  # SB3 logs whole seconds
    from test_shipped_models import REQUIRED  # the keys every shipped model must carry
    assert set(REQUIRED) <= set(packaged.metadata["provenance"])
    assert packaged.metadata["provenance"]["packaged_with"] == "salsa-train --package-best x"
    with pytest.raises(SystemExit) as e:  # one line, exit 2, as for every command-line mistake
        main(["--package-best", str(tmp_path / "x.npz")])
    assert e.value.code == 2 and "salsa-train: error: --package-best needs --out" in capsys.readouterr().err


def test_set_dynamics_uses_prev_action_trains_the_papers_formulation(tmp_path):
    """`--set dynamics_uses_prev_action=true` gives A_t = N(s_t, a_{t-1}) in the trained model file.

    The file's dynamics network takes n + m inputs, A_t changes with a_{t-1} at a fixed state, and the
    loaded kernel acts as the SB3 actor did on the same wrapped observations (the previous action in both).
    """
    from salsa_ros.tools.sb3_salsa import SalsaTD3
    from salsa_ros.tools.train import main
    out = tmp_path / "run"
    sets = ["dynamics_uses_prev_action=true", "actor=[32, 32]", "critic=[64, 64]", "encoder=[16, 16]",
            "decoder=[32, 32]", "ae_batch_size=256", "learning_starts=200", "batch_size=64", "eval_freq=0",
            "final_eval_seeds=0", "checkpoint_freq=100000"]
    main(["--env", "Pendulum-v1", "--steps", "500", "--seed", "0", "--ae-steps", "200", "--out", str(out),
          "--no-progress", *[a for s in sets for a in ("--set", s)]])
    m = load_model(out / "model.npz")
    assert m.config.dynamics_uses_prev_action is True
    assert m.arrays["dynamics_net.0.weight"].shape == (32, 3 + 1)
    s = np.array([0.3, -0.2, 1.0])
    A1, A2 = m.dynamics(s, np.array([-1.5])), m.dynamics(s, np.array([1.5]))
    assert np.abs(A1 - A2).max() > 1e-4  # a_{t-1} reaches A_t
    with pytest.raises(ValueError):
        TrainConfig.from_dict({"dynamics_uses_prev_action": "yes"})
    sb3 = SalsaTD3.load(str(out / "sb3_final.zip"), device="cpu")
    env = PrevActionWrapper(make_raw_env("Pendulum-v1"), reset_action=m.reset_action)
    obs, _ = env.reset(seed=5)
    for _ in range(30):
        a_sb3, _ = sb3.predict(obs, deterministic=True)
        np.testing.assert_allclose(a_sb3, m.act(obs[:3], env.prev_action), atol=1e-5, rtol=0)
        obs, *_ = env.step(a_sb3 - 0.4)  # off-policy previous actions too
