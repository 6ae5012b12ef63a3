"""`wipmj run --foxglove`: a real WebSocket client (Foxglove's protocol, subprotocol foxglove.sdk.v1)
subscribes on loopback and decodes what it receives with the schemas the server advertises."""

import base64
import contextlib
import json
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

websockets = pytest.importorskip("websockets.sync.client")
from websockets.exceptions import ConnectionClosed  # noqa: E402


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a socket listening on `port` (Linux /proc/net/tcp, state 0A = LISTEN)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            out.add(".".join(str(b) for b in reversed(bytes.fromhex(addr))))
    return out


def decoder(schema_b64: str, name: str):
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_a_client_receives_the_run_live_on_loopback_only(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "wipmj", "run", "paper", "--duration", "3", "--foxglove", "--foxglove-port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = re.search(r"ws://\S+", proc.stdout.readline()).group(0)
        port = int(url.rsplit(":", 1)[1])
        assert listening_addresses(port) == {"127.0.0.1"}  # nothing listens beyond this machine
        received: dict[str, list] = {"/truth": [], "/tf": []}
        with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10, close_timeout=1) as ws:
            channels = {}
            deadline = time.time() + 20
            while len(channels) < 2 and time.time() < deadline:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                    for ch in json.loads(msg)["channels"]:
                        if ch["topic"] in received:
                            channels[ch["id"]] = ch
            assert {ch["topic"] for ch in channels.values()} == {"/truth", "/tf"}
            subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels)]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            by_sub = {s["id"]: channels[s["channelId"]] for s in subs}
            classes = {s["id"]: decoder(by_sub[s["id"]]["schema"], by_sub[s["id"]]["schemaName"]) for s in subs}
            while min(len(v) for v in received.values()) < 200 and time.time() < deadline:
                msg = ws.recv(timeout=10)
                if isinstance(msg, bytes) and msg[0] == 0x01:  # message data: op, subscription, log time, payload
                    sub, log_time = struct.unpack_from("<IQ", msg, 1)
                    received[by_sub[sub]["topic"]].append((log_time, classes[sub].FromString(msg[13:])))
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err  # 3 s: the paper's law converges by 1.55 s
    truth = received["/truth"]
    assert len(truth) >= 200 and len(received["/tf"]) >= 200
    t = np.array([m.t for _, m in truth])
    assert np.all(np.diff(t) > 0) and [lt for lt, _ in truth] == [round(v * 1e9) for v in t]
    assert all(abs(np.degrees(m.zeta[2])) <= 10.0 + 1e-9 for _, m in truth)  # tilt from 10 deg towards 0
    assert {tr.child_frame_id for _, m in received["/tf"] for tr in m.transforms} == {
        "pendulum",
        "wheel_left",
        "wheel_right",
    }


def test_a_port_in_use_is_one_line_and_exit_2():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "wipmj",
                "run",
                "paper",
                "--duration",
                "1",
                "--foxglove",
                "--foxglove-port",
                str(port),
            ],
            capture_output=True,
            text=True,
        )
    assert r.returncode == 2
    reason = "address already in use (another --foxglove-port, or 0 for any free port)"
    assert r.stderr.strip() == f"wipmj run: error: cannot serve Foxglove on 127.0.0.1:{port}: {reason}"


def _advertised(ws) -> dict[int, str]:
    """channel id -> topic, from the server's advertise message."""
    while True:
        msg = ws.recv(timeout=10)
        if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
            return {ch["id"]: ch["topic"] for ch in json.loads(msg)["channels"]}


def _subscribe_all(ws, channels: dict[int, str]) -> dict[int, str]:
    subs = {100 + i: topic for i, (cid, topic) in enumerate(channels.items())}
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 100 + i, "channelId": c} for i, c in
                                                             enumerate(channels)]}))  # fmt: skip
    return subs


@pytest.mark.parametrize("seconds", [8])  # 20 s ran too (issue 27's note) and told nothing more: CI time
def test_live_at_the_full_rate_loses_nothing_and_serves_late_and_old_clients(tmp_path, seconds):
    """Three clients of one full-rate run: one reads everything (it must get every message the MCAP
    of the same run holds, in time order, after clock messages); one connects 5 s in offering only
    the older subprotocol and must still get /scene; one subscribes and never reads (only it loses
    messages, it is told, and stderr says so once)."""
    import socket
    import threading

    mcap = tmp_path / "live.mcap"
    argv = ["run", "paper", "--duration", str(seconds), "--foxglove", "--foxglove-port", "0", "--mcap", str(mcap)]
    proc = subprocess.Popen([sys.executable, "-m", "wipmj", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    late: dict = {}

    def late_client(url):
        time.sleep(5)
        with websockets.connect(url, subprotocols=["foxglove.websocket.v1"], open_timeout=10, close_timeout=1) as ws:
            late["subprotocol"] = ws.subprotocol
            scene = next(cid for cid, topic in _advertised(ws).items() if topic == "/scene")
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": scene}]}))
            while "scene" not in late:
                msg = ws.recv(timeout=10)
                if isinstance(msg, bytes) and msg[0] == 0x01:
                    late["scene"] = struct.unpack_from("<I", msg, 1)[0]

    stack = contextlib.ExitStack()
    try:
        url = re.search(r"ws://\S+", proc.stdout.readline()).group(0)
        host, port = url.removeprefix("ws://").rsplit(":", 1)
        stuck = socket.socket()
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # its queue fills within seconds
        stuck.connect((host, int(port)))
        never_reads = stack.enter_context(
            websockets.connect(url, sock=stuck, subprotocols=["foxglove.sdk.v1"], open_timeout=10, close_timeout=1)
        )
        _subscribe_all(never_reads, _advertised(never_reads))
        thread = threading.Thread(target=late_client, args=(url,), daemon=True)
        thread.start()
        got: dict[str, list[int]] = {}
        clock, behind = [], 0
        with websockets.connect(
            url, subprotocols=["foxglove.sdk.v1"], open_timeout=10, max_size=None, close_timeout=1
        ) as ws:
            subs = _subscribe_all(ws, _advertised(ws))
            try:
                while True:
                    msg = ws.recv(timeout=30)
                    if isinstance(msg, bytes) and msg[0] == 0x02:
                        clock.append(struct.unpack_from("<Q", msg, 1)[0])
                    elif isinstance(msg, bytes) and msg[0] == 0x01:
                        sub, log_time = struct.unpack_from("<IQ", msg, 1)
                        got.setdefault(subs[sub], []).append(log_time)
                        # rows come after the clock message of their time (the robot and end events: at once)
                        behind += subs[sub] not in ("/scene", "/events") and (not clock or log_time > clock[-1])
            except ConnectionClosed:
                pass
        thread.join(timeout=30)
    finally:
        out, err = proc.communicate(timeout=60)
        stack.close()
    assert proc.returncode == 0, err
    from wipmj.logs.mcaplog import read_log

    logged = read_log(mcap).counts
    assert {t: len(v) for t, v in got.items()} == logged  # every message of every channel
    assert logged["/truth"] == seconds * 1000  # full rate: 1 kHz
    assert all(v == sorted(v) for t, v in got.items() if t != "/events")  # each channel in time order
    assert clock == sorted(clock) and behind == 0  # a clock message before the data it stamps
    assert late == {"subprotocol": "foxglove.websocket.v1", "scene": 7}
    dropped = [line for line in err.splitlines() if "oldest messages are dropped" in line]
    assert len(dropped) == 1 and "this client only" in dropped[0]
    assert re.search(r"missed \d+ messages", err)
