# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""RunRecorder / read_run: MCAP round trip through mcap, rosbags and rclpy; clear errors."""
import math
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from salsa_ros.ros.recording import (EPISODE_EVENT_MSG, MSG_DEFS, STABILITY_REPORT_MSG, RecordingError, RunRecorder,
                                     list_topics, read_run, typestore_with_salsa_msgs)

ROOT = Path(__file__).resolve().parents[1]
T = 12


def _record(path, rng, tags=True, **kw):
    """A small run: obs at 1 ms steps, the action 0.3 ms later, a report per obs."""
    obs = rng.normal(size=(T, 3))
    act = rng.uniform(-2, 2, size=(T, 1))
    rho = rng.uniform(0.5, 1.5, size=T)
    eig = rng.normal(size=(T, 3)) + 1j * rng.normal(size=(T, 3))
    base = 1_700_000_000_000_000_000
    stamps = base + np.arange(T) * 1_000_000
    with RunRecorder(path, metadata={"model_id": "m1", "env_id": "Pendulum-v1"}, **kw) as rec:
        rec.episode_event(int(stamps[0]) - 10, "reset", episode=0, seed=7)
        for t in range(T):
            tag = f"salsa:0:{t}" if tags else ""
            rec.observation(int(stamps[t]), obs[t], label=tag)
            rec.report(int(stamps[t]), {"seq": t, "spectral_radius": rho[t], "spectral_radius_A": rho[t] - 1,
                                        "eigenvalues": eig[t], "regime": "stable", "kreiss": math.inf,
                                        "at_risk": t % 2 == 0, "risk_level": 1, "model_id": "m1",
                                        "predicted_action": act[t]})
            rec.action(int(stamps[t]) + 300_000, act[t], label=tag)
        rec.episode_event(int(stamps[-1]) + 1, "truncated", episode=0, step=T, episode_return=-12.5, seed=7)
    return SimpleNamespace(obs=obs, act=act, rho=rho, eig=eig, stamps=stamps, rec=rec)


def test_embedded_msg_text_matches_msg_defs():
    assert STABILITY_REPORT_MSG == (ROOT / "msg_defs/msg/StabilityReport.msg").read_text()
    assert EPISODE_EVENT_MSG == (ROOT / "msg_defs/msg/EpisodeEvent.msg").read_text()
    sep = "=" * 80 + "\nMSG: "
    assert MSG_DEFS["salsa_msgs/msg/StabilityReport"].count(sep) == 2
    assert sep + "std_msgs/Header\n" in MSG_DEFS["salsa_msgs/msg/StabilityReport"]
    assert sep + "builtin_interfaces/Time\n" in MSG_DEFS["salsa_msgs/msg/StabilityReport"]


def test_roundtrip_mcap_reader(tmp_path, rng):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    r = _record(tmp_path / "run.mcap", rng)
    got = {}
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
        assert schemas == {k: "ros2msg" for k in MSG_DEFS}
        for sch, ch, msg, dec in reader.iter_decoded_messages():
            got.setdefault(ch.topic, []).append((msg.log_time, dec))
    assert [len(got[k]) for k in ("/salsa/observation", "/salsa/action", "/salsa/report",
                                  "/salsa/spectral_radius", "/salsa/episode")] == [T, T, T, T, 2]
    np.testing.assert_array_equal([d.data for _, d in got["/salsa/observation"]], r.obs)
    np.testing.assert_array_equal([d.data for _, d in got["/salsa/action"]], r.act)
    np.testing.assert_array_equal([d.data for _, d in got["/salsa/spectral_radius"]], r.rho)
    rep = [d for _, d in got["/salsa/report"]]
    np.testing.assert_array_equal([d.spectral_radius for d in rep], r.rho)
    np.testing.assert_array_equal([d.spectral_radius_a for d in rep], r.rho - 1)
    np.testing.assert_array_equal([d.eig_real for d in rep], r.eig.real)
    np.testing.assert_array_equal([d.eig_imag for d in rep], r.eig.imag)
    assert [d.seq for d in rep] == list(range(T))
    assert all(math.isinf(d.kreiss) and math.isnan(d.risk_score) for d in rep)
    assert [d.at_risk for d in rep] == [t % 2 == 0 for t in range(T)]
    h = rep[3].header.stamp
    assert h.sec * 10**9 + h.nanosec == r.stamps[3] == got["/salsa/report"][3][0]
    assert got["/salsa/observation"][5][1].layout.dim[0].label == "salsa:0:5"
    ev = [d for _, d in got["/salsa/episode"]]
    assert [(e.event, e.episode, e.step, e.seed) for e in ev] == [(0, 0, 0, 7), (2, 0, T, 7)]
    assert ev[1].episode_return == -12.5


def test_roundtrip_read_run(tmp_path, rng):
    r = _record(tmp_path / "run.mcap", rng)
    d = read_run(tmp_path / "run.mcap")
    np.testing.assert_array_equal(d.obs, r.obs)
    np.testing.assert_array_equal(d.action, r.act)  # a_t: the response to s_t (tags)
    np.testing.assert_array_equal(d.prev_action[1:], r.act[:-1])  # a_{t-1}: latest before s_t
    assert np.all(np.isnan(d.prev_action[0]))
    np.testing.assert_array_equal(d.stamps_ns, r.stamps)
    np.testing.assert_array_equal(d.rho, r.rho)
    np.testing.assert_array_equal(d.rho_a, r.rho - 1)
    assert d.episode.tolist() == [0] * T and d.step.tolist() == list(range(T))
    assert d.metadata["salsa_run"] == {"model_id": "m1", "env_id": "Pendulum-v1"}
    assert len(d.reports) == T and len(d.episode_events) == 2


def test_read_run_aligns_without_tags(tmp_path, rng):
    r = _record(tmp_path / "run.mcap", rng, tags=False, compression="none")
    d = read_run(tmp_path / "run.mcap")
    np.testing.assert_array_equal(d.action, r.act)  # the latest action in [s_t, s_{t+1})
    np.testing.assert_array_equal(d.prev_action[1:], r.act[:-1])
    assert d.step.tolist() == [-1] * T
    assert d.episode.tolist() == [0] * T  # from the reset event


def test_bag_dir_opens_in_rosbags(tmp_path, rng):
    import yaml
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "run_bag"
    r = _record(bag, rng)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_bag_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["relative_file_paths"] == ["run_bag_0.mcap"]
    counts = {x["topic_metadata"]["name"]: x["message_count"] for x in info["topics_with_message_count"]}
    assert counts == {"/salsa/episode": 2, "/salsa/observation": T, "/salsa/report": T,
                      "/salsa/spectral_radius": T, "/salsa/action": T}
    assert info["message_count"] == 4 * T + 2
    ts = typestore_with_salsa_msgs()
    got = {}
    with AnyReader([bag], default_typestore=ts) as rd:
        assert rd.message_count == 4 * T + 2
        for conn, t, raw in rd.messages():
            got.setdefault(conn.topic, []).append((t, rd.deserialize(raw, conn.msgtype)))
    np.testing.assert_array_equal([m.data for _, m in got["/salsa/observation"]], r.obs)
    np.testing.assert_array_equal([m.data for _, m in got["/salsa/action"]], r.act)
    np.testing.assert_array_equal([m.spectral_radius for _, m in got["/salsa/report"]], r.rho)
    np.testing.assert_array_equal(np.stack([m.eig_imag for _, m in got["/salsa/report"]]), r.eig.imag)
    assert [t for t, _ in got["/salsa/observation"]] == r.stamps.tolist()
    assert got["/salsa/episode"][1][1].event == 2
    # read_run opens the bag directory too
    np.testing.assert_array_equal(read_run(bag).obs, r.obs)


def test_type_hashes_match_the_built_interfaces(tmp_path, rng):
    """metadata.yaml's RIHS01 hashes equal the ones rosidl generated for salsa_msgs / std_msgs."""
    import json
    import sys

    import yaml

    share = Path(sys.prefix) / "share"
    if not (share / "salsa_msgs/msg/StabilityReport.json").exists():
        pytest.skip("salsa_msgs not built into the venv (make msgs)")
    bag = tmp_path / "b"
    _record(bag, rng)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for x in info["topics_with_message_count"]:
        typ = x["topic_metadata"]["type"]
        ref = json.loads((share / f"{typ}.json").read_text())["type_hashes"][0]["hash_string"]
        assert x["topic_metadata"]["type_description_hash"] == ref, typ


def test_cdr_deserialises_with_real_rclpy_types(tmp_path, rng):
    """The bytes we write are what rclpy (the real rosidl typesupport) reads."""
    pytest.importorskip("rclpy")
    msgs = pytest.importorskip("salsa_msgs.msg")
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64, Float64MultiArray

    r = _record(tmp_path / "run.mcap", rng)
    types = {"/salsa/observation": Float64MultiArray, "/salsa/action": Float64MultiArray,
             "/salsa/spectral_radius": Float64, "/salsa/report": msgs.StabilityReport,
             "/salsa/episode": msgs.EpisodeEvent}
    got = {}
    with open(tmp_path / "run.mcap", "rb") as f:
        for sch, ch, m in make_reader(f).iter_messages():
            got.setdefault(ch.topic, []).append(deserialize_message(m.data, types[ch.topic]))
    np.testing.assert_array_equal([list(m.data) for m in got["/salsa/observation"]], r.obs)
    rep = got["/salsa/report"][4]
    assert rep.spectral_radius == r.rho[4] and rep.seq == 4 and rep.model_id == "m1"
    np.testing.assert_array_equal(rep.eig_real, r.eig[4].real)
    np.testing.assert_array_equal(rep.predicted_action, r.act[4])
    assert got["/salsa/episode"][1].event == msgs.EpisodeEvent.TRUNCATED


def test_report_from_monitor_report_object(tmp_path):
    from salsa_ros.runtime.monitor_core import Report

    rep = Report(seq=3, stamp=1.5, spectral_radius=1.2, spectral_radius_a=0.3,
                 eigenvalues=np.array([1.2 + 0.1j, 1.2 - 0.1j]), max_imag=0.1, regime="unstable",
                 kreiss=math.inf, model_id="abc")
    with RunRecorder(tmp_path / "r.mcap") as rec:
        rec.observation(1, [0.0, 0.0, 0.0])
        rec.report(1, rep)
    d = read_run(tmp_path / "r.mcap", action_topic=None)
    (x,) = d.reports
    assert x["seq"] == 3 and x["spectral_radius"] == 1.2 and x["spectral_radius_a"] == 0.3
    assert x["eig_real"] == [1.2, 1.2] and x["eig_imag"] == [0.1, -0.1] and x["model_id"] == "abc"
    assert d.rho.tolist() == [1.2]


def test_thread_safe(tmp_path):
    rec = RunRecorder(tmp_path / "t.mcap")

    def work(k):
        for i in range(200):
            rec.observation(k * 1000 + i, [float(k), float(i)])
            rec.spectral_radius(k * 1000 + i, 0.5)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    rec.close()
    rec.close()  # idempotent
    d = read_run(tmp_path / "t.mcap", action_topic=None)
    assert d.obs.shape == (800, 2)
    assert sorted(map(tuple, d.obs.tolist())) == sorted((float(k), float(i)) for k in range(4) for i in range(200))


def test_file_is_valid_after_an_exception(tmp_path):
    with pytest.raises(ZeroDivisionError):
        with RunRecorder(tmp_path / "e.mcap") as rec:
            rec.observation(5, [1.0])
            1 / 0
    assert read_run(tmp_path / "e.mcap", action_topic=None).obs.tolist() == [[1.0]]


def test_writer_errors(tmp_path):
    p = tmp_path / "x.mcap"
    rec = RunRecorder(p)
    with pytest.raises(RecordingError, match="unknown StabilityReport field"):
        rec.report(1, {"spectral_radus": 1.0})
    with pytest.raises(RecordingError, match="event must be one of"):
        rec.episode_event(1, "exploded", 0)
    with pytest.raises(RecordingError, match="non-negative integer"):
        rec.observation(-1, [1.0])
    with pytest.raises(RecordingError, match="1-D vector"):
        rec.action(1, [[1.0, 2.0]])
    rec.close()
    with pytest.raises(RecordingError, match="closed"):
        rec.observation(2, [1.0])
    with pytest.raises(RecordingError, match="exists already"):
        RunRecorder(p)
    RunRecorder(p, overwrite=True).close()
    with pytest.raises(RecordingError, match="unknown topic key"):
        RunRecorder(tmp_path / "y.mcap", topics={"obs": "/x"})


def test_reader_errors(tmp_path, rng):
    with pytest.raises(RecordingError, match="not found"):
        read_run(tmp_path / "missing.mcap")
    _record(tmp_path / "run.mcap", rng)
    with pytest.raises(RecordingError) as e:
        read_run(tmp_path / "run.mcap", obs_topic="/robot/state")
    msg = str(e.value)
    assert "'/robot/state'" in msg and "/salsa/observation [std_msgs/msg/Float64MultiArray]" in msg
    with pytest.raises(RecordingError, match="index"):
        read_run(tmp_path / "run.mcap", obs_index="0,7")
    np.testing.assert_array_equal(read_run(tmp_path / "run.mcap", obs_index="0:2").obs.shape, (T, 2))
    with RunRecorder(tmp_path / "noobs.mcap") as rec:
        rec.action(1, [0.1])
        rec.observation(2, [1.0])  # channel exists ...
    one = read_run(tmp_path / "noobs.mcap")  # ... and is read: the action before it is its a_{t-1}, none after
    assert one.obs.tolist() == [[1.0]] and one.prev_action.tolist() == [[0.1]] and np.isnan(one.action).all()
    with RunRecorder(tmp_path / "empty.mcap") as rec:
        rec.action(1, [0.1])
    with pytest.raises(RecordingError, match="obs_topic '/salsa/observation' is not in the recording"):
        read_run(tmp_path / "empty.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(RecordingError, match="not a readable MCAP"):
        list_topics(tmp_path / "junk.mcap")


# --- crash safety: time-bounded flushes and recovery of a file without its footer --------------------------
@pytest.mark.parametrize("flush_period, recovered", [(0.0, 40), (3600.0, 0)])
def test_unclosed_file_recovers_what_was_flushed(tmp_path, flush_period, recovered):
    """A copy of the file taken while the recorder is still open is what a SIGKILL leaves on disk."""
    import shutil
    rec = RunRecorder(tmp_path / "run.mcap", flush_period=flush_period)
    for i in range(40):
        rec.observation(1_000 + i, [float(i), 0.0, 1.0], label=f"salsa:0:{i}")
    shutil.copy(tmp_path / "run.mcap", tmp_path / "killed.mcap")
    rec.close()
    if recovered:
        with pytest.warns(RuntimeWarning, match="no footer"):
            r = read_run(tmp_path / "killed.mcap", action_topic=None, report_topic=None, rho_topic=None)
        assert r.obs[:, 0].tolist() == [float(i) for i in range(40)]
    else:  # the one chunk was still in memory, the header in the file buffer: nothing on disk
        with pytest.raises(RecordingError, match="is empty: its recorder stopped before anything was flushed"):
            read_run(tmp_path / "killed.mcap", action_topic=None, report_topic=None, rho_topic=None)
    assert len(read_run(tmp_path / "run.mcap", action_topic=None, report_topic=None, rho_topic=None).obs) == 40


def test_flush_if_due_writes_the_pending_chunk_after_the_period(tmp_path):
    import shutil
    import time as _time
    rec = RunRecorder(tmp_path / "run.mcap", flush_period=0.2)
    rec.observation(1_000, [1.0, 2.0, 3.0])
    assert not rec.flush_if_due()  # younger than the period
    _time.sleep(0.25)
    assert rec.flush_if_due() and not rec.flush_if_due()  # flushed once; nothing new since
    shutil.copy(tmp_path / "run.mcap", tmp_path / "killed.mcap")
    rec.close()
    with pytest.warns(RuntimeWarning):
        r = read_run(tmp_path / "killed.mcap", action_topic=None, report_topic=None, rho_topic=None)
    assert r.obs.tolist() == [[1.0, 2.0, 3.0]]
    with pytest.raises(RecordingError, match="flush_period"):
        RunRecorder(tmp_path / "x.mcap", flush_period=-1)


def test_sqlite3_bag_written_by_rosbags_reads_like_mcap(tmp_path):
    """A rosbag2 sqlite3 bag (what `ros2 bag record` writes by default), written with rosbags' public Writer."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from salsa_ros.ros.recording import list_topics, read_run, typestore_with_salsa_msgs
    ts = typestore_with_salsa_msgs()
    F64A = ts.types["std_msgs/msg/Float64MultiArray"]
    Layout, Dim = ts.types["std_msgs/msg/MultiArrayLayout"], ts.types["std_msgs/msg/MultiArrayDimension"]

    def arr(v, label):
        return F64A(layout=Layout(dim=[Dim(label=label, size=len(v), stride=len(v))], data_offset=0),
                    data=np.asarray(v, dtype=np.float64))
    obs = [[1.0, 0.0, 0.5], [0.9, 0.1, 0.4], [0.8, 0.2, 0.3]]
    acts = [[0.5], [-0.25], [1.0]]
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        co = w.add_connection("/salsa/observation", "std_msgs/msg/Float64MultiArray", typestore=ts)
        ca = w.add_connection("/salsa/action", "std_msgs/msg/Float64MultiArray", typestore=ts)
        for t, (o, a) in enumerate(zip(obs, acts)):
            w.write(co, 1_000 + 10 * t, ts.serialize_cdr(arr(o, f"salsa:0:{t}"), "std_msgs/msg/Float64MultiArray"))
            w.write(ca, 1_005 + 10 * t, ts.serialize_cdr(arr(a, f"salsa:0:{t}"), "std_msgs/msg/Float64MultiArray"))
    assert list(Path(tmp_path / "bag").glob("*.db3"))
    assert list_topics(tmp_path / "bag") == {"/salsa/observation": "std_msgs/msg/Float64MultiArray",
                                             "/salsa/action": "std_msgs/msg/Float64MultiArray"}
    r = read_run(tmp_path / "bag", report_topic=None, rho_topic=None, episode_topic=None)
    assert r.obs.tolist() == obs and r.action.tolist() == acts
    assert r.prev_action[1:].tolist() == acts[:-1] and r.step.tolist() == [0, 1, 2]


def test_bag_metadata_offers_the_qos_the_nodes_publish(tmp_path):
    import yaml
    with RunRecorder(tmp_path / "bag", qos_depth=1000) as rec:
        rec.observation(1, [1.0, 2.0, 3.0])
        rec.episode_event(2, "reset", 0)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    q = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
         for t in meta["topics_with_message_count"]}
    assert q["/salsa/observation"]["reliability"] == "reliable" and q["/salsa/observation"]["depth"] == 1000
    assert q["/salsa/episode"]["durability"] == "transient_local"
