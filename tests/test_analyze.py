# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa-analyze: the numbers behind every figure are the library's own quantities; clear errors."""
import json
import math

import numpy as np
import pytest

from salsa_ros.tools.analyze import (FIGURES, AnalyzeError, analyze_run, compute_action_diff, compute_contours,
                                     compute_kreiss_floquet, compute_phase_plane, load_run, main, rollout)
from salsa_ros.runtime.stability import detect_period, floquet, kreiss_constant, local_stability, sweep

T = 60


@pytest.fixture(scope="module")
def run_arrays(small_model):
    """A closed-loop run of the test model in Pendulum-v1 (a_{-1} = reset action, executed action fed back)."""
    return rollout(small_model, "Pendulum-v1", seed=0, max_steps=T)


@pytest.fixture(scope="module")
def periodic_arrays(small_model):
    """A synthetic run whose state is periodic (period 12 steps), so periods are detected."""
    t = np.arange(80)
    th = 2 * np.pi * t / 12
    obs = np.stack([np.cos(th), np.sin(th), 2.0 * np.cos(th + 0.3)], axis=1)
    act = small_model.act(obs)  # any action sequence will do; prev_action is derived from it
    return {"obs": obs, "action": act, "dt": np.float64(0.05)}


@pytest.fixture(scope="module")
def analyzed(tmp_path_factory, small_model_path, run_arrays):
    out = tmp_path_factory.mktemp("analyze")
    np.savez(out / "run.npz", **run_arrays)
    files = analyze_run(small_model_path, out / "run.npz", out, gif=True, gif_frames=6, grid=21)
    return out, files


def test_writes_every_figure_and_its_numbers(analyzed):
    out, files = analyzed
    names = {f.split("/")[-1] for f in files}
    for fig in FIGURES:
        assert f"{fig}.png" in names and f"{fig}.npz" in names
        assert (out / f"{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "phase_plane.gif" in names and (out / "phase_plane.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == T and s["env_id"] == "Pendulum-v1" and s["dt"] == pytest.approx(0.05)
    assert set(s["regime_counts"]) == {"stable", "oscillatory", "unstable"}


def test_timeseries_rho_is_local_stability_of_the_models_dynamics(analyzed, small_model, run_arrays):
    out, _ = analyzed
    ts = np.load(out / "timeseries.npz")
    ls = local_stability(small_model.dynamics(run_arrays["obs"]))
    s = json.loads((out / "summary.json").read_text())  # the summary's statistics are of these radii
    assert s["rho_median"] == pytest.approx(np.median(ls.spectral_radius), abs=1e-12)
    assert s["rho_q95"] == pytest.approx(np.quantile(ls.spectral_radius, 0.95), abs=1e-12)
    assert s["rho_a_median"] == pytest.approx(np.median(ls.spectral_radius_A), abs=1e-12)
    assert s["fraction_rho_a_gt_rho"] == np.mean(ls.spectral_radius_A > ls.spectral_radius)
    np.testing.assert_allclose(ts["rho"], ls.spectral_radius, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts["rho_A"], ls.spectral_radius_A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts["max_imag"], ls.max_imag, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ts["obs"], run_arrays["obs"])
    np.testing.assert_array_equal(ts["action"], run_arrays["action"])
    # a_{-1} is the reset action, then the executed action of the previous step
    np.testing.assert_array_equal(ts["prev_action"][0], small_model.reset_action)
    np.testing.assert_array_equal(ts["prev_action"][1:], run_arrays["action"][:-1])


def test_contour_grid_equals_sweep_at_sampled_points(analyzed, small_model, run_arrays, rng):
    out, _ = analyzed
    c = np.load(out / "contours.npz")
    ts = np.load(out / "timeseries.npz")
    obs = run_arrays["obs"]
    for d in c["dims"]:
        lo, hi = c[f"range_d{d}"]
        for k in rng.choice(len(c["steps"]), size=4, replace=False):
            t = int(c["steps"][k])
            s = sweep(small_model, obs[t], int(d), (lo, hi), len(c[f"grid_d{d}"]))
            np.testing.assert_allclose(c[f"grid_d{d}"], s.grid[0], atol=0)
            np.testing.assert_allclose(c[f"rho_d{d}"][k], s.spectral_radius, atol=1e-12)
            np.testing.assert_allclose(c[f"rho_A_d{d}"][k], s.spectral_radius_A, atol=1e-12)
            np.testing.assert_allclose(c[f"max_imag_d{d}"][k], s.max_imag, atol=1e-12)
            # the trajectory's own coordinate, and rho there is the time series' rho at that step
            assert c[f"traj_d{d}"][k] == obs[t, d]
            at = sweep(small_model, obs[t], int(d), (obs[t, d], obs[t, d]), 1)
            assert at.spectral_radius[0] == pytest.approx(ts["rho"][t], abs=1e-12)
        # the data range widened by 15 % by default
        span = np.ptp(obs[:, d])
        assert lo == pytest.approx(obs[:, d].min() - 0.15 * span)


def test_phase_plane_maps_equal_2d_sweep(analyzed, small_model, run_arrays):
    out, _ = analyzed
    pp = np.load(out / "phase_plane.npz")
    assert pp["dims"].tolist() == [0, 1] and pp["frames"][0] == 0 and pp["frames"][-1] == T - 1
    for k, t in enumerate(pp["frames"][:3]):
        s = sweep(small_model, run_arrays["obs"][t], (0, 1), [pp["range_x"], pp["range_y"]], len(pp["x"]))
        np.testing.assert_allclose(pp["rho"][k], s.spectral_radius, atol=1e-12)
        np.testing.assert_allclose(pp["max_imag"][k], s.max_imag, atol=1e-12)
    np.testing.assert_array_equal(pp["traj"], run_arrays["obs"][:, :2])


def test_kreiss_where_stable_and_floquet_per_period(small_model, periodic_arrays):
    run = load_run(periodic_arrays, small_model)
    kf = compute_kreiss_floquet(small_model, run)
    A = small_model.dynamics(run.obs)
    rho = local_stability(A).spectral_radius
    np.testing.assert_array_equal(kf["rho"], rho)
    stable = rho <= 1
    assert np.all(np.isnan(kf["kreiss"][~stable]))
    if stable.any():
        np.testing.assert_allclose(kf["kreiss"][stable], kreiss_constant(np.eye(3) + A[stable]), rtol=1e-9)
    sig = run.obs[:, kf["period_dim"]]
    pr = detect_period(sig, min_distance=2, prominence=0.25 * np.ptp(sig[len(sig) // 2:]), dt=0.05)
    assert pr is not None and pr.t2 - pr.t1 == 12
    assert kf["last_period"].tolist() == [pr.t1, pr.t2]
    np.testing.assert_array_equal(kf["peaks"], pr.peaks)
    assert kf["multipliers"].shape == (len(pr.peaks) - 1, 3)
    for p, (t1, t2) in enumerate(kf["period_bounds"]):
        mu, ex = floquet(A[t1:t2], 0.05)
        np.testing.assert_allclose(kf["multipliers"][p], mu, rtol=1e-12)
        np.testing.assert_allclose(kf["exponents"][p], ex, rtol=1e-12)


def test_kreiss_computed_on_a_stable_model_step():
    """Kreiss values land only where rho <= 1, and equal kreiss_constant there (forced stable A)."""
    from salsa_ros.tools.analyze import Run

    class Stub:  # a model whose A_t alternates between a stable non-normal and an unstable matrix
        obs_dim, action_dim, model_id, metadata = 1, 1, "stub", {"env_id": "stub"}

        def dynamics(self, obs, prev=None):
            s = np.asarray(obs)[:, 0]
            stable = np.array([[-0.5, 3.0], [0.0, -0.6]])
            unstable = np.array([[0.2, 0.0], [0.0, -0.5]])
            return np.where((s > 0)[:, None, None], stable, unstable)

    obs = np.array([[1.0], [-1.0], [1.0], [1.0], [-1.0]])
    run = Run(obs, np.zeros((5, 1)), np.zeros((5, 1)))
    kf = compute_kreiss_floquet(Stub(), run)
    k_ref = kreiss_constant(np.eye(2) + Stub().dynamics(obs[:1])[0])
    assert k_ref > 1.5  # non-normal: real transient growth
    np.testing.assert_allclose(kf["kreiss"][[0, 2, 3]], k_ref, rtol=1e-9)
    assert np.all(np.isnan(kf["kreiss"][[1, 4]]))


def test_action_diff_and_correlation(small_model, run_arrays):
    run = load_run(run_arrays, small_model)
    ad = compute_action_diff(small_model, run)
    a = run_arrays["action"]
    prev = np.vstack([small_model.reset_action[None], a[:-1]])
    np.testing.assert_allclose(ad["action_diff"], np.linalg.norm(a - prev, axis=1), atol=0)
    rho = local_stability(small_model.dynamics(run_arrays["obs"])).spectral_radius
    if np.std(ad["action_diff"]) > 0:
        assert ad["pearson"] == pytest.approx(np.corrcoef(rho, ad["action_diff"])[0, 1], abs=1e-12)
    else:
        assert math.isnan(ad["pearson"])


def test_recorded_run_from_mcap(tmp_path, small_model_path, small_model, run_arrays):
    """A run recorded with RunRecorder (with the monitor-style rho) opens; recorded rho = computed rho."""
    from salsa_ros.ros.recording import RunRecorder

    obs, act = run_arrays["obs"], run_arrays["action"]
    prev = np.vstack([small_model.reset_action[None], act[:-1]])
    ls = local_stability(small_model.dynamics(obs, prev))
    bag = tmp_path / "rec"
    with RunRecorder(bag, metadata={"dt": "0.05"}) as rec:  # the sim writes its env dt; stamps are wall pace
        for t in range(len(obs)):
            st = 10**9 + t * 5_000_000
            rec.observation(st, obs[t], label=f"salsa:0:{t}")
            rec.report(st, {"spectral_radius": ls.spectral_radius[t], "spectral_radius_a": ls.spectral_radius_A[t]})
            rec.action(st + 1_000_000, act[t], label=f"salsa:0:{t}")
    out = tmp_path / "out"
    analyze_run(small_model_path, bag, out, figures=["timeseries"])
    ts = np.load(out / "timeseries.npz")
    np.testing.assert_array_equal(ts["rho_recorded"], ls.spectral_radius)
    np.testing.assert_allclose(ts["rho"], ts["rho_recorded"], atol=1e-12)
    np.testing.assert_array_equal(ts["action"], act)
    s = json.loads((out / "summary.json").read_text())
    assert s["dt"] == pytest.approx(0.05) and s["rho_recorded_max_abs_diff"] < 1e-12


def test_missing_topic_names_it_and_lists_present(tmp_path, small_model_path):
    from salsa_ros.ros.recording import RunRecorder

    with RunRecorder(tmp_path / "r.mcap", topics={"observation": "/robot/state"}) as rec:
        rec.observation(1, [1.0, 0.0, 0.0])
        rec.action(2, [0.0])
    with pytest.raises(AnalyzeError) as e:
        analyze_run(small_model_path, tmp_path / "r.mcap", tmp_path / "o")
    assert "'/salsa/observation'" in str(e.value) and "/robot/state" in str(e.value)
    # configurable topic works
    files = analyze_run(small_model_path, tmp_path / "r.mcap", tmp_path / "o", figures=["timeseries"],
                        obs_topic="/robot/state")
    assert any(f.endswith("timeseries.png") for f in files)


def test_wrong_vector_size_names_expected_and_got(tmp_path, small_model_path, small_model):
    with pytest.raises(AnalyzeError, match=r"expected 3, got 4"):
        analyze_run(small_model_path, {"obs": np.zeros((5, 4))}, tmp_path)
    with pytest.raises(AnalyzeError, match=r"action_dim=1 \(expected 1, got 2\)"):
        analyze_run(small_model_path, {"obs": np.zeros((5, 3)), "action": np.zeros((5, 2))}, tmp_path)
    # selecting components fixes it
    r = load_run({"obs": np.zeros((5, 4))}, small_model, obs_index="0:3")
    assert r.obs.shape == (5, 3)


def test_empty_and_bad_runs(tmp_path, small_model_path, small_model):
    with pytest.raises(AnalyzeError, match="empty"):
        analyze_run(small_model_path, {"obs": np.zeros((0, 3))}, tmp_path)
    with pytest.raises(AnalyzeError, match="no observations"):
        analyze_run(small_model_path, {"actions": np.zeros((3, 1))}, tmp_path)
    with pytest.raises(AnalyzeError, match="step 2 contains NaN"):
        analyze_run(small_model_path, {"obs": np.array([[0, 0, 0], [0, 0, 0], [np.nan, 0, 0]])}, tmp_path)
    with pytest.raises(AnalyzeError, match="not found"):
        analyze_run(small_model_path, tmp_path / "nope.npz", tmp_path)
    with pytest.raises(AnalyzeError, match="unknown figure"):
        analyze_run(small_model_path, {"obs": np.zeros((3, 3))}, tmp_path, figures=["pie"])
    with pytest.raises(AnalyzeError, match="out of range"):
        compute_contours(small_model, load_run({"obs": np.zeros((3, 3))}, small_model), dims=[5])


def test_phase_plane_rejects_bad_frames(small_model, run_arrays):
    run = load_run(run_arrays, small_model)
    with pytest.raises(AnalyzeError, match="frames"):
        compute_phase_plane(small_model, run, frames=[T + 5])
    with pytest.raises(AnalyzeError, match="two different"):
        compute_phase_plane(small_model, run, dims=(1, 1))


def test_cli(tmp_path, small_model_path, run_arrays, capsys):
    np.savez(tmp_path / "run.npz", **run_arrays)
    rc = main([str(small_model_path), str(tmp_path / "run.npz"), "-o", str(tmp_path / "o"),
               "--figures", "timeseries,contours", "--dims", "2", "--range", "2:-8:8", "--grid", "11"])
    assert rc == 0
    c = np.load(tmp_path / "o" / "contours.npz")
    assert c["dims"].tolist() == [2] and c["grid_d2"][0] == -8 and c["grid_d2"][-1] == 8
    rc = main([str(small_model_path), str(tmp_path / "missing.npz"), "-o", str(tmp_path / "o")])
    assert rc == 2 and "run not found" in capsys.readouterr().err


def test_bipedalwalker_coordinate_names_follow_the_env():
    """The labels name gymnasium's BipedalWalker observation in its order: checked against the bodies at a
    step where exactly one leg touches the ground (so swapped contact labels fail)."""
    from types import SimpleNamespace

    from gymnasium.envs.box2d.bipedal_walker import FPS, SPEED_HIP, SPEED_KNEE

    from salsa_ros.tools.analyze import action_names, obs_names
    from salsa_ros.tools.envs import make_env
    env = make_env("BipedalWalker-v3")
    env.reset(seed=3)
    u = env.unwrapped
    for t in range(400):  # lift leg 1 (hip 1 forward, knee 1 bent), push with leg 2
        obs, *_ = env.step(np.array([1.0, -1.0, -0.3, 0.3], dtype=np.float32))
        if u.legs[1].ground_contact != u.legs[3].ground_contact:
            break
    else:
        pytest.fail("no step with exactly one leg on the ground")
    fake = SimpleNamespace(metadata={"env_id": "BipedalWalker-v3"}, obs_dim=24, action_dim=4)
    names = obs_names(fake)
    i = names.index
    assert len(names) == 24 and names[-1] == "lidar 9"
    assert obs[i("hull angle (rad)")] == pytest.approx(u.hull.angle, abs=1e-6)
    assert obs[i("hull ang. vel. (norm.)")] == pytest.approx(2.0 * u.hull.angularVelocity / FPS, abs=1e-6)
    assert obs[i("leg 1 contact")] == float(u.legs[1].ground_contact)
    assert obs[i("leg 2 contact")] == float(u.legs[3].ground_contact)
    assert obs[i("hip 1 speed")] == pytest.approx(u.joints[0].speed / SPEED_HIP, abs=1e-6)
    assert obs[i("knee 1 speed")] == pytest.approx(u.joints[1].speed / SPEED_KNEE, abs=1e-6)
    assert obs[i("hip 2 angle")] == pytest.approx(u.joints[2].angle, abs=1e-6)
    assert obs[i("hip 2 speed")] == pytest.approx(u.joints[2].speed / SPEED_HIP, abs=1e-6)
    assert obs[i("knee 2 speed")] == pytest.approx(u.joints[3].speed / SPEED_KNEE, abs=1e-6)
    assert obs[i("knee 1 angle")] == pytest.approx(u.joints[1].angle + 1.0, abs=1e-6)
    assert obs[i("lidar 0")] == pytest.approx(u.lidar[0].fraction, abs=1e-6)
    assert action_names(fake)[3] == "knee 2 torque"


def _record(path, obs, act, metadata, alarm_steps=()):
    """A monitor-style recording 10 ms apart (a 100 Hz realtime pace) with reports carrying at_risk."""
    from salsa_ros.ros.recording import RunRecorder
    with RunRecorder(path, metadata=metadata) as rec:
        for t in range(len(obs)):
            st = 10**9 + t * 10_000_000
            rec.observation(st, obs[t], label=f"salsa:0:{t}")
            rec.report(st, {"spectral_radius": 1.0, "at_risk": t in alarm_steps})
            rec.action(st + 1_000_000, act[t], label=f"salsa:0:{t}")


@pytest.mark.parametrize("recorded, given, want, known", [
    ({"dt": "0.05"}, None, 0.05, True),     # the sim's env dt or the monitor's dt parameter
    ({"dt": ""}, None, 1.0, False),         # a monitor run with dt 0: counted in steps
    ({}, None, 1.0, False),                 # nothing recorded: never the 10 ms wall-clock spacing
    ({}, 0.1, 0.1, True),                   # the user's --dt
])
def test_dt_comes_from_the_recording_or_the_user_never_from_the_stamps(
        tmp_path, small_model_path, run_arrays, recorded, given, want, known):
    _record(tmp_path / "r.mcap", run_arrays["obs"][:20], run_arrays["action"][:20], recorded)
    analyze_run(small_model_path, tmp_path / "r.mcap", tmp_path / "o", figures=["timeseries"], dt=given)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["dt"] == pytest.approx(want) and s["dt_known"] is known
    assert s["wall_step_s"] == pytest.approx(0.01)  # how fast it ran is kept, apart


def test_the_recorded_alarm_flag_is_read_counted_and_drawn(tmp_path, small_model_path, run_arrays):
    from PIL import Image
    obs, act = run_arrays["obs"][:40], run_arrays["action"][:40]
    alarm = set(range(10, 16)) | {30}
    pics = {}
    for name, steps in (("quiet", ()), ("alarm", alarm)):
        _record(tmp_path / f"{name}.mcap", obs, act, {"dt": "0.05"}, steps)
        analyze_run(small_model_path, tmp_path / f"{name}.mcap", tmp_path / name, figures=["timeseries"])
        pics[name] = np.asarray(Image.open(tmp_path / name / "timeseries.png").convert("RGB")).astype(int)
    ts = np.load(tmp_path / "alarm" / "timeseries.npz")
    np.testing.assert_array_equal(np.flatnonzero(ts["at_risk_recorded"] > 0.5), sorted(alarm))
    s = json.loads((tmp_path / "alarm" / "summary.json").read_text())
    assert (s["alarm_steps"], s["alarm_onsets"], s["steps_with_report"]) == (7, 2, 40)
    # the shading: pixels where red clearly exceeds green and blue, absent without alarms
    reddish = {k: int(np.sum((v[..., 0] - v[..., 1] > 25) & (v[..., 0] - v[..., 2] > 25))) for k, v in pics.items()}
    assert reddish["alarm"] > reddish["quiet"] + 2000, reddish
