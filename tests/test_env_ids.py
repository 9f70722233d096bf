# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One resolver for environment ids (registered ids and gymnasium's module:Id), and the tools' one-line errors."""
import subprocess
import sys
import textwrap

import pytest
import yaml

from salsa_ros.tools.envs import EnvIdError, make_env, resolve_env_id

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]

MODULE = textwrap.dedent('''
    import gymnasium as gym
    import numpy as np
    from gymnasium import spaces

    class Drift(gym.Env):
        """x' = x + 0.1 a; reward -|x|; 20 steps."""
        def __init__(self, gain=0.1):
            self.observation_space = spaces.Box(-10, 10, (1,), np.float32)
            self.action_space = spaces.Box(-1, 1, (1,), np.float32)
            self.gain = gain
        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.x = float(self.np_random.uniform(-1, 1))
            return np.array([self.x], np.float32), {}
        def step(self, a):
            self.x += self.gain * float(np.clip(a[0], -1, 1))
            return np.array([self.x], np.float32), -abs(self.x), False, False, {}

    if "Drift-v0" not in gym.registry:
        gym.register(id="Drift-v0", entry_point=Drift, max_episode_steps=20)
''')


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A user's own environment module, importable as from the working directory."""
    name = f"my_envs_{tmp_path.name.replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(MODULE)
    (tmp_path / "broken_envs.py").write_text("import no_such_dependency_xyz\n")
    (tmp_path / "raising_envs.py").write_text("raise RuntimeError('bad config\\nsecond line')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def test_module_form_imports_the_module_and_makes_its_env(user_module):
    env_id = f"{user_module}:Drift-v0"
    assert resolve_env_id(env_id) == "Drift-v0"
    env = make_env(env_id, gain=0.5)
    obs, _ = env.reset(seed=3)
    obs2, r, *_ = env.step([1.0])
    assert obs2[0] == pytest.approx(obs[0] + 0.5) and r == pytest.approx(-abs(obs[0] + 0.5))
    assert env.spec.max_episode_steps == 20


@pytest.mark.parametrize("env_id, words", [
    ("no_such_module_xyz:Foo-v0", ["cannot import module 'no_such_module_xyz'", "PYTHONPATH"]),
    ("broken_envs:Foo-v0", ["importing module 'broken_envs' failed", "'no_such_dependency_xyz'"]),
    ("raising_envs:Foo-v0", ["RuntimeError: bad config"]),
    ("json:Foo-v0", ["module 'json' was imported but does not register 'Foo-v0'", "gymnasium.register"]),
    ("nospace/Foo-v0", ["namespace 'nospace' is not registered", "'salsa'"]),
    ("Pendulum-v9", ["is not registered", "'Pendulum-v1'", "module:Id"]),
    ("salsa/Pendulm-v0", ["is not registered", "'salsa/Pendulum-v0'"]),
    (":Foo-v0", ["the form is module:Id"]),
    ("", ["non-empty"]),
])
def test_unknown_ids_namespaces_and_modules_are_one_line(user_module, env_id, words):
    with pytest.raises(EnvIdError) as e:
        make_env(env_id)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_module_that_registers_other_ids_names_them(user_module):
    with pytest.raises(EnvIdError, match=r"does not register 'Drif-v0'.*'Drift-v0'"):
        resolve_env_id(f"{user_module}:Drif-v0")


def run_tool(args, cwd):
    env = dict(__import__("os").environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=240)


@pytest.mark.parametrize("tool", [
    ["salsa_ros.tools.train", "--out", "runs/x"],
    ["salsa_ros.tools.evaluate", "--model", str(REPO / "salsa_ros/models/pendulum_h3.npz")],
    ["salsa_ros.tools.evaluate", "baseline", "--steps", "10", "--out", "x.zip"],
    ["salsa_ros.tools.distill", "--onnx", "p.onnx", "--out", "x.npz"],
])
def test_every_tool_ends_an_unknown_env_in_one_line_with_exit_2(tmp_path, tool):
    r = run_tool([*tool, "--env", "nowhere_xyz:Foo-v0"], tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].endswith("cannot import module 'nowhere_xyz' (is it in the working directory or on "
                             "PYTHONPATH?)") and ": error: environment 'nowhere_xyz:Foo-v0'" in lines[0]


def test_salsa_train_env_without_config_uses_the_generic_recipe_from_the_working_directory(tmp_path):
    """`salsa-train --env module:Id` with the module in the working directory: the generic recipe's
    manifold condition, the module:Id form kept in the model file, a model that runs on the env."""
    (tmp_path / "drift_envs.py").write_text(MODULE)
    r = run_tool(["salsa_ros.tools.train", "--env", "drift_envs:Drift-v0", "--steps", "300", "--ae-steps", "50",
                  "--set", "learning_starts=100", "--set", "eval_freq=0", "--set", "final_eval_seeds=3",
                  "--set", "actor=[16, 16]", "--set", "critic=[16, 16]", "--out", "runs/d", "--no-progress"],
                 tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    cfg = yaml.safe_load((tmp_path / "runs/d/config.yaml").read_text())
    assert cfg["env_id"] == "drift_envs:Drift-v0"
    assert cfg["manifold_penalty"] == 10.0 and cfg["spectral_penalty"] == 0.0 and cfg["algo"] == "td3"
    from salsa_ros import load_model
    model = load_model(tmp_path / "runs/d/model.npz")
    assert model.metadata["env_id"] == "drift_envs:Drift-v0" and (model.obs_dim, model.action_dim) == (1, 1)
    ev = model.metadata["provenance"]["evaluation"]
    assert ev["seeds"] == [0, 1, 2] and all(-20.0 * 3 <= x <= 0 for x in ev["returns"])


def test_a_config_keeps_its_values_and_env_overrides_only_the_id():
    from salsa_ros.tools.train import GENERIC_RECIPE, load_config
    cfg = load_config(str(REPO / "config/train/pendulum.yaml"), {"env_id": "Pendulum-v1"})
    assert cfg.env_id == "Pendulum-v1" and cfg.spectral_penalty == 0.5 and cfg.steps == 40000
    generic = load_config(None, {"env_id": "Pendulum-v1"})
    assert generic.manifold_penalty == GENERIC_RECIPE["manifold_penalty"] == 10.0
    assert load_config(None, {"manifold_penalty": 2.0}).manifold_penalty == 2.0  # the command line wins


def test_training_configs_cite_sources_that_exist():
    """No config names a script that is gone (bench/rho_phase_study.py was removed in 524d3da)."""
    import re
    for f in sorted((REPO / "config/train").glob("*.yaml")):
        for path in re.findall(r"\b(?:bench|docs|salsa_ros|config)/[\w/.-]+\.(?:py|md|yaml)", f.read_text()):
            cited = REPO / path
            assert cited.exists(), f"{f.name} cites {path}, which does not exist"


@pytest.mark.parametrize("env_id, dt", [("Pendulum-v1", 0.05), ("salsa/ContinuousCartPole-v0", 0.02),
                                        ("LunarLanderContinuous-v3", 0.02), ("MountainCarContinuous-v0", None)])
def test_env_dt_is_the_step_the_env_states_and_none_otherwise(env_id, dt):
    """What the sim records as dt: dt, tau, Box2D's 1/FPS; MountainCar states none (its render_fps is 30)."""
    from salsa_ros.tools.envs import env_dt
    got = env_dt(make_env(env_id))
    assert got == (None if dt is None else pytest.approx(dt))
