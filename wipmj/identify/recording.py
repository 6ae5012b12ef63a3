"""A robot's recorded run as the fit needs it: sample times, the sensors, and the wheel commands.

Convention (checked against MuJoCo in tests/test_identify.py): sample k holds the sensors a robot
reads at t_k and the wheel torques it applies from t_k until t_{k+1} (zero-order hold), which is
what MuJoCo's mj_step does with sensordata and ctrl. A wipmj log (docs/logging.md) is read from its
/sensors and /control channels only, never /truth: a real robot has no truth to offer.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from wipmj.logs import mcaplog

# The sensor groups, their columns in the sensor vector (wipmj/robot/sensors.py) and units.
GROUPS = {
    "gyro": (slice(0, 3), "rad/s"),
    "quat": (slice(3, 7), "-"),
    "enc_pos": (slice(7, 9), "rad"),
    "enc_vel": (slice(9, 11), "rad/s"),
    "accel": (slice(11, 14), "m/s^2"),
}
NEEDED = ("gyro", "quat", "enc_pos", "enc_vel")  # a start state needs all four; accel is optional


class RecordingError(ValueError):
    """A log that does not hold what a fit needs."""


@dataclasses.dataclass
class Recording:
    source: str
    t: np.ndarray  # (n,) [s], evenly spaced
    sensors: np.ndarray  # (n, 14), sensors.py layout; columns of a group not recorded are NaN
    torque: np.ndarray  # (n, 2) commanded wheel torque l, r [N m], held until the next sample
    groups: tuple[str, ...]  # the sensor groups recorded

    @property
    def period_s(self) -> float:
        return float(self.t[1] - self.t[0])

    def check(self) -> None:
        if len(self.t) < 10:
            raise RecordingError(f"{self.source}: {len(self.t)} samples; a fit needs at least 10")
        gaps = np.diff(self.t)
        if not np.allclose(gaps, gaps[0], rtol=1e-3, atol=1e-9) or gaps[0] <= 0:
            raise RecordingError(
                f"{self.source}: samples are not evenly spaced in time ({gaps.min():g} to {gaps.max():g} s apart)"
            )
        missing = [g for g in NEEDED if g not in self.groups]
        if missing:
            raise RecordingError(f"{self.source}: no {', '.join(missing)} recorded; a fit needs {', '.join(NEEDED)}")
        for g in self.groups:
            if not np.isfinite(self.sensors[:, GROUPS[g][0]]).all():
                raise RecordingError(f"{self.source}: {g} has non-finite samples")
        if not np.isfinite(self.torque).all():
            raise RecordingError(f"{self.source}: the wheel torques have non-finite samples")


def from_wipmj_log(path: str | Path) -> Recording:
    """The /sensors and /control channels of a wipmj MCAP log."""
    log = mcaplog.read_log(path, {"/sensors", "/control"})
    sensors, control = log.messages.get("/sensors", []), log.messages.get("/control", [])
    missing = [name for name, msgs in (("/sensors", sensors), ("/control", control)) if not msgs]
    if missing:
        raise RecordingError(f"{path}: no {' or '.join(missing)} channel; a fit needs /sensors and /control")
    n = min(len(sensors), len(control))
    names = ("gyro", "quat", "enc_pos", "enc_vel", "accel")
    y = np.array([sum((list(m[k]) for k in names), []) for m in sensors[:n]], dtype=float)
    groups = NEEDED + (("accel",) if log.meta.get("plant", "mujoco") == "mujoco" else ())
    if "accel" not in groups:
        y[:, GROUPS["accel"][0]] = np.nan  # the analytic plants write zeros there
    rec = Recording(
        source=str(path),
        t=np.array([m["t"] for m in sensors[:n]], dtype=float),
        sensors=y,
        torque=np.array([[m["tau_l"], m["tau_r"]] for m in control[:n]], dtype=float),
        groups=groups,
    )
    rec.check()
    return rec


def describe(rec: Recording) -> dict:
    return {"source": rec.source, "samples": len(rec.t), "period_s": rec.period_s, "groups": list(rec.groups)}
