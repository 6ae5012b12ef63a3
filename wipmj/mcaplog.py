"""Episodes as self-contained MCAP files: JSON channels with JSON Schemas, the scenario and the
MJCF as attachments, run metadata, and the body pose as foxglove.FrameTransform.

Writing happens in blocks handed over by the runner (off the per-step path) into small
chunks, so a run killed mid-way leaves a file readable up to its last complete chunk.
Reading uses the streaming reader, which recovers everything before a cut.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

import wipmj
from wipmj.output import OutputError, writing

MAGIC = b"\x89MCAP0\r\n"
# One chunk per runner block (BLOCK_S = 0.25 s of simulated time): block() ends the chunk, so a
# SIGKILL loses at most the block in progress; the size limit only splits a block that is larger.
CHUNK_BYTES = 8 * 1024 * 1024
LIBRARY = f"wipmj/{wipmj.__version__}"


# Message indexes stay: Foxglove's indexed reader (@mcap/core ChunkCursor) refuses chunks without them.
# They are ~16 bytes per message, ~21 % of a log of small messages (scripts/mcap_layout.py).
INDEXES = IndexType.ALL


class LogError(ValueError):
    """A file that is not a readable wipmj MCAP log."""


def _arr(n: int | None = None) -> dict:
    item = {"type": "number"}
    return {"type": "array", "items": item, **({"minItems": n, "maxItems": n} if n else {})}


_NUM = {"type": "number"}
_TIME = {"t": {"type": "number", "description": "simulation time [s]"}}
# topic -> (schema name, properties); units are in the descriptions of docs/logging.md.
TOPICS: dict[str, tuple[str, dict]] = {
    "/truth": ("wipmj.Truth", {**_TIME, "zeta": _arr(3), "zeta_dot": _arr(3), "qpos": _arr(9), "qvel": _arr(8)}),
    "/estimate": ("wipmj.Estimate", {**_TIME, "zeta": _arr(3), "zeta_dot": _arr(3), "error": _arr(6)}),
    "/reference": ("wipmj.Reference", {**_TIME, "theta_d": _arr(3), "alpha_d": _arr(3)}),
    "/control": (
        "wipmj.Control",
        {
            **_TIME,
            "tau1": _NUM,
            "tau2": _NUM,
            "tau_l": _NUM,
            "tau_r": _NUM,
            "saturated_l": {"type": "boolean"},
            "saturated_r": {"type": "boolean"},
        },
    ),
    "/adaptation": ("wipmj.Adaptation", {}),  # properties per episode: _adaptation_props
    "/sensors": (
        "wipmj.Sensors",
        {**_TIME, "gyro": _arr(3), "quat": _arr(4), "enc_pos": _arr(2), "enc_vel": _arr(2), "accel": _arr(3)},
    ),
    "/contact": ("wipmj.Contact", {**_TIME, "normal_force_l": _NUM, "normal_force_r": _NUM}),
    "/tf": ("foxglove.FrameTransform", None),  # None: the official schema (wipmj/schemas/)
    "/scene": ("foxglove.SceneUpdate", None),
}
ANALYTIC_ONLY_MISSING = ("/contact",)  # the analytic plants model no contact: the channel is left out there
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


def _schema_bytes(name: str, props: dict | None) -> bytes:
    """The JSON Schema of a channel: the official Foxglove one (npm @foxglove/schemas 2.1.0, MIT, vendored
    in wipmj/schemas/), or ours, complete: every object lists its properties, every array its items."""
    if props is None:
        return (SCHEMA_DIR / f"{name}.json").read_bytes()
    return json.dumps({"title": name, "type": "object", "properties": props}).encode()


def _adaptation_props(names) -> dict:
    """/adaptation with the controller's estimate names as properties (a viewer can plot each by name)."""
    estimates = {"type": "object", "properties": {n: _NUM for n in names}, "description": "adaptive estimates"}
    return {**_TIME, "estimates": estimates, "lyapunov": _NUM}


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, cwd=Path(__file__).resolve().parent
        )
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _stamp(t: float) -> dict:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _tf(t: float, parent: str, child: str, xyz, quat_wxyz) -> dict:
    w, x, y, z = quat_wxyz
    return {
        "timestamp": _stamp(t),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": xyz[0], "y": xyz[1], "z": xyz[2]},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }


class McapRecorder:
    """A runner sink writing one episode to an MCAP file."""

    def __init__(
        self,
        path: str | Path,
        *,
        dt: float,
        scenario_text: str,
        model_xml: str,
        shapes,
        wheel_offsets,
        estimate_names,
        meta: dict,
        true_estimates=None,
        log_every: int = 1,
    ):
        self.path = Path(path)
        self.dt = dt
        self.log_every = max(1, int(log_every))
        self.estimate_names = list(estimate_names)
        self.wheel_offsets = wheel_offsets
        self._file = None
        with self._failing():
            self._start(scenario_text, model_xml, shapes, meta, true_estimates)

    @contextlib.contextmanager
    def _failing(self):
        """A failed write (disk full) is an OutputError naming the file; the file is closed at once, so
        nothing tries to flush its buffer again at exit (the bytes already written stay readable)."""
        try:
            with writing(self.path):
                yield
        except OutputError:
            if self._file is not None:
                try:
                    self._file.close()
                except OSError:
                    pass
            raise

    def _start(self, scenario_text, model_xml, shapes, meta, true_estimates) -> None:
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD, index_types=INDEXES)
        self._writer.start(profile="", library=LIBRARY)
        self._channels = {}
        self._contact = meta.get("plant") == "mujoco"
        for topic, (name, props) in TOPICS.items():
            if topic in ANALYTIC_ONLY_MISSING and not self._contact:
                continue
            props = _adaptation_props(self.estimate_names) if topic == "/adaptation" else props
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=_schema_bytes(name, props))
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        now = time.time_ns()
        import mujoco

        self.meta = {
            "wipmj": wipmj.__version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
            "git_commit": git_commit(),
            "dt_s": repr(self.dt),
            "log_every": str(self.log_every),
            "estimate_names": json.dumps(self.estimate_names),
            "true_estimates": json.dumps(list(true_estimates or [])),
            **{k: str(v) for k, v in meta.items()},
        }
        self._writer.add_metadata("wipmj", self.meta)
        self._writer.add_attachment(now, 0, "scenario.toml", "application/toml", scenario_text.encode())
        self._writer.add_attachment(now, 0, "model.xml", "application/xml", model_xml.encode())
        self._seq = 0
        self._write("/scene", 0.0, self._scene(shapes))

    def _scene(self, shapes) -> dict:
        entities = []
        for i, s in enumerate(shapes):
            w, x, y, z = s.quat_wxyz
            pose = {"position": dict(zip("xyz", s.pos)), "orientation": {"x": x, "y": y, "z": z, "w": w}}
            color = dict(zip("rgba", s.rgba))
            cubes, cylinders, spheres = [], [], []
            if s.kind == "box":
                cubes.append({"pose": pose, "size": dict(zip("xyz", [2 * v for v in s.size])), "color": color})
            elif s.kind == "cylinder":
                d = 2 * s.size[0]
                cylinders.append(
                    {
                        "pose": pose,
                        "size": {"x": d, "y": d, "z": 2 * s.size[1]},
                        "bottom_scale": 1,
                        "top_scale": 1,
                        "color": color,
                    }
                )
            else:
                d = 2 * s.size[0]
                spheres.append({"pose": pose, "size": {"x": d, "y": d, "z": d}, "color": color})
            entities.append(
                {
                    "timestamp": _stamp(0.0),
                    "frame_id": s.body,
                    "id": f"{s.body}/{i}",
                    "lifetime": {"sec": 0, "nsec": 0},
                    "frame_locked": True,
                    "metadata": [],
                    "arrows": [],
                    "cubes": cubes,
                    "spheres": spheres,
                    "cylinders": cylinders,
                    "lines": [],
                    "triangles": [],
                    "texts": [],
                    "models": [],
                }
            )
        return {"deletions": [], "entities": entities}

    def _write(self, topic: str, t: float, msg: dict) -> None:
        ns = _ns(t)
        self._writer.add_message(
            self._channels[topic], log_time=ns, data=json.dumps(msg).encode(), publish_time=ns, sequence=self._seq
        )

    def block(self, rec: dict, start: int, stop: int) -> None:
        """Encode rows [start, stop) of the runner's arrays (every log_every-th step); a failed write
        (disk full) is an OutputError naming the file, which stays readable up to its last chunk."""
        with self._failing():
            self._block(rec, start, stop)

    def _block(self, rec: dict, start: int, stop: int) -> None:
        first = start + (-start) % self.log_every
        rows = range(first, stop, self.log_every)
        if not rows:
            return
        sl = slice(first, stop, self.log_every)
        cols = {k: v[sl].tolist() for k, v in rec.items()}
        err = (rec["estimate"][sl] - rec["truth"][sl]).tolist()
        names = self.estimate_names
        for i, k in enumerate(rows):
            t = k * self.dt
            truth, est, q = cols["truth"][i], cols["estimate"][i], cols["qpos"][i]
            self._seq += 1
            self._write(
                "/truth", t, {"t": t, "zeta": truth[:3], "zeta_dot": truth[3:], "qpos": q, "qvel": cols["qvel"][i]}
            )
            self._write("/estimate", t, {"t": t, "zeta": est[:3], "zeta_dot": est[3:], "error": err[i]})
            ref = cols["reference"][i]
            self._write("/reference", t, {"t": t, "theta_d": ref[:3], "alpha_d": ref[3:]})
            tg, tw, sat = cols["tau_generalized"][i], cols["tau_wheels"][i], cols["saturated"][i]
            self._write(
                "/control",
                t,
                {
                    "t": t,
                    "tau1": tg[0],
                    "tau2": tg[1],
                    "tau_l": tw[0],
                    "tau_r": tw[1],
                    "saturated_l": sat[0] > 0.5,
                    "saturated_r": sat[1] > 0.5,
                },
            )
            self._write(
                "/adaptation",
                t,
                {"t": t, "estimates": dict(zip(names, cols["estimates"][i])), "lyapunov": cols["lyapunov"][i]},
            )
            y = cols["sensors"][i]
            self._write(
                "/sensors",
                t,
                {"t": t, "gyro": y[0:3], "quat": y[3:7], "enc_pos": y[7:9], "enc_vel": y[9:11], "accel": y[11:14]},
            )
            if self._contact:
                nf = cols["normal_forces"][i]
                self._write("/contact", t, {"t": t, "normal_force_l": nf[0], "normal_force_r": nf[1]})
            self._write("/tf", t, _tf(t, "world", "pendulum", q[:3], q[3:7]))
            for j, (wheel, offset) in enumerate(self.wheel_offsets.items()):
                half = q[7 + j] / 2
                self._write("/tf", t, _tf(t, "pendulum", wheel, offset, (np.cos(half), 0.0, np.sin(half), 0.0)))
        self._writer.flush()  # the block's chunk is on disk: a kill from here on loses only later blocks

    def close(self, summary: dict | None = None) -> None:
        """Write the run's summary metrics as metadata and finish the file."""
        if self._file.closed:  # an earlier write failed: the file is as complete as it will get
            return
        with self._failing():
            if summary is not None:
                self._writer.add_metadata("summary", {"json": json.dumps(summary, default=str)})
            self._writer.finish()
            self._file.close()


@dataclasses.dataclass
class LogData:
    """What a (possibly truncated) wipmj MCAP file holds."""

    complete: bool
    meta: dict
    summary: dict | None
    attachments: dict[str, bytes]
    counts: dict[str, int]
    messages: dict[str, list[dict]]

    def duration_s(self) -> float:
        """Simulated time covered by the /truth channel."""
        truth = self.messages.get("/truth", [])
        return (
            truth[-1]["t"] - truth[0]["t"] + float(self.meta.get("dt_s", 0)) * int(self.meta.get("log_every", 1))
            if truth
            else 0.0
        )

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


def read_log(path: str | Path, topics: set[str] | None = None) -> LogData:
    """Read every record up to the end or the first damaged byte; LogError if it is no wipmj log."""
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
        channels: dict[int, str] = {}
        meta, summary, attachments = None, None, {}
        messages: dict[str, list[dict]] = {}
        counts: dict[str, int] = {}
        complete = False
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id, "?")
                    counts[topic] = counts.get(topic, 0) + 1
                    if topics is None or topic in topics:
                        messages.setdefault(topic, []).append(json.loads(record.data))
                elif isinstance(record, Metadata):
                    if record.name == "wipmj":
                        meta = dict(record.metadata)
                    elif record.name == "summary":
                        summary = json.loads(record.metadata.get("json", "null"))
                elif isinstance(record, Attachment):
                    attachments[record.name] = bytes(record.data)
                elif isinstance(record, (DataEnd, Footer)):
                    complete = True
        except Exception:  # noqa: BLE001 - damaged bytes make the parser raise anything (struct, zstd, ...)
            complete = False
    if meta is None:
        raise LogError(f"{path} is an MCAP file but not a wipmj log (no 'wipmj' metadata record)")
    return LogData(complete, meta, summary, attachments, counts, messages)


def arrays_from_log(log: LogData) -> dict:
    """The episode arrays; LogError if messages decode but do not have the fields a wipmj log has."""
    try:
        return _arrays_from_log(log)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise LogError(f"damaged messages in the log ({type(exc).__name__}: {exc})") from None


def _arrays_from_log(log: LogData) -> dict:
    """The episode arrays (t, truth, estimate, reference, tau_wheels, tau_generalized, estimates, lyapunov, qpos)."""
    truth = log.messages.get("/truth", [])
    n = min(len(log.messages.get(t, [])) for t in ("/truth", "/estimate", "/reference", "/control", "/adaptation"))
    names = json.loads(log.meta.get("estimate_names", "[]"))
    est, ref, ctl, ada = (log.messages.get(t, [])[:n] for t in ("/estimate", "/reference", "/control", "/adaptation"))
    return {
        "t": np.array([m["t"] for m in truth[:n]]),
        "truth": np.array([m["zeta"] + m["zeta_dot"] for m in truth[:n]]).reshape(n, 6),
        "qpos": np.array([m["qpos"] for m in truth[:n]]).reshape(n, 9),
        "estimate": np.array([m["zeta"] + m["zeta_dot"] for m in est]).reshape(n, 6),
        "reference": np.array([m["theta_d"] + m["alpha_d"] for m in ref]).reshape(n, 6),
        "tau_generalized": np.array([[m["tau1"], m["tau2"]] for m in ctl]).reshape(n, 2),
        "tau_wheels": np.array([[m["tau_l"], m["tau_r"]] for m in ctl]).reshape(n, 2),
        "estimates": np.array([[m["estimates"][k] for k in names] for m in ada]).reshape(n, len(names)),
        "lyapunov": np.array([m["lyapunov"] for m in ada]),
        "estimate_names": names,
        "true_estimates": json.loads(log.meta.get("true_estimates", "[]")),  # older logs: none
    }
