"""MCAP recording, Rerun replay, truncation recovery, Ctrl-C, and bad log files."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap.writer import Writer

from tests.conftest import recorded_episode
from tests.test_viewer_schemas import message_class
from wipmj.cli import main


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A 2 s paper episode on MuJoCo, recorded to MCAP; returns (episode, path)."""
    path = tmp_path_factory.mktemp("log") / "paper.mcap"
    return recorded_episode(path), path


def plain_messages(path):
    """{topic: [message as a dict]}, attachments and schemas, read with mcap's seeking reader and
    decoded by the official protobuf library from each channel's own schema."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        classes = {topic: message_class(schema) for topic, schema in schemas.items()}
        out = {}
        for _, channel, message in reader.iter_messages():
            msg = classes[channel.topic].FromString(message.data)
            out.setdefault(channel.topic, []).append(
                MessageToDict(msg, preserving_proto_field_name=True, always_print_fields_with_no_presence=True)
            )
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    return out, attachments, schemas


def test_every_channel_has_one_message_per_step_with_the_episode_values(logged):
    ep, path = logged
    msgs, attachments, schemas = plain_messages(path)
    for topic in ["/truth", "/estimate", "/reference", "/control", "/adaptation", "/sensors", "/contact", "/tf"]:
        assert len(msgs[topic]) == ep.n, topic
        assert schemas[topic].encoding == "protobuf"
    assert schemas["/tf"].name == "foxglove.FrameTransforms"
    truth = np.array([m["zeta"] + m["zeta_dot"] for m in msgs["/truth"]])
    np.testing.assert_array_equal(truth, ep.truth)
    np.testing.assert_array_equal(np.array([m["qpos"] for m in msgs["/truth"]]), ep.qpos)
    np.testing.assert_array_equal(np.array([m["error"] for m in msgs["/estimate"]]), ep.estimate - ep.truth)
    np.testing.assert_array_equal(np.array([[m["tau_l"], m["tau_r"]] for m in msgs["/control"]]), ep.tau_wheels)
    est = np.array([[m["estimates"][k] for k in ep.estimate_names] for m in msgs["/adaptation"]])
    np.testing.assert_array_equal(est, ep.estimates)
    np.testing.assert_array_equal(np.array([m["gyro"] for m in msgs["/sensors"]]), ep.sensors[:, 0:3])
    assert [m["t"] for m in msgs["/truth"]] == pytest.approx(ep.t.tolist())
    assert b"theta_rate_rad_s" in attachments["scenario.toml"] and b"<mujoco" in attachments["model.xml"]
    body = [m["transforms"][0] for m in msgs["/tf"]]
    assert body[-1]["child_frame_id"] == "pendulum" and body[-1]["translation"]["z"] == ep.qpos[-1, 2]


def test_each_wheel_frame_turns_by_its_encoder_angle(logged):
    # /tf's wheel transforms, decoded by the official protobuf library: a rotation by the wheel's
    # angle phi (qpos[7 + j]) about the axle, the body's y axis, as (x, y, z, w) = (0, sin phi/2, 0, cos phi/2).
    ep, path = logged
    msgs, _, _ = plain_messages(path)
    for j, wheel in enumerate(("wheel_left", "wheel_right")):
        frames = [next(t for t in m["transforms"] if t["child_frame_id"] == wheel) for m in msgs["/tf"]]
        got = np.array([[f["rotation"].get(c, 0.0) for c in "xyzw"] for f in frames])
        half = ep.qpos[:, 7 + j] / 2
        want = np.column_stack([np.zeros_like(half), np.sin(half), np.zeros_like(half), np.cos(half)])
        np.testing.assert_allclose(got, want, atol=1e-15, err_msg=wheel)


def test_the_log_names_the_commit_that_wrote_it(logged):
    from wipmj.logs import mcaplog

    _, path = logged
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert mcaplog.read_log(path, topics=set()).meta["git_commit"] == head.stdout.strip()


def test_our_reader_decodes_every_channel_of_a_complete_log(logged):
    from wipmj.logs import mcaplog

    ep, path = logged
    log = mcaplog.read_log(path)
    assert log.complete and log.format() == "2" and log.counts["/tf"] == ep.n
    body = [m["transforms"][0] for m in log.messages["/tf"]]  # foxglove.FrameTransforms, via its schema's files
    np.testing.assert_array_equal([[b["translation"][c] for c in "xyz"] for b in body], ep.qpos[:, :3])
    a = mcaplog.arrays_from_log(log)
    np.testing.assert_array_equal(a["truth"], ep.truth)
    np.testing.assert_array_equal(a["estimates"], ep.estimates)


def test_replay_rrd_scalars_equal_the_mcap_values(logged, tmp_path):
    _, path = logged
    out = tmp_path / "r.rrd"
    assert main(["replay", str(path), "--rrd", str(out)]) == 0
    msgs, _, _ = plain_messages(path)
    chunks = [c for c in rr.chunk.RrdReader(str(out)).stream().to_chunks()]

    def series(entity):
        values = []
        for c in chunks:
            if c.entity_path == entity:
                values += [v[0] for v in c.to_record_batch().column("Scalars:scalars").to_pylist()]
        return np.array(values)

    np.testing.assert_allclose(
        series("/plots/tilt/truth"), np.degrees([m["zeta"][2] for m in msgs["/truth"]]), rtol=1e-12
    )
    np.testing.assert_array_equal(series("/plots/wheel_torque/left"), [m["tau_l"] for m in msgs["/control"]])
    # Estimates are shown relative to their true values: varpi(0) = m22 m33 / (M L) - M L of the model.
    from wipmj.robot import model

    p = model.extract_params(model.load_model())
    varpi_true = p.m22 * p.m33 / p.m23 - p.m23
    np.testing.assert_allclose(
        series("/plots/estimates/varpi"),
        [m["estimates"]["varpi"] / varpi_true for m in msgs["/adaptation"]],
        rtol=1e-12,
    )
    assert any(c.entity_path == "/world/robot/wheel_left" for c in chunks)


def test_file_cut_at_70_percent_replays_its_prefix(logged, tmp_path, capsys):
    _, path = logged
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.7 * len(data))])
    with pytest.raises(Exception):  # noqa: B017 - whatever it raises, it gives no data
        make_reader(open(cut, "rb")).get_summary()  # the plain seeking reader gives up ...
    assert main(["replay", str(cut), "--rrd", str(tmp_path / "cut.rrd")]) == 0  # ... we recover the prefix
    out = capsys.readouterr().out
    assert "truncated file: recovered" in out
    recovered = float(out.split("recovered ")[1].split(" s")[0])
    assert 0.5 * 2.0 < recovered < 2.0
    assert main(["inspect", str(cut)]) == 0


def test_sigint_mid_run_finishes_the_file(tmp_path):
    path = tmp_path / "int.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wipmj", "run", "paper", "--mcap", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and (not path.exists() or path.stat().st_size < 200_000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "interrupted: file finished properly" in out, err
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n = summary.statistics.channel_message_counts
        assert min(n[c] for c, ch in summary.channels.items() if ch.topic == "/truth") > 0
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert json.loads(meta["summary"]["json"])["status"] == "interrupted"


def test_bad_log_files_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    for path, fragment in [
        (tmp_path / "missing.mcap", "not found"),
        (empty, "empty"),
        (junk, "not an MCAP"),
        (foreign, "not a wipmj log"),
    ]:
        for cmd in (["inspect", str(path)], ["replay", str(path), "--rrd", str(tmp_path / "o.rrd")]):
            assert main(cmd) == 2
            err = capsys.readouterr().err.strip()
            assert fragment in err and len(err.splitlines()) == 1


def test_unwritable_output_fails_before_the_episode(tmp_path, capsys):
    start = time.time()
    assert main(["run", "paper", "--mcap", str(tmp_path / "no" / "such" / "dir.mcap")]) == 2
    assert time.time() - start < 5
    assert "does not exist" in capsys.readouterr().err


def test_a_closed_viewer_port_is_one_line_before_any_work(tmp_path):
    # Nothing listens on port 9: refused at once, in our one line; rerun-sdk, left to it, retried in
    # the background and printed four lines of its own after ours, at exit.
    js, log = tmp_path / "r.json", tmp_path / "run.mcap"
    recorded_episode(log, duration=0.2)
    for argv in (
        ["run", "paper", "--duration", "0.2", "--rerun-connect", "rerun+http://127.0.0.1:9/proxy", "--json", str(js)],
        ["replay", str(log), "--rerun-connect", "rerun+http://127.0.0.1:9/proxy"],
    ):
        done = subprocess.run([sys.executable, "-m", "wipmj", *argv], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert done.stderr.count("\n") == 1 and "nothing listening at 127.0.0.1:9" in done.stderr, done.stderr
        assert not js.exists()


def test_a_viewer_lost_mid_run_costs_the_live_view_only(tmp_path):
    # A listener that accepts and hangs up: the run goes on, its other outputs are written, and the
    # loss is one warning line (rerun-sdk's own error lines stay out of the terminal).
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def hang_up():
        while True:
            conn, _ = server.accept()
            conn.close()

    threading.Thread(target=hang_up, daemon=True).start()
    js = tmp_path / "r.json"
    argv = ["run", "paper", "--duration", "0.2", "-q", "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"]
    done = subprocess.run(
        [sys.executable, "-m", "wipmj", *argv, "--json", str(js)], capture_output=True, text=True, timeout=120
    )
    server.close()
    assert done.returncode == 1 and js.exists()  # 0.2 s is shorter than the 1.55 s convergence: "not converged"
    assert done.stderr.count("\n") == 1 and "Rerun viewer unreachable" in done.stderr, done.stderr


def assert_same_recordings(live, replayed) -> None:
    """`rerun rrd compare` of the two after `rrd optimize` (chunking differences vanish)."""
    rerun_cli = str(Path(sys.executable).parent / "rerun")
    for f in (live, replayed):
        subprocess.run([rerun_cli, "rrd", "optimize", str(f), "-o", str(f) + ".o"], check=True, capture_output=True)
    same = subprocess.run(
        [rerun_cli, "rrd", "compare", "--unordered", str(live) + ".o", str(replayed) + ".o"], capture_output=True
    )
    assert same.returncode == 0, same.stderr.decode()[-500:]


def rrd_rows(path) -> dict:
    """entity -> its rows (timeline and component values), sorted: a recording's content whatever
    chunks it was sent in (the recording's own properties, e.g. its start time, left out)."""
    rows: dict = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.startswith("/__properties"):
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        cols = [batch.column(n).cast("int64") if n == "sim_time" else batch.column(n) for n in names]
        values = [c.to_pylist() for c in cols]
        rows.setdefault(chunk.entity_path, []).extend(repr(r) for r in zip(*values))
    return {k: sorted(v) for k, v in rows.items()}


def test_a_replay_in_blocks_is_the_replay_in_one(logged, tmp_path):
    # replay streams the log a block of samples at a time: block edges lose and repeat nothing.
    from wipmj.logs import rerun_view

    _, path = logged
    recordings = {}
    for rows in (7, 10**9):
        out = tmp_path / f"r{rows}.rrd"

        def opened(log, out=out):
            return rerun_view.open_stream("replay", rrd=str(out))

        log, rec, samples = rerun_view.replay(path, opened, rows=rows)
        rec.flush()
        rec.disconnect()
        assert samples == log.counts["/truth"] == 2000
        recordings[rows] = rrd_rows(out)
    assert recordings[7] == recordings[10**9]
    assert len(recordings[7]["/plots/tilt/truth"]) == 2000


def test_replay_memory_does_not_grow_with_the_log(tmp_path):
    # Python-side peak of replaying a 20 s log against a 2 s one, both at every step: the whole log
    # held in memory made it ~10x; blocks of 4 000 samples make it at most 2x.
    import tracemalloc

    peaks = []
    for duration in (2.0, 20.0):
        log = tmp_path / f"{duration}.mcap"
        recorded_episode(log, duration=duration)
        tracemalloc.start()
        assert main(["replay", str(log), "--rrd", str(tmp_path / "r.rrd"), "-q"]) == 0
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 3 * peaks[0], peaks


def test_live_recording_equals_its_replay_entity_by_entity(tmp_path):
    # A run streamed live to an .rrd and the replay of its MCAP log are the same recording
    # (`rerun rrd compare`, after compacting both), the axle's path included, on the timeline.
    live, replayed, log = tmp_path / "live.rrd", tmp_path / "replay.rrd", tmp_path / "run.mcap"
    assert (
        main(["run", "paper", "--duration", "1", "--mcap", str(log), "--rrd", str(live), "--quiet"]) == 1
    )  # 1 s < t_conv
    assert main(["replay", str(log), "--rrd", str(replayed)]) == 0
    assert_same_recordings(live, replayed)
    path_rows = [
        c.num_rows for c in rr.chunk.RrdReader(str(live)).stream().to_chunks() if c.entity_path == "/world/path"
    ]
    assert sum(path_rows) == 1 + 1000  # the static look, and one point per step on the timeline


def test_a_log_of_the_old_json_format_still_replays(tmp_path, capsys):
    # tests/data/wipmj-0.1-json.mcap: written by wipmj 0.1 (JSON channels, three FrameTransform
    # messages per step): `wipmj run paper --duration 0.5 --log-rate 100 --mcap ...`.
    old = Path(__file__).parent / "data" / "wipmj-0.1-json.mcap"
    assert main(["inspect", str(old)]) == 0
    out = capsys.readouterr().out
    assert "log format 1" in out and "wipmj.Truth (json)" in out
    assert main(["replay", str(old), "--rrd", str(tmp_path / "old.rrd")]) == 0
    assert "replayed 50 samples (0.50 s)" in capsys.readouterr().out
    from wipmj.logs import mcaplog

    a = mcaplog.arrays_from_log(mcaplog.read_log(old))
    assert np.degrees(a["truth"][0, 2]) == pytest.approx(10.0)  # the paper's initial tilt, 10 deg
    assert a["estimates"].shape == (50, len(a["estimate_names"])) == (50, 8)


def test_bit_flipped_logs_are_one_line_or_recovered(logged, tmp_path, capsys):
    _, path = logged
    data = path.read_bytes()
    rng = np.random.default_rng(5)
    for trial in range(6):
        b = bytearray(data)
        for i in rng.integers(0, len(b), size=(1, 5, 50)[trial % 3]):
            b[i] ^= 1 << int(rng.integers(8))
        flipped = tmp_path / f"flip{trial}.mcap"
        flipped.write_bytes(bytes(b))
        for cmd in (["inspect", str(flipped)], ["replay", str(flipped), "--rrd", str(tmp_path / "f.rrd")]):
            assert main(cmd) in (0, 2)  # recovered what it could, or said why not
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) <= 1, err


def test_a_log_cut_between_records_is_incomplete_and_a_whole_one_has_the_summary(logged, tmp_path):
    # MCAP ends with DataEnd, the summary section, the Footer (opcode 0x02, 20 bytes: summary_start,
    # summary_offset_start, crc) and the magic. Cut just before DataEnd: every message is there,
    # the file is not complete. The complete file's summary record is the episode's summary.
    import struct

    from wipmj.logs import mcaplog
    from wipmj.loop import metrics

    ep, path = logged
    data = path.read_bytes()
    footer = len(data) - 8 - 29
    assert data[footer] == 0x02
    summary_start = struct.unpack("<Q", data[footer + 9 : footer + 17])[0]
    assert data[summary_start - 13] == 0x0F  # DataEnd: opcode, 8-byte length, 4-byte crc
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: summary_start - 13])
    log = mcaplog.read_log(cut)
    assert not log.complete and log.counts["/truth"] == ep.n
    whole = mcaplog.read_log(path)
    assert whole.complete and whole.summary["t_converge_s"] == metrics.summarize(ep)["t_converge_s"]


def chunk_log_times(path) -> list[list[int]]:
    """The log times of each chunk's messages in the order the file holds them (mcap's own reader,
    reading the file front to back as a reader without the index does)."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    return [[m.log_time for m in breakup_chunk(c) if isinstance(m, Message)] for c in chunks]


@pytest.mark.parametrize("log_rate", [None, 100.0])
def test_every_chunk_holds_its_messages_in_log_time_order(tmp_path, log_rate):
    path = tmp_path / "order.mcap"
    argv = ["run", "paper", "--duration", "0.6", "--mcap", str(path), "--quiet"]
    main(argv + (["--log-rate", str(log_rate)] if log_rate else []))  # 1: too short for the paper's checks
    chunks = [c for c in chunk_log_times(path) if c]
    assert len(chunks) >= (1 if log_rate else 2)  # 250 logged steps end a chunk: at 100 Hz, 0.6 s is one
    for times in chunks:
        assert times == sorted(times)
    every = [t for c in chunks for t in c]
    assert len(set(every)) > len(every) // 10  # many distinct times: the check is not vacuous


PUSH_EARLY = """name = "push-early"
description = "The paper's start, a 100 N push at 0.3 s: an event within a second."
duration_s = 1.0

[initial]
theta_rad = -0.1
alpha_deg = 10.0
v_m_s = 0.05

[reference]
theta_rate_rad_s = 0.4

[push]
t_s = 0.3
duration_s = 0.1
force_n = 100.0
"""


def _entity_rows(rrd, entity):
    """[(sim_time in s, row as a dict)] of an entity's chunks on the timeline."""
    rows = []
    for c in rr.chunk.RrdReader(str(rrd)).stream().to_chunks():
        if c.entity_path == entity:
            rows += [r for r in c.to_record_batch().to_pylist() if r.get("sim_time") is not None]
    return sorted(((r["sim_time"].total_seconds(), r) for r in rows), key=lambda x: x[0])


def test_the_events_are_in_the_live_view_and_its_replay(tmp_path):
    # A push at 0.3 s: the live Rerun sink logs it (TextLog and a mark on the tilt plot) at 0.3 s, and
    # the replay of the MCAP, from /events, logs the same recording (`rerun rrd compare`).
    from wipmj import catalog, scenario
    from wipmj.assembly import episode_sinks, true_estimates
    from wipmj.logs import mcaplog, rerun_view
    from wipmj.loop import events, metrics, timeline
    from wipmj.loop.runner import run_episode
    from wipmj.robot import geometry, model, plants

    toml, log, live, replayed = tmp_path / "push.toml", tmp_path / "r.mcap", tmp_path / "l.rrd", tmp_path / "r.rrd"
    toml.write_text(PUSH_EARLY)
    sc = scenario.load(str(toml))
    plant = plants.make_plant("mujoco", None, sc)
    ctrl = catalog.make_controller("backstepping", plant.params, sc.controller)
    mj = model.load_model()
    rec = rerun_view.open_stream(f"wipmj/{sc.name}", rrd=str(live))
    detector = events.EventDetector(timeline.build(sc, plant.dt), plant.dt)
    sink = rerun_view.RerunSink(rec, geometry.robot_shapes(mj), geometry.wheel_offsets(mj), ctrl.state_names,
                                plant.dt, true_estimates(ctrl), events=detector)  # fmt: skip
    sinks = [*episode_sinks(None, plant, ctrl, sc, mcap_path=log), sink]
    ep = run_episode(plant, ctrl, sc, sinks=sinks)
    for s in sinks:
        s.close(metrics.summarize(ep))
    rec.disconnect()

    texts = [(t, r["TextLog:text"][0], r["TextLog:level"][0]) for t, r in _entity_rows(live, "/events")]
    assert texts[0] == (0.3, "push 100 N along the heading for 0.1 s", "INFO"), texts
    marks = [(t, r["Scalars:scalars"]) for t, r in _entity_rows(live, "/plots/tilt/events")]
    assert marks[0] == (0.3, [0.0]) and len(marks) == len(texts)

    if "/events" not in mcaplog.read_log(log, topics=set()).counts:
        pytest.skip("the MCAP log has no /events channel (yet): the replay side is untested")
    assert main(["replay", str(log), "--rrd", str(replayed)]) == 0
    assert_same_recordings(live, replayed)
    assert [x[1] for x in texts] == [r["TextLog:text"][0] for _, r in _entity_rows(replayed, "/events")]


def test_a_replay_logs_an_events_message_as_the_live_run_does(tmp_path):
    # A /events message as the decoder hands it (foxglove.Log; google.protobuf.Timestamp), through
    # the function the replay calls: the same TextLog as the live run's Event.
    from wipmj.loop import events

    msg = {"timestamp": {"seconds": 8, "nanos": 0}, "level": 4, "name": "wipmj/fell", "message": "fell (tilt 80 deg)"}
    out = tmp_path / "e.rrd"
    rec = rr.RecordingStream("wipmj_events")
    rec.save(str(out))
    from wipmj.logs import rerun_view

    rerun_view.log_events(rec, [events.from_log(msg)])
    rec.disconnect()
    [(t, row)] = _entity_rows(out, "/events")
    assert (t, row["TextLog:text"], row["TextLog:level"]) == (8.0, ["fell (tilt 80 deg)"], ["ERROR"])
