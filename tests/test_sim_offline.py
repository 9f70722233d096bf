# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""tools.sim_offline: the lockstep sim + controller loop as a recording (the nodes are held to it in
test_ros_sim_controller.py); what salsa-fit-plant and salsa-calibrate read."""
import numpy as np

from salsa_ros.tools import sim_offline

MODEL = "salsa_ros/models/pendulum_h3.npz"


def test_the_recording_has_every_step_of_every_episode_with_the_sims_noise(tmp_path):
    out = tmp_path / "rec.npz"
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--episodes", "3", "--seed", "40",
                             "--obs-noise", "0.01", "--out", str(out)]) == 0
    z = np.load(out)
    assert z["obs"].shape == (600, 3) and z["action"].shape == (600, 1)  # 200-step episodes
    assert np.bincount(z["episode"]).tolist() == [200, 200, 200] and float(z["dt"]) == 0.05
    assert np.abs(z["action"]).max() <= 2.0  # executed: clipped to the torque box
    # the noise: cos^2 + sin^2 of the published observation is off 1 by about 2 x 0.01 x N(0, 1)
    off = z["obs"][:, 0] ** 2 + z["obs"][:, 1] ** 2 - 1
    assert 0.01 < off.std() < 0.04
    clean = tmp_path / "clean.npz"
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--episodes", "1", "--seed", "40",
                             "--out", str(clean)]) == 0
    c = np.load(clean)["obs"]
    assert np.abs(c[:, 0] ** 2 + c[:, 1] ** 2 - 1).max() < 1e-6
    assert np.allclose(c[0], z["obs"][0], atol=0.05) and not np.array_equal(c[0], z["obs"][0])  # same reset
    held = tmp_path / "held.npz"  # the sim's fault_obs_hold: fresh at 100, 105, ..., held between
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--episodes", "1", "--seed", "40",
                             "--obs-noise", "0.01", "--obs-hold", "4/5@100", "--out", str(held)]) == 0
    hz = np.load(held)["obs"]
    np.testing.assert_array_equal(hz[:101], z["obs"][:101])  # the same run up to the first reading held
    assert all(hz[t].tobytes() == hz[100].tobytes() for t in range(101, 105))
    assert not np.array_equal(hz[105], hz[104]) and hz[109].tobytes() == hz[105].tobytes()


def test_bad_input_is_one_line(tmp_path, capsys):
    out = str(tmp_path / "x.npz")
    assert sim_offline.main([MODEL, "--env-id", "nosuch/Env-v0", "--out", out]) == 2
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--env-kwargs", "[1", "--out", out]) == 2
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--episodes", "0", "--out", out]) == 2
    assert sim_offline.main([MODEL, "--env-id", "salsa/Pendulum-v0", "--obs-hold", "5/5@0", "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(e.startswith("sim_offline: error: ") for e in err), err
