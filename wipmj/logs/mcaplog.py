"""Episodes as self-contained MCAP files, and the same channels live over Foxglove's WebSocket.

Every channel is protobuf: the robot's pose as the official foxglove.FrameTransforms and
foxglove.SceneUpdate, our own channels (wipmj.Truth, ...) with schemas built from the field tables
below, so a viewer decodes and plots every field by name. The scenario and the MJCF are attachments,
the run's settings and summary are metadata. Messages are encoded a whole runner block at a time
from the recorded arrays (wipmj/logs/protowire.py) and written by our MCAP writer
(wipmj/logs/mcapfile.py); the same messages go to our WebSocket server when streaming live
(wipmj/logs/live.py, docs/logging.md).

A chunk ends every CHUNK_ROWS logged steps, so a run killed mid-way leaves a file readable up to
its last complete chunk. Reading uses mcap's streaming reader, which recovers
everything before a cut, and decodes both protobuf and the JSON channels of older logs.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import io
import json
import platform
import queue
import re
import struct
import subprocess
import threading
import time
import zlib
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

import wipmj
from wipmj.logs.live import LiveChannel, LiveServer
from wipmj.logs.mcapfile import McapFile, message_records, record_starts
from wipmj.logs.protowire import Encoder, Field, file_descriptor_set, message_class
from wipmj.output import OutputError, check_replaceable, writing

MAGIC = b"\x89MCAP0\r\n"
# A chunk ends once it holds this many logged steps (whole runner blocks): 0.25 s of simulated time
# at the full rate, 25 s at 10 Hz. A kill loses at most the chunk being filled; the writer keeps one
# index entry per chunk in memory until the file ends, so chunks this size keep a day-long log's
# index small.
CHUNK_ROWS = 250
_NO_SATURATION = (np.zeros((0, 2)), np.zeros((0, 2)))  # a block without a saturated step
PATH_SPACING_S = 0.02  # the axle's path on /path: a point every this long (and at each block's end)
LATCHED = ("/scene", "/path")  # live: every message of these reaches each client when it subscribes
QUEUE = 2  # blocks handed to the writer thread and not yet written
FORMAT = "2"  # 1: JSON channels, one foxglove.FrameTransform per frame (wipmj 0.1); 2: protobuf


class LogError(ValueError):
    """A file that is not a readable wipmj MCAP log."""


def _doubles(name: str, number: int) -> Field:
    return Field(name, number, "doubles")


_T = Field("t", 1, "double")  # simulation time [s]; units of every field: docs/logging.md
# Our channels: topic -> (message name in package wipmj, fields). /adaptation's fields depend on
# the controller (one named field per estimate): _adaptation_fields.
OURS: dict[str, tuple[str, tuple[Field, ...]]] = {
    "/truth": ("Truth", (_T, _doubles("zeta", 2), _doubles("zeta_dot", 3), _doubles("qpos", 4), _doubles("qvel", 5))),
    "/estimate": ("Estimate", (_T, _doubles("zeta", 2), _doubles("zeta_dot", 3), _doubles("error", 4))),
    "/reference": ("Reference", (_T, _doubles("theta_d", 2), _doubles("alpha_d", 3))),
    "/control": (
        "Control",
        (_T, *(Field(n, i, "double") for i, n in enumerate(("tau1", "tau2", "tau_l", "tau_r"), 2)))
        + (Field("saturated_l", 6, "bool"), Field("saturated_r", 7, "bool")),
    ),
    "/sensors": (
        "Sensors",
        (_T, *(_doubles(n, i) for i, n in enumerate(("gyro", "quat", "enc_pos", "enc_vel", "accel"), 2))),
    ),
    "/contact": ("Contact", (_T, Field("normal_force_l", 2, "double"), Field("normal_force_r", 3, "double"))),
}
ANALYTIC_ONLY_MISSING = ("/contact",)  # the analytic plants model no contact: the channel is left out there


def field_name(name: str) -> str:
    """A protobuf field name for an estimate's name (letters, digits, _; not starting with a digit)."""
    out = re.sub(r"\W", "_", name, flags=re.ASCII)
    return out if re.match(r"[A-Za-z_]", out) else f"_{out}"


def _adaptation_fields(names) -> tuple[Field, ...]:
    """/adaptation with the controller's estimates as named fields (a viewer plots each by name)."""
    seen: set[str] = set()
    est = []
    for i, n in enumerate(names, 1):
        f = field_name(n)
        while f in seen:
            f += "_"
        seen.add(f)
        est.append(Field(f, i, "double"))
    return (
        _T,
        Field("estimates", 2, "message", fields=tuple(est), type_name="Estimates"),
        Field("lyapunov", 3, "double"),
    )


def _tf_fields(child: str, parent: str) -> Field:
    """One foxglove.FrameTransform, an entry of foxglove.FrameTransforms' repeated field 1 (field
    numbers of the official schema; the tests check the bytes against foxglove-sdk's encoder). It is
    named after its child frame: the name only picks its columns."""
    xyz = tuple(Field(c, i, "double") for i, c in enumerate("xyz", 1))
    return Field(
        child,
        1,
        "message",
        fields=(
            Field("timestamp", 1, "message", fields=(Field("sec", 1, "uint"), Field("nsec", 2, "uint"))),
            Field("parent_frame_id", 2, "string", value=parent),
            Field("child_frame_id", 3, "string", value=child),
            Field("translation", 4, "message", fields=xyz),
            Field("rotation", 5, "message", fields=(*xyz, Field("w", 4, "double"))),
        ),
    )


@functools.cache
def git_commit() -> str:
    """The checkout's commit ("" outside a git checkout), asked once per process: the code running
    is the code this process loaded (and each log's header asked it anew: a fork and exec per episode)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, cwd=Path(__file__).resolve().parent
        )
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


class _File:
    """The log file as foxglove-sdk's writer sees it. The first failed write (ENOSPC, EROFS, ...) is
    kept here, to be raised by the sink (raised into the writer, it became one 'error logging message'
    line per message logged after it); from then on the file is dead: writes are dropped, the bytes on
    disk stay as they are, readable up to the last whole chunk."""

    def __init__(self, path: Path):
        check_replaceable(path)
        self.f = open(path, "wb")
        self.error: OSError | None = None
        self.dead = False
        self.pos = self.end = 0  # kept here, so a dead file still tells the writer consistent positions

    def _guard(self, fn, *args):
        if not self.dead:
            try:
                fn(*args)
            except OSError as exc:
                self.error, self.dead = exc, True

    def write(self, b):
        self._guard(self.f.write, b)
        self.pos += len(b)
        self.end = max(self.end, self.pos)
        return len(b)

    def seek(self, offset, whence=0):
        self._guard(self.f.seek, offset, whence)
        self.pos = offset + (0, self.pos, self.end)[whence]
        return self.pos

    def tell(self):
        return self.pos

    def flush(self):
        self._guard(self.f.flush)

    def check(self) -> None:
        """Raise the write error, if a write failed."""
        if self.error is not None:
            raise self.error

    def kill(self) -> None:
        self.dead = True
        try:
            self.f.close()
        except OSError:
            pass


class FoxgloveSink:
    """A runner sink writing one episode's channels to an MCAP file (path) and/or serving them live
    on a Foxglove WebSocket server (serve=(host, port)), paced to real time so a viewer sees the run
    as it happens."""

    def __init__(
        self,
        path: str | Path | None,
        *,
        dt: float,
        scenario_text: str,
        model_xml: str,
        shapes,
        wheel_offsets,
        estimate_names,
        meta: dict,
        true_estimates=None,
        log_every: int,
        serve: tuple[str, int] | None = None,
        events=None,
        start_ns: int = 0,
    ):
        self.path = Path(path) if path is not None else None
        self.dt = dt
        self.log_every = max(1, int(log_every))
        self.estimate_names = list(estimate_names)
        self.wheel_offsets = dict(wheel_offsets)
        self.start_ns = int(start_ns)  # log times are this + simulated time (0, or a wall-clock start)
        self._events = events  # wipmj.loop.events.EventDetector, or None: no /events
        self._path_every = self.log_every * max(1, round(PATH_SPACING_S / (dt * self.log_every)))
        self._path_last = None  # the last point of the path so far
        self._path_blocks = 0
        self.server = None
        self.live = serve is not None  # the runner's block length (runner.FILE_BLOCK_S for a file alone)
        self._file = self._writer = None  # the file (_File) and its MCAP writer (mcapfile.McapFile)
        self._closed = False
        self._wall0 = None
        self._unflushed = 0
        self._queue: queue.Queue = queue.Queue(QUEUE)
        self._thread_error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name="wipmj-log-writer", daemon=True)
        self._thread.start()
        with self._failing():
            if self.path is not None:
                self._open_file(meta, true_estimates, scenario_text, model_xml)
            self._open_channels(meta.get("plant") == "mujoco")
            if serve is not None:
                self._serve(*serve)
            self._scene(shapes)
            if self._file is not None:
                self._file.check()

    # --- set-up --------------------------------------------------------------------------------

    def _open_file(self, meta, true_estimates, scenario_text, model_xml) -> None:
        import mujoco

        self._file = _File(self.path)
        self._writer = McapFile(self._file, library=f"wipmj/{wipmj.__version__}")
        self.meta = {
            "wipmj": wipmj.__version__,
            "log_format": FORMAT,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
            "git_commit": git_commit(),
            "dt_s": repr(self.dt),
            "log_every": str(self.log_every),
            "start_time_ns": str(self.start_ns),
            "estimate_names": json.dumps(self.estimate_names),
            "true_estimates": json.dumps(list(true_estimates or [])),
            **{k: str(v) for k, v in meta.items()},
        }
        self._writer.metadata("wipmj", self.meta)
        now = time.time_ns()
        self._writer.attach("scenario.toml", "application/toml", scenario_text.encode(), log_time=now, create_time=now)
        self._writer.attach("model.xml", "application/xml", model_xml.encode(), log_time=now, create_time=now)

    def _open_channels(self, contact: bool) -> None:
        import foxglove
        from foxglove.messages import FrameTransforms, Log, SceneUpdate

        tables = dict(OURS)
        if not contact:
            for topic in ANALYTIC_ONLY_MISSING:
                tables.pop(topic)
        tables["/adaptation"] = ("Adaptation", _adaptation_fields(self.estimate_names))
        self._fields, self._schemas = {}, {}
        self._encoder = None  # made from the first block's column widths
        for topic, (name, fields) in tables.items():
            self._fields[topic] = fields
            self._schemas[topic] = foxglove.Schema(
                name=f"wipmj.{name}", encoding="protobuf", data=file_descriptor_set("wipmj", name, fields)
            )
        frames = [("pendulum", "world"), *((w, "pendulum") for w in self.wheel_offsets)]
        self._fields["/tf"] = tuple(_tf_fields(child, parent) for child, parent in frames)
        self._schemas["/tf"] = FrameTransforms.get_schema()
        # not from the block matrix: the robot once, the path a segment per block, the events as they come
        extra = {"/scene": SceneUpdate, "/path": SceneUpdate} | ({"/events": Log} if self._events else {})
        self._schemas.update((topic, cls.get_schema()) for topic, cls in extra.items())
        # the channels' ids, in the file and on the live server alike
        self._ids = {topic: i for i, topic in enumerate(self._schemas, 1)}
        if self._writer is not None:
            for topic, schema in self._schemas.items():
                sid = self._writer.schema(schema.name, schema.encoding, bytes(schema.data))
                cid = self._writer.channel(topic, "protobuf", sid)
                assert cid == self._ids[topic]

    def _serve(self, host: str, port: int) -> None:
        channels = [
            LiveChannel(self._ids[t], t, s.name, bytes(s.data), latched=t in LATCHED) for t, s in self._schemas.items()
        ]
        self.server = LiveServer(host, port, channels, rows_per_s=1.0 / (self.dt * self.log_every),
                                 start_ns=self.start_ns)  # fmt: skip

    def _scene(self, shapes) -> None:
        """The robot's primitives once, each locked to its body's frame: /tf moves them."""
        from foxglove.messages import (
            Color,
            CubePrimitive,
            CylinderPrimitive,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            Vector3,
        )

        entities = []
        for i, s in enumerate(shapes):
            w, x, y, z = (float(v) for v in s.quat_wxyz)
            pose = Pose(
                position=Vector3(**dict(zip("xyz", map(float, s.pos)))), orientation=Quaternion(x=x, y=y, z=z, w=w)
            )
            color = Color(**dict(zip("rgba", map(float, s.rgba))))
            prim: dict = {}
            if s.kind == "box":
                size = Vector3(**dict(zip("xyz", (2 * float(v) for v in s.size))))
                prim["cubes"] = [CubePrimitive(pose=pose, size=size, color=color)]
            elif s.kind == "cylinder":
                d = 2 * float(s.size[0])
                size = Vector3(x=d, y=d, z=2 * float(s.size[1]))
                prim["cylinders"] = [CylinderPrimitive(pose=pose, size=size, bottom_scale=1, top_scale=1, color=color)]
            else:
                d = 2 * float(s.size[0])
                prim["spheres"] = [SpherePrimitive(pose=pose, size=Vector3(x=d, y=d, z=d), color=color)]
            entities.append(SceneEntity(frame_id=s.body, id=f"{s.body}/{i}", frame_locked=True, **prim))
        self._log_extra("/scene", self.start_ns, SceneUpdate(entities=entities).encode())

    def _log_extra(self, topic: str, t_ns: int, payload: bytes) -> None:
        """A message not from the block matrix: to the file, and to the live clients (latched or not)."""
        if self._writer is not None:
            self._writer.message(self._ids[topic], t_ns, payload)
        if self.server is not None:
            if topic in LATCHED:
                self.server.latch(self._ids[topic], t_ns, payload)
            else:
                self.server.publish([(t_ns, ((self._ids[topic], payload),))], clock=False)

    # --- per block -----------------------------------------------------------------------------

    def _failing(self):
        return _Failing(self)

    def block(self, rec: dict, start: int, stop: int) -> None:
        """Hand rows [start, stop) of the runner's arrays (every log_every-th step) to the writer
        thread, which encodes them and ends the chunk while the next block is simulated. A failed
        write (disk full) is an OutputError naming the file, here or at close(); the file stays
        readable up to its last chunk."""
        with self._failing():
            if self._thread_error is not None:
                raise self._thread_error
            item = self._block(rec, start, stop)
            # copies of what the events and the path need (the runner reuses its arrays): both are
            # made on the writer thread, off the simulation's critical path
            n = stop - start
            saturated = rec["saturated"][:n]
            wheels = (saturated.copy(), rec["tau_wheels"][:n].copy()) if saturated.any() else _NO_SATURATION
            path = self._path_points(rec, start, stop)
            self._queue.put((item, (start, stop, wheels), path))  # at most QUEUE blocks wait: memory stays bounded
        if self.server is not None:
            self._pace(stop * self.dt)

    def _drain(self) -> None:
        """The writer thread: encode and write blocks until close(); after a failure, keep taking
        blocks (and drop them) so the runner never waits on a full queue."""
        while (item := self._queue.get()) is not None:
            if self._thread_error is None:
                try:
                    self._write(*item)
                except BaseException as exc:  # noqa: BLE001 - re-raised in the runner's thread
                    self._thread_error = exc

    def _write(self, item, block, path_points) -> None:
        """One block's messages, in log-time order: the rows of the block matrix across the channels
        (as a reader in file order wants a chunk), the block's events and its path segment among them."""
        start, stop, (saturated, tau_wheels) = block
        rec = {"saturated": saturated, "tau_wheels": tau_wheels}  # no rows: nothing saturated in the block
        events = self._events.block(rec, start, stop) if self._events is not None else []
        path = self._path(*path_points) if path_points is not None else None
        values, stamps = item if item is not None else (None, [])
        extras = sorted([(t_ns, "/events", msg) for t_ns, msg in map(self._event_message, events)]
                        + ([path] if path is not None else []), key=lambda x: x[0])  # fmt: skip
        raw, ends = self._encoder.encode_raw(values) if stamps else (None, None)  # once, for the file and live
        if self._writer is not None:
            self._write_file(raw, ends, stamps, extras)
        if self.server is not None:
            encoded = self._encoder.split(raw, ends) if stamps else {}
            ids = [self._ids[topic] for topic in encoded]
            rows = [(stamp, tuple(zip(ids, row))) for stamp, row in zip(stamps, zip(*encoded.values()))]
            more = [(t_ns, ((self._ids[topic], payload),)) for t_ns, topic, payload in extras]
            self.server.publish(list(heapq.merge(rows, more, key=lambda r: r[0])))
        if self._file is not None:
            self._file.check()

    def _write_file(self, raw, ends, stamps: list[int], extras: list) -> None:
        """The block's rows (protowire.Encoder.encode_raw's bytes and ends) to the MCAP file as runs of
        Message records, in log-time order: each row's messages in channel order, the extras (events, a
        path segment) before the first row not earlier than them; a chunk ends after every CHUNK_ROWS
        rows (so a cut file loses at most that many)."""
        n = len(stamps)
        k = 0
        if n:
            k = ends.shape[1]
            channels = np.tile(np.array([self._ids[t] for t in self._encoder.keys]), n)
            times = np.repeat(np.array(stamps, np.int64), k)
            records = message_records(raw, ends.ravel(), channels, times)
            starts = record_starts(ends.ravel())
        # what happens before row j: (j, 0, extra) puts an extra there, (j, 1, None) ends the chunk
        first_end = CHUNK_ROWS - self._unflushed
        actions = [(int(np.searchsorted(stamps, e[0], side="left")), 0, e) for e in extras]
        actions += [(j, 1, None) for j in range(first_end, n + 1, CHUNK_ROWS) if j > 0]
        done = 0  # rows written
        for j, ends_chunk, extra in sorted(actions, key=lambda a: a[:2]):
            if j > done:
                self._rows(records, starts, channels, times, done * k, j * k)
                done = j
            if ends_chunk:
                self._writer.flush()
                self._file.flush()  # the chunk is on disk: a kill from here on loses only later rows
            else:
                self._writer.message(self._ids[extra[1]], extra[0], extra[2])
        if n > done:
            self._rows(records, starts, channels, times, done * k, n * k)
        self._unflushed = (self._unflushed + n) % CHUNK_ROWS

    def _rows(self, records, starts, channels, times, a: int, b: int) -> None:
        """Messages a .. b-1 of the block's records to the file."""
        lo, hi = starts[a], (starts[b] if b < len(starts) else len(records))
        self._writer.add(records[lo:hi], starts[a:b] - lo, channels[a:b], times[a:b])

    def _event_message(self, event) -> tuple[int, bytes]:
        """(log time, the event as a foxglove.Log)."""
        t_ns = self._ns(event.t_s)
        return t_ns, _log_message(event, t_ns)

    def _ns(self, t_s: float) -> int:
        """The log time [ns] of simulated time t_s."""
        return self.start_ns + int(round(t_s * 1e9))

    def _path_points(self, rec: dict, start: int, stop: int):
        """(the last step, the axle's positions (k, 3)) of the block's path points, every PATH_SPACING_S
        and at its last logged step; None if it has none."""
        first = start + (-start) % self._path_every
        steps = list(range(first, stop, self._path_every))
        last_logged = stop - 1 - (stop - 1) % self.log_every
        if last_logged >= start and (not steps or steps[-1] != last_logged):
            steps.append(last_logged)
        if not steps:
            return None
        return steps[-1], rec["qpos"][np.array(steps) - start, :3]  # (fancy indexing copies)

    def _path(self, last_step: int, xyz: np.ndarray):
        """(log time, "/path", a foxglove.SceneUpdate of the block's segment of the axle's path): one
        line strip per block, joined to the last one (the viewer keeps them all)."""
        from foxglove.messages import Color, LinePrimitive, LinePrimitiveLineType, Point3, SceneEntity, SceneUpdate

        points = ([self._path_last] if self._path_last is not None else []) + [Point3(x=float(x), y=float(y),
                  z=float(z)) for x, y, z in xyz]  # fmt: skip
        self._path_last = points[-1]
        t_ns = self._ns(last_step * self.dt)
        line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.01, scale_invariant=False,
                             points=points, color=Color(r=0.9, g=0.4, b=0.1, a=1.0))  # fmt: skip
        self._path_blocks += 1
        entity = SceneEntity(timestamp=_stamp(t_ns), frame_id="world", id=f"path/{self._path_blocks}", lines=[line])
        return t_ns, "/path", SceneUpdate(entities=[entity]).encode()

    def _block(self, rec: dict, start: int, stop: int):
        """(values, log times in ns) of the block's logged rows: one matrix of every value, whose
        columns the encoder's plan indexes (made from the first block)."""
        first = start + (-start) % self.log_every
        sl = slice(first - start, stop - start, self.log_every)  # rec's row 0 is step start
        ns = np.arange(first, stop, self.log_every, dtype=np.int64) * int(round(self.dt * 1e9))
        n = len(ns)
        if n == 0:
            return None
        stamps = ns + self.start_ns
        truth, est = rec["truth"][sl], rec["estimate"][sl]
        half = rec["qpos"][sl][:, 7 : 7 + len(self.wheel_offsets)] / 2
        parts = {
            "t": ns[:, None] / 1e9,
            "sec": stamps[:, None] // 1_000_000_000,
            "nsec": stamps[:, None] % 1_000_000_000,
            "truth": truth,
            "estimate": est,
            "error": est - truth,
            **{k: rec[k][sl] for k in ("reference", "qpos", "qvel", "tau_generalized", "tau_wheels", "estimates")},
            "saturated": rec["saturated"][sl] > 0.5,
            "lyapunov": rec["lyapunov"][sl][:, None],
            "sensors": rec["sensors"][sl],
            "normal_forces": rec["normal_forces"][sl],
            "wheel_offsets": np.ravel(list(self.wheel_offsets.values())),  # the same in every row
            # (x, y, z, w) of each wheel's rotation by its angle about the axle, the body's y axis
            "wheel_quats": np.stack([0 * half, np.sin(half), 0 * half, np.cos(half)], axis=2).reshape(n, -1),
        }
        if self._encoder is None:
            layout = _layout({k: np.broadcast_to(v, (n, *np.shape(v))) if k == "wheel_offsets" else v
                              for k, v in parts.items()})  # fmt: skip
            self._encoder = Encoder(self._messages(layout))
            ends = np.cumsum([len(c) for c in layout.values()])
            self._columns = [slice(int(e) - len(c), int(e)) for c, e in zip(layout.values(), ends)]
        # every part into its columns of one matrix (one pass, no per-part reshape and concatenate)
        matrix = np.empty((n, self._columns[-1].stop))
        for cols, v in zip(self._columns, parts.values()):
            matrix[:, cols] = v.reshape(n, -1) if v.ndim > 1 else v
        return matrix, stamps.tolist()

    def _messages(self, c: dict) -> dict:
        """Each topic's fields and the columns of the block matrix its values are in (c: _layout)."""
        truth, est, q = c["truth"], c["estimate"], c["qpos"]
        ref, tg, tw, sat, y = c["reference"], c["tau_generalized"], c["tau_wheels"], c["saturated"], c["sensors"]
        t, nf = c["t"], c["normal_forces"]
        names = [f.name for f in self._fields["/adaptation"][1].fields]
        columns = {
            "/truth": {"t": t, "zeta": truth[:3], "zeta_dot": truth[3:], "qpos": q, "qvel": c["qvel"]},
            "/estimate": {"t": t, "zeta": est[:3], "zeta_dot": est[3:], "error": c["error"]},
            "/reference": {"t": t, "theta_d": ref[:3], "alpha_d": ref[3:]},
            "/control": {"t": t, "tau1": tg[0], "tau2": tg[1], "tau_l": tw[0], "tau_r": tw[1]}
            | {"saturated_l": sat[0], "saturated_r": sat[1]},
            "/adaptation": {"t": t, "estimates": dict(zip(names, c["estimates"])), "lyapunov": c["lyapunov"]},
            "/sensors": {"t": t, **{k: y[a:b] for k, a, b in _SENSOR_SLICES}},
            "/contact": {"t": t, "normal_force_l": nf[0], "normal_force_r": nf[1]},
        }
        stamp = {"sec": c["sec"], "nsec": c["nsec"]}
        tf = {
            "pendulum": {
                "timestamp": stamp,
                "translation": dict(zip("xyz", q[:3])),
                "rotation": dict(zip("xyzw", q[[4, 5, 6, 3]])),
            }
        }
        for j, wheel in enumerate(self.wheel_offsets):
            offset, quat = c["wheel_offsets"][3 * j : 3 * j + 3], c["wheel_quats"][4 * j : 4 * j + 4]
            tf[wheel] = {
                "timestamp": stamp,
                "translation": dict(zip("xyz", offset)),
                "rotation": dict(zip("xyzw", quat)),
            }
        columns["/tf"] = tf
        return {topic: (fields, columns[topic]) for topic, fields in self._fields.items()}

    def _pace(self, t_sim: float) -> None:
        """Live: wait until the wall clock has caught up with the simulated time."""
        if self._wall0 is None:
            self._wall0 = time.perf_counter() - t_sim
        ahead = t_sim - (time.perf_counter() - self._wall0)
        if ahead > 0:
            time.sleep(ahead)

    def _end_events(self, summary) -> None:
        """Convergence and the end, known only now: in a chunk of their own (the last chunk's rows
        are later than a convergence), and live without moving the viewers' clock back."""
        ends = self._events.close(summary) if self._events is not None and summary is not None else []
        if not ends:
            return
        if self._writer is not None:
            self._writer.flush()  # the end events: a chunk of their own
        for t_ns, payload in map(self._event_message, ends):
            self._log_extra("/events", t_ns, payload)

    def close(self, summary: dict | None = None) -> None:
        """Write the run's summary metrics as metadata and finish the file."""
        if self._closed:
            return
        self._queue.put(None)
        self._thread.join()
        self._closed = True
        with self._failing():
            if self._thread_error is not None:
                raise self._thread_error
            self._end_events(summary)
        if self.server is not None:
            self.server.stop()
        if self._writer is None:
            return
        with self._failing():
            if summary is not None:
                self._writer.metadata("summary", {"json": json.dumps(summary, default=str)})
            self._writer.close()
            self._file.check()
            self._file.f.close()


_SENSOR_SLICES = (("gyro", 0, 3), ("quat", 3, 7), ("enc_pos", 7, 9), ("enc_vel", 9, 11), ("accel", 11, 14))


def _layout(parts: dict) -> dict[str, np.ndarray]:
    """The column indices of each part of the block matrix (parts in order, each (n, width))."""
    out, k = {}, 0
    for name, v in parts.items():
        w = int(np.prod(np.shape(v)[1:]))
        out[name] = np.arange(k, k + w)
        k += w
    return out


def _stamp(t_ns: int):
    from foxglove.messages import Timestamp

    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _log_message(event, t_ns: int) -> bytes:
    """An event as a foxglove.Log (wipmj/loop/events.py: the kind in `name`)."""
    from foxglove.messages import Log, LogLevel

    from wipmj.loop.events import LOG_LEVELS, LOG_NAME

    # foxglove.LogLevel by its number in LOG_LEVELS (the one table from_log reads back)
    level = {int(v): v for v in (LogLevel.Info, LogLevel.Warning, LogLevel.Error)}[LOG_LEVELS[event.level]]
    return Log(timestamp=_stamp(t_ns), level=level, message=event.text, name=LOG_NAME + event.kind).encode()


class _Failing:
    """A failed write is an OutputError naming the file; the file is closed at once, so nothing
    writes to it again at exit (the bytes already written stay readable)."""

    def __init__(self, sink: FoxgloveSink):
        self.sink = sink

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        sink = self.sink
        f = sink._file
        if exc is None or f is None:
            return False
        os_error = exc if isinstance(exc, OSError) else f.error
        if os_error is None or isinstance(exc, OutputError):
            return False
        sink._closed = True
        if sink._thread.is_alive():
            sink._queue.put(None)
            sink._thread.join()
        f.kill()
        with writing(sink.path):
            raise os_error from None
        return False


@dataclasses.dataclass
class LogData:
    """What a (possibly truncated) wipmj MCAP file holds."""

    complete: bool
    meta: dict  # None only while read_log is reading
    summary: dict | None
    attachments: dict[str, bytes]
    counts: dict[str, int]
    messages: dict[str, list[dict]]  # per topic, in the order read
    schemas: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)  # topic: (name, encoding)
    truth_span: tuple[float, float] | None = None  # t of the first and the last /truth message [s]

    def format(self) -> str:
        """The log format: 2 (protobuf, wipmj >= 0.2), 1 (JSON channels, wipmj 0.1)."""
        return self.meta.get("log_format", "1")

    def duration_s(self) -> float:
        """Simulated time covered by the /truth channel."""
        if self.truth_span is None:
            return 0.0
        first, last = self.truth_span
        return last - first + float(self.meta.get("dt_s", 0)) * int(self.meta.get("log_every", 1))

    def expected_samples(self) -> int | None:
        """How many samples per channel the whole episode has, from its scenario and log rate."""
        try:
            step = float(self.meta.get("dt_s", "nan")) * int(self.meta.get("log_every", 1))
            return max(1, round(self.expected_duration_s() / step))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            return None

    def expected_duration_s(self) -> float | None:
        """The scenario's duration, from the attached TOML."""
        text = self.attachments.get("scenario.toml")
        if text is None:
            return None
        from wipmj import scenario

        try:
            return scenario.parse(text.decode("utf-8", errors="replace"), "scenario.toml").duration_s
        except scenario.ScenarioError:
            return None


# Bounds on what a log may make the reader do (ours are far inside them: chunks of ~0.25 s, well under
# a megabyte; schemas 3 messages deep with a few dozen fields): a hostile or damaged file gets a
# LogError or ends the read there, never gigabytes of memory or minutes of work.
MAX_RECORD_BYTES = 256 * 2**20
MAX_CHUNK_BYTES = 64 * 2**20  # a chunk's declared uncompressed size
MAX_SCHEMA_FIELDS = 2000  # fields of one message with every sub-message expanded, as as_dict makes it
MAX_SCHEMA_DEPTH = 8


def _chunk_records(chunk: Chunk):
    """The records of a chunk, decompressed within its declared size (and MAX_CHUNK_BYTES) and checked
    against its CRC; ValueError for a chunk that claims too much, inflates past its claim or is damaged.
    Messages are cut out of the bytes directly (mcap's breakup_chunk reads them field by field through
    a stream object: most of the time of reading a long log)."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk claims {size} bytes uncompressed (limit {MAX_CHUNK_BYTES})")
    if chunk.compression == "lz4":  # mcap's own lz4 path has no bound: decompress here, bounded
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    elif chunk.compression == "zstd":
        import zstandard

        # (decompress() would allocate whatever the frame header claims, whatever the chunk declared)
        data = zstandard.ZstdDecompressor().stream_reader(chunk.data).read(size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"a chunk compressed with {chunk.compression!r} (expected zstd, lz4 or none)")
    if len(data) != size:
        raise ValueError("a chunk inflates to other than its declared size")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("a chunk's CRC does not match its bytes")
    view, pos = memoryview(data), 0
    while pos < size:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        start, pos = pos + _RECORD_HEAD.size, pos + _RECORD_HEAD.size + length
        if pos > size:
            raise ValueError("a record runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
            yield Message(channel_id, log_time, bytes(view[start + _MESSAGE_HEAD.size : pos]), publish_time, sequence)
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            record = (Channel if opcode == Opcode.CHANNEL else Schema).read(ReadDataStream(io.BytesIO(view[start:pos])))
            yield record


class _ConsumerError(Exception):
    """An error of read_log's on_message, carried past the handler that takes errors for damage."""

    def __init__(self, error: BaseException):
        self.error = error


class _Reader(StreamReader):
    """mcap's streaming reader, skipping the message indexes it would parse entry by entry (a third of
    the time of reading a long log; the reader reads every message anyway)."""

    def _read_record(self, opcode: int, length: int):
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length (https://mcap.dev/spec#records)
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def read_log(path: str | Path, topics: set[str] | None = None, on_message=None, foreign: bool = False) -> LogData:
    """Read every record up to the end or the first damaged byte (a CRC that does not match, a record
    or chunk past the bounds above); LogError if it is no wipmj log or its schemas are not a log's.
    The messages of `topics` (all if None) are decoded to dicts and kept in LogData.messages or, with
    on_message, handed to on_message(topic, message, log) as they are read, so memory does not grow
    with the log (log: the LogData read so far; a wipmj log's metadata and attachments come first).
    foreign: any MCAP (wipmj identify --mapping), its metadata empty when it has no wipmj record."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log file not found: {path}")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if not head:
            raise LogError(f"{path} is empty (expected an MCAP file written by wipmj)")
        if head != MAGIC:
            raise LogError(f"{path} is not an MCAP file (bad magic bytes)")
        f.seek(0)
        log = LogData(complete=False, meta=None, summary=None, attachments={}, counts={}, messages={})
        schemas: dict[int, Schema] = {}
        channels: dict[int, str] = {}
        decoders: dict[int, object] = {}
        first_truth = last_truth = None  # (decoder, bytes): only these two /truth messages are decoded for the span
        reader = _Reader(f, skip_magic=False, emit_chunks=True, validate_crcs=True,
                              record_size_limit=MAX_RECORD_BYTES)  # fmt: skip

        def records():
            for record in reader.records:
                yield from _chunk_records(record) if isinstance(record, Chunk) else (record,)

        try:
            for record in records():
                if isinstance(record, Message):
                    topic = channels.get(record.channel_id, "?")
                    log.counts[topic] = log.counts.get(topic, 0) + 1
                    if topic == "/truth":
                        last_truth = (decoders[record.channel_id], record.data)
                        first_truth = first_truth or last_truth
                    if topics is None or topic in topics:
                        msg = decoders[record.channel_id](record.data)
                        if on_message is None:
                            log.messages.setdefault(topic, []).append(msg)
                        else:
                            try:
                                on_message(topic, msg, log)
                            except Exception as exc:  # noqa: BLE001 - the consumer's, not the log's
                                raise _ConsumerError(exc) from None
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    schema = schemas.get(record.schema_id)
                    decoders[record.id] = _decoder(record, schema)  # LogError for a hostile schema
                    log.schemas[record.topic] = (schema.name if schema else "", record.message_encoding)
                elif isinstance(record, Metadata):
                    if record.name == "wipmj":
                        log.meta = dict(record.metadata)
                    elif record.name == "summary":
                        parsed = json.loads(record.metadata.get("json", "null"))
                        if not isinstance(parsed, dict):  # a summary is an object; anything else is damage
                            raise ValueError("the summary record is not an object")
                        log.summary = parsed
                elif isinstance(record, Attachment):
                    log.attachments[record.name] = bytes(record.data)
                elif isinstance(record, (DataEnd, Footer)):
                    log.complete = True
        except LogError:
            raise
        except _ConsumerError as failed:
            raise failed.error from None
        except Exception:  # noqa: BLE001 - damaged bytes make the parser raise anything (struct, zstd, CRC, ...)
            log.complete = False
    if log.meta is None and foreign:
        log.meta = {}
    if log.meta is None:
        raise LogError(f"{path} is an MCAP file but not a wipmj log (no 'wipmj' metadata record)")
    if first_truth is not None:
        try:
            log.truth_span = tuple(float(decode(data)["t"]) for decode, data in (first_truth, last_truth))
        except Exception:  # noqa: BLE001 - a /truth message without a time: the span is unknown
            log.truth_span = None
    return log


def _decoder(channel: Channel, schema: Schema | None):
    """bytes -> dict for a channel, as a viewer decodes it: JSON (logs of format 1), or protobuf
    through the class built from the channel's own schema."""
    if channel.message_encoding == "json":
        return json.loads
    if channel.message_encoding == "protobuf" and schema is not None and schema.encoding == "protobuf":
        try:
            cls = message_class(schema.data, schema.name)
        except Exception as exc:  # noqa: BLE001 - protobuf raises TypeError, KeyError, DecodeError ...
            raise LogError(
                f"channel {channel.topic}: unreadable schema {schema.name!r} ({type(exc).__name__})"
            ) from None
        fields, depth = _expanded_size(cls.DESCRIPTOR)
        if fields > MAX_SCHEMA_FIELDS or depth > MAX_SCHEMA_DEPTH:
            raise LogError(
                f"channel {channel.topic}: schema {schema.name!r} expands to {fields} fields, {depth} deep "
                f"(a wipmj log's stay within {MAX_SCHEMA_FIELDS} and {MAX_SCHEMA_DEPTH})"
            )
        convert = _converter(cls.DESCRIPTOR)
        return lambda data: convert(cls.FromString(data))
    raise LogError(f"channel {channel.topic}: unsupported encoding {channel.message_encoding!r}")


def _expanded_size(descriptor, depth: int = 1, seen: tuple = ()) -> tuple[int, int]:
    """(fields, depth) of the dict as_dict makes of a message with every sub-message expanded; a
    recursive schema counts as too deep."""
    if descriptor.full_name in seen or depth > MAX_SCHEMA_DEPTH:
        return MAX_SCHEMA_FIELDS + 1, MAX_SCHEMA_DEPTH + 1
    fields, deepest = 0, depth
    for fd in descriptor.fields:
        fields += 1
        if fd.message_type is not None:
            inner, inner_depth = _expanded_size(fd.message_type, depth + 1, (*seen, descriptor.full_name))
            fields, deepest = fields + inner, max(deepest, inner_depth)
            if fields > MAX_SCHEMA_FIELDS:
                break
    return fields, deepest


def as_dict(msg) -> dict:
    """A decoded protobuf message as the dict of its fields (every field, defaults included: proto3
    leaves zeros out of the bytes)."""
    return _converter(msg.DESCRIPTOR)(msg)


def _converter(descriptor, made: dict | None = None):
    """message -> dict for one message type, its fields' kinds looked up once, not per message."""
    made = {} if made is None else made  # descriptor -> converter, for the sub-messages
    convert = made.get(descriptor)
    if convert is None:
        plan = []
        for fd in descriptor.fields:
            inner = _converter(fd.message_type, made) if fd.message_type is not None else None
            plan.append((fd.name, inner, _repeated(fd)))

        def convert(msg):
            out = {}
            for name, inner, repeated in plan:
                v = getattr(msg, name)
                if inner is not None:
                    out[name] = [inner(m) for m in v] if repeated else inner(v)
                else:
                    out[name] = list(v) if repeated else v
            return out

        made[descriptor] = convert
    return convert


def _repeated(fd) -> bool:
    is_repeated = getattr(fd, "is_repeated", None)  # protobuf >= 7; before it, the label
    return fd.label == fd.LABEL_REPEATED if is_repeated is None else is_repeated


EPISODE_TOPICS = ("/truth", "/estimate", "/reference", "/control", "/adaptation")  # what arrays_from_log reads


def arrays_from_log(log: LogData) -> dict:
    """The episode arrays; LogError if messages decode but do not have the fields a wipmj log has."""
    return arrays_from_messages(log.messages, log.meta)


def arrays_from_messages(messages: dict[str, list[dict]], meta: dict) -> dict:
    """The episode arrays of the samples every EPISODE_TOPICS channel holds (a cut log's channels end
    a few messages apart); LogError for messages without the fields a wipmj log has."""
    try:
        return _arrays(messages, meta)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise LogError(f"damaged messages in the log ({type(exc).__name__}: {exc})") from None


def _arrays(messages: dict[str, list[dict]], meta: dict) -> dict:
    """The episode arrays (t, truth, estimate, reference, tau_wheels, tau_generalized, estimates, lyapunov, qpos)."""
    n = min(len(messages.get(t, [])) for t in EPISODE_TOPICS)
    names = json.loads(meta.get("estimate_names", "[]"))
    truth, est, ref, ctl, ada = (messages.get(t, [])[:n] for t in EPISODE_TOPICS)
    return {
        "t": np.array([m["t"] for m in truth], dtype=float).reshape(n),
        "truth": np.array([m["zeta"] + m["zeta_dot"] for m in truth]).reshape(n, 6),
        "qpos": np.array([m["qpos"] for m in truth]).reshape(n, 9),
        "estimate": np.array([m["zeta"] + m["zeta_dot"] for m in est]).reshape(n, 6),
        "reference": np.array([m["theta_d"] + m["alpha_d"] for m in ref]).reshape(n, 6),
        "tau_generalized": np.array([[m["tau1"], m["tau2"]] for m in ctl]).reshape(n, 2),
        "tau_wheels": np.array([[m["tau_l"], m["tau_r"]] for m in ctl]).reshape(n, 2),
        # by position: format 2 names the fields with field_name(name), format 1 with the names
        "estimates": np.array([list(m["estimates"].values()) for m in ada]).reshape(n, len(names)),
        "lyapunov": np.array([m["lyapunov"] for m in ada], dtype=float).reshape(n),
        "estimate_names": names,
        "true_estimates": json.loads(meta.get("true_estimates", "[]")),  # older logs: none
    }


class EpisodeBlocks:
    """An on_message for read_log: gathers the EPISODE_TOPICS messages and hands the episode arrays
    of every `rows` samples to emit(arrays, log), then the rest at finish(log); at most `rows` samples
    per channel are held (plus a cut log's few extra on one channel)."""

    def __init__(self, emit, rows: int = 4000):
        self.emit, self.rows = emit, rows
        self.pending: dict[str, list[dict]] = {t: [] for t in EPISODE_TOPICS}
        self.samples = 0

    def __call__(self, topic: str, msg: dict, log: LogData) -> None:
        held = self.pending.get(topic)
        if held is None:
            return
        held.append(msg)
        if len(held) >= self.rows and all(len(m) >= self.rows for m in self.pending.values()):
            self._hand_on(self.rows, log)

    def finish(self, log: LogData) -> None:
        """Hand on what is left (the samples every channel holds)."""
        self._hand_on(min(len(m) for m in self.pending.values()), log)

    def _hand_on(self, n: int, log: LogData) -> None:
        block = {t: m[:n] for t, m in self.pending.items()}
        for m in self.pending.values():
            del m[:n]
        self.samples += n
        self.emit(arrays_from_messages(block, log.meta), log)
