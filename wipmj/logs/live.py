"""An episode live to Foxglove-family viewers: a small server of Foxglove's WebSocket protocol
(https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md) on `websockets`.

Our own, not foxglove-sdk's server, because that one (0.30) accepts only subprotocol foxglove.sdk.v1
(Foxglove Studio 1.48 and older Lichtblick offer foxglove.websocket.v1 and get HTTP 400), drops the
oldest messages of a client whose 1024-message queue fills without telling anyone (a full-rate
block is ~2000), and sends a message logged before a client subscribes to nobody (../shared/VIEWER-NOTES.md).
Here:
- messages go out a row at a time (every channel's message of one instant), in time order, each row
  released at its simulated time on the server's clock and preceded by a `time` message, so a viewer
  stamps it with simulated time (capability "time") instead of its arrival;
- a client's queue holds BACKLOG_S of rows; a client that falls further behind loses its oldest
  rows, that client only, is told so (a status warning), and stderr says so once; the run and its
  MCAP never wait for a client;
- latched channels (the robot's /scene, the /path so far) reach each client when it subscribes.
"""

from __future__ import annotations

import asyncio
import base64
import collections
import errno
import json
import os
import struct
import sys
import threading
import time
from dataclasses import dataclass

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
BACKLOG_S = 4.0  # simulated seconds of rows a client's queue holds before its oldest are dropped
DRAIN_S = 2.0  # at the end, how long past the last row's time a client still gets to take what is queued
_DATA = struct.Struct("<BIQ")  # opcode 0x01 message data: subscription id, log time [ns]; then the payload
_TIME = struct.Struct("<BQ")  # opcode 0x02 time [ns]
_WARNING = 1  # status levels: 0 info, 1 warning, 2 error


class LiveError(ValueError):
    """The server cannot start (port in use, unknown host): one line, exit 2."""


@dataclass(frozen=True)
class LiveChannel:
    id: int
    topic: str
    schema_name: str
    schema: bytes  # a protobuf FileDescriptorSet
    latched: bool = False  # every message kept and sent to each client when it subscribes

    def advertisement(self) -> dict:
        return {"id": self.id, "topic": self.topic, "encoding": "protobuf", "schemaName": self.schema_name,
                "schema": base64.b64encode(self.schema).decode(), "schemaEncoding": "protobuf"}  # fmt: skip


class _Client:
    def __init__(self, ws, max_rows: int):
        self.ws, self.max_rows = ws, max_rows
        self.name = "%s:%s" % ws.remote_address[:2] if ws.remote_address else "a client"
        self.subs: dict[int, int] = {}  # channel id -> the client's subscription id
        self.rows: collections.deque = collections.deque()  # (t_ns, clock, ((channel id, payload), ...))
        self.first: collections.deque = collections.deque()  # frames that go before any row (status, latched)
        self.wake = asyncio.Event()
        self.dropped = 0  # messages of subscribed channels dropped

    def frames(self, t_ns: int, messages) -> list[bytes]:
        return [
            _DATA.pack(1, sub, t_ns) + payload for cid, payload in messages if (sub := self.subs.get(cid)) is not None
        ]


class LiveServer:
    """Serve channels live on host:port (port 0: any free one, then see .port). publish() and
    latch() are called from any thread and never block."""

    def __init__(self, host: str, port: int, channels: list[LiveChannel], *, rows_per_s: float, start_ns: int = 0):
        self.channels = {c.id: c for c in channels}
        self.start_ns = start_ns
        self.max_rows = max(1, int(BACKLOG_S * rows_per_s))
        self.clients: set[_Client] = set()
        self._latched: dict[int, list[tuple[int, bytes]]] = {c.id: [] for c in channels if c.latched}
        self._ahead: collections.deque = collections.deque()  # rows published and not yet due: a new client's start
        self._wall0: float | None = None  # the server clock: wall time of simulated time 0
        self._last_ns = 0
        self._told: set[str] = set()
        self._loop = asyncio.new_event_loop()
        started = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(host, port, started), name="wipmj-live", daemon=True)
        self._thread.start()
        started.wait()
        if isinstance(self._server, BaseException):
            raise LiveError(f"cannot serve Foxglove on {host}:{port}: {_reason(self._server)}")
        self.port = self._server.sockets[0].getsockname()[1]

    # --- the caller's side (the log writer's thread) -------------------------------------------

    def publish(self, rows: list, clock: bool = True) -> None:
        """Rows (t_ns, ((channel id, payload), ...)) in time order, released at their times; clock=False
        for rows whose time has passed (the end's events): sent at once, without moving the clock."""
        if rows:
            self._loop.call_soon_threadsafe(self._enqueue, [(t, clock, m) for t, m in rows])

    def latch(self, channel_id: int, t_ns: int, payload: bytes) -> None:
        """A message of a latched channel: sent now to its subscribers and to every later one."""
        self._loop.call_soon_threadsafe(self._add_latched, channel_id, t_ns, payload)

    def stop(self) -> None:
        """Let every client take what is queued (up to DRAIN_S past the last row), then close."""
        if self._thread.is_alive():
            asyncio.run_coroutine_threadsafe(self._stop(), self._loop).result()
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join()
        for c in self.clients:
            if c.dropped:
                sys.stderr.write(f"wipmj: live client {c.name} missed {c.dropped} messages (it did not keep up)\n")

    # --- the server's thread ---------------------------------------------------------------------

    def _run(self, host, port, started) -> None:
        from websockets.asyncio.server import serve

        asyncio.set_event_loop(self._loop)

        async def start():
            try:
                self._server = await serve(self._serve_client, host, port, subprotocols=list(SUBPROTOCOLS),
                                           compression=None, server_header=None, close_timeout=1)  # fmt: skip
            except OSError as exc:
                self._server = exc
            started.set()

        self._loop.run_until_complete(start())
        if not isinstance(self._server, BaseException):
            self._loop.run_forever()

    def _due(self, t_ns: int) -> float:
        return self._wall0 + (t_ns - self.start_ns) * 1e-9

    def _enqueue(self, rows) -> None:
        if self._wall0 is None:
            self._wall0 = time.monotonic() - (rows[0][0] - self.start_ns) * 1e-9
        now = time.monotonic()
        while self._ahead and self._due(self._ahead[0][0]) < now:
            self._ahead.popleft()
        self._ahead.extend(r for r in rows if r[1])
        self._last_ns = max(self._last_ns, rows[-1][0])
        for c in self.clients:
            c.rows.extend(rows)
            while len(c.rows) > c.max_rows:
                self._drop(c, c.rows.popleft())
            c.wake.set()

    def _drop(self, c: _Client, row) -> None:
        c.dropped += sum(cid in c.subs for cid, _ in row[2])
        if c.dropped and c.name not in self._told:
            self._told.add(c.name)
            why = (f"wipmj: live client {c.name} is more than {BACKLOG_S:g} s behind: its oldest messages are "
                   f"dropped (this client only; the run and its log go on)")  # fmt: skip
            sys.stderr.write(why + "\n")
            status = {"op": "status", "level": _WARNING, "message": why.removeprefix("wipmj: "), "id": "dropped"}
            c.first.append(json.dumps(status))

    def _add_latched(self, cid: int, t_ns: int, payload: bytes) -> None:
        self._latched[cid].append((t_ns, payload))
        for c in self.clients:
            if cid in c.subs:
                c.first.extend(c.frames(t_ns, ((cid, payload),)))
                c.wake.set()

    async def _serve_client(self, ws) -> None:
        c = _Client(ws, self.max_rows)
        info = {"op": "serverInfo", "name": "wipmj", "capabilities": ["time"], "supportedEncodings": [],
                "metadata": {}, "sessionId": f"wipmj-{os.getpid()}"}  # fmt: skip
        await ws.send(json.dumps(info))
        await ws.send(
            json.dumps({"op": "advertise", "channels": [ch.advertisement() for ch in self.channels.values()]})
        )
        if self._wall0 is not None:
            now = time.monotonic()
            c.rows.extend(r for r in self._ahead if self._due(r[0]) >= now)
        self.clients.add(c)
        sender = asyncio.ensure_future(self._send(c))
        try:
            async for text in ws:
                if isinstance(text, str):
                    self._request(c, text)
        except Exception:  # noqa: BLE001 - a client that goes away mid-frame is gone, nothing more
            pass
        finally:
            sender.cancel()

    def _request(self, c: _Client, text: str) -> None:
        try:
            msg = json.loads(text)
            if msg.get("op") == "subscribe":
                for s in msg["subscriptions"]:
                    cid, sub = int(s["channelId"]), int(s["id"])
                    if cid in self.channels:
                        c.subs[cid] = sub
                        for t_ns, payload in self._latched.get(cid, ()):
                            c.first.append(_DATA.pack(1, sub, t_ns) + payload)
            elif msg.get("op") == "unsubscribe":
                gone = set(msg["subscriptionIds"])
                c.subs = {cid: sub for cid, sub in c.subs.items() if sub not in gone}
        except (ValueError, KeyError, TypeError, AttributeError):
            return  # not a request of the protocol's: ignored, as the protocol's servers do
        c.wake.set()

    async def _send(self, c: _Client) -> None:
        ws = c.ws
        try:
            while True:
                while c.first:
                    await ws.send(c.first.popleft())
                if not c.rows:
                    c.wake.clear()
                    await c.wake.wait()
                    continue
                t_ns, clock, messages = c.rows[0]
                if clock and (wait := self._due(t_ns) - time.monotonic()) > 0:
                    c.wake.clear()
                    try:  # until the row is due, or something to go first arrives
                        await asyncio.wait_for(c.wake.wait(), max(wait, 0.002))
                    except TimeoutError:
                        pass
                    continue
                c.rows.popleft()
                if clock:
                    await ws.send(_TIME.pack(2, t_ns))
                for frame in c.frames(t_ns, messages):
                    await ws.send(frame)
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - the connection closed: the handler ends it
            return

    async def _stop(self) -> None:
        deadline = time.monotonic() + DRAIN_S + max(0.0, self._due(self._last_ns) - time.monotonic()) if (
            self._wall0 is not None) else time.monotonic()  # fmt: skip
        while any(c.rows or c.first for c in self.clients) and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        for c in self.clients:
            if c.rows or c.first:  # still behind: no closing handshake it would not read either
                c.ws.transport.abort()
        self._server.close()
        await self._server.wait_closed()


def _reason(exc: OSError) -> str:
    if exc.errno == errno.EADDRINUSE:
        return "address already in use (another --foxglove-port, or 0 for any free port)"
    return os.strerror(exc.errno) if exc.errno else str(exc).splitlines()[0]
