"""A foreign MCAP log read through a mapping file (TOML): which topic and field is each signal, in
which unit, with which sign (docs/identify.md has an example).

    [gyro]                       # body-frame rates x (roll), y (pitch, + tilting forward), z (yaw)
    topic = "/imu"
    fields = ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"]
    unit = "rad/s"               # or deg/s
    sign = [1, 1, 1]             # optional: multiplies each field after the unit
    time = "header.stamp"        # optional: {sec, nanosec} or a number of seconds; default header.stamp

Sections: gyro, quat (w, x, y, z), accel (optional), enc_pos and enc_vel (left, right; the wheel
relative to the body, + rolling forward), torque (left, right: the wheel torque commanded, held to
the next sample). Fields are dotted paths, `[i]` indexes a list (`position[0]`). Every signal is
interpolated onto the torque's sample times. Messages may be JSON or protobuf (the file's schemas).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np

from wipmj.identify.recording import GROUPS, Recording, RecordingError
from wipmj.logs import mcaplog

WIDTH = {"gyro": 3, "quat": 4, "accel": 3, "enc_pos": 2, "enc_vel": 2, "torque": 2}
UNITS = {
    "gyro": {"rad/s": 1.0, "deg/s": math.pi / 180},
    "quat": {"-": 1.0},
    "accel": {"m/s^2": 1.0, "g": 9.80665},
    "enc_pos": {"rad": 1.0, "deg": math.pi / 180, "rev": 2 * math.pi},
    "enc_vel": {"rad/s": 1.0, "deg/s": math.pi / 180, "rpm": 2 * math.pi / 60},
    "torque": {"N m": 1.0, "mN m": 1e-3},
}
REQUIRED = ("gyro", "quat", "enc_pos", "enc_vel", "torque")
KEYS = {"topic", "fields", "unit", "sign", "time"}


class MappingError(ValueError):
    """A mapping file that does not say what it must, or points at what the log does not have."""


def load(path: str | Path) -> dict:
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise MappingError(f"mapping file not found: {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MappingError(f"{path}: not TOML ({exc})") from None
    unknown = [k for k in doc if k not in WIDTH]
    if unknown:
        raise MappingError(f"{path}: unknown section [{unknown[0]}]; expected some of {', '.join(WIDTH)}")
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise MappingError(f"{path}: no [{missing[0]}] section; a fit needs {', '.join(REQUIRED)} (accel optional)")
    out = {}
    for name, table in doc.items():
        where = f"{path}: [{name}]"
        if not isinstance(table, dict) or (bad := set(table) - KEYS):
            raise MappingError(f"{where}: unknown key {sorted(bad)[0] if isinstance(table, dict) else table!r}; "
                               f"expected {', '.join(sorted(KEYS))}")  # fmt: skip
        fields, topic = table.get("fields"), table.get("topic")
        if not isinstance(topic, str) or not topic:
            raise MappingError(f"{where}: topic must be a topic name")
        if not (isinstance(fields, list) and len(fields) == WIDTH[name] and all(isinstance(f, str) for f in fields)):
            raise MappingError(f"{where}: fields must be a list of {WIDTH[name]} field paths, got {fields!r}")
        unit = table.get("unit", next(iter(UNITS[name])))
        if unit not in UNITS[name]:
            raise MappingError(f"{where}: unit {unit!r}; expected one of {', '.join(UNITS[name])}")
        sign = table.get("sign", [1] * WIDTH[name])
        if not (isinstance(sign, list) and len(sign) == WIDTH[name] and all(isinstance(s, int | float) for s in sign)):
            raise MappingError(f"{where}: sign must be a list of {WIDTH[name]} numbers, got {sign!r}")
        time = table.get("time", "header.stamp")
        if not isinstance(time, str):
            raise MappingError(f"{where}: time must be a field path, got {time!r}")
        out[name] = {"topic": topic, "fields": fields, "scale": np.array(sign, float) * UNITS[name][unit], "time": time}
    return out


_PART = re.compile(r"^([^\[\]]+)((?:\[\d+\])*)$")


def _get(msg: dict, path: str):
    value = msg
    for part in path.split("."):
        m = _PART.match(part)
        if m is None or not isinstance(value, dict) or m.group(1) not in value:
            raise KeyError(path)
        value = value[m.group(1)]
        for i in re.findall(r"\[(\d+)\]", m.group(2)):
            if not isinstance(value, list | tuple) or int(i) >= len(value):
                raise KeyError(path)
            value = value[int(i)]
    return value


def _nanoseconds(value) -> int:
    """A stamp in integer ns: {sec, nanosec} (or nsec) exactly, a number of seconds rounded (a float
    holds a 2026 wall-clock time to 0.2 us only)."""
    if isinstance(value, dict):
        return int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nanosec", value.get("nsec", 0)))
    return round(float(value) * 1e9)


def read(log_path: str | Path, mapping: dict) -> Recording:
    """The Recording of a foreign log under a mapping (load's result)."""
    topics = {m["topic"] for m in mapping.values()}
    log = mcaplog.read_log(log_path, topics, foreign=True)
    series = {}
    for name, m in mapping.items():
        msgs = log.messages.get(m["topic"])
        if not msgs:
            have = ", ".join(sorted(log.counts)) or "none"
            raise MappingError(f"[{name}]: topic {m['topic']!r} has no messages in {log_path}; its topics: {have}")
        try:
            t = np.array([_nanoseconds(_get(msg, m["time"])) for msg in msgs], dtype=np.int64)
            v = np.array([[float(_get(msg, f)) for f in m["fields"]] for msg in msgs])
        except KeyError as exc:
            keys = ", ".join(sorted(msgs[0])) if isinstance(msgs[0], dict) else "?"
            raise MappingError(
                f"[{name}]: field {exc.args[0]!r} not in the messages of {m['topic']!r} (their fields: {keys})"
            ) from None
        except (TypeError, ValueError):
            raise MappingError(f"[{name}]: a field of {m['topic']!r} is not a number") from None
        order = np.argsort(t, kind="stable")
        series[name] = (t[order], v[order] * m["scale"])
    start = min(int(ts[0]) for ts, _ in series.values())
    series = {k: ((ts - start) * 1e-9, v) for k, (ts, v) in series.items()}
    t_cmd, cmd = series.pop("torque")
    if len(t_cmd) < 10:
        raise RecordingError(f"{log_path}: {len(t_cmd)} torque samples; a fit needs at least 10")
    # one evenly spaced grid at the commands' median period over the span every signal covers: the
    # commands held (the latest at or before each grid time), the sensors interpolated
    period = float(np.median(np.diff(t_cmd)))
    t0, t1 = max(ts[0] for ts, _ in series.values()), min(ts[-1] for ts, _ in series.values())
    t0, t1 = max(t0, t_cmd[0]), min(t1, t_cmd[-1])
    t = t0 + period * np.arange(int(np.floor((t1 - t0) / period + 1e-6)) + 1) if period > 0 and t1 > t0 else np.zeros(0)
    latest = np.clip(np.searchsorted(t_cmd, t + 1e-6 * period, side="right") - 1, 0, len(t_cmd) - 1)
    torque = cmd[latest]
    y = np.full((len(t), 14), np.nan)
    for name, (ts, v) in series.items():
        for j in range(v.shape[1]):
            y[:, GROUPS[name][0].start + j] = np.interp(t, ts, v[:, j])
    rec = Recording(str(log_path), t - t[0] if len(t) else t, y, torque, tuple(g for g in GROUPS if g in series))
    if len(t) < 10:
        raise RecordingError(f"{log_path}: {len(t)} samples where the sensors and torques overlap; a fit needs 10")
    rec.check()
    return rec
