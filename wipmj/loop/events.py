"""An episode's events as a viewer's timeline shows them: what the scenario does (a push, a payload,
a fault starting), what the run does (a wheel saturating), and how it ends (converged, fell, ...).

The scenario's events come from its Timeline, so they fall on the step the loop applies them; a
wheel's saturation from the recorded blocks; convergence and the end from the summary. The MCAP
log (/events, foxglove.Log) and the Rerun view (TextLog) both take them from here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from wipmj.loop.timeline import NONE, Timeline

SATURATION_HOLD_S = 0.5  # a wheel saturating again within this long of its last saturated step is the same episode


@dataclasses.dataclass(frozen=True)
class Event:
    t_s: float
    kind: str  # "push", "payload", "kick", "imu_bias", "encoder_slip", "gyro_saturation", "sensor_fault",
    # "motor_fault", "rate_drop", "excitation", "saturation", "converged", "fell", "diverged", "error", "interrupted"
    text: str  # one line for a person
    wheel: str = ""  # "left" or "right" where the event is a wheel's
    magnitude: float = math.nan  # in `unit`
    unit: str = ""
    level: str = "info"  # "info", "warning" or "error"


def scenario_events(tl: Timeline, dt: float) -> list[Event]:
    """The scenario's events in time order, on the steps the loop applies them."""
    out: list[Event] = []

    def at(k: int, *args, **kw) -> None:
        if 0 <= k < tl.steps:
            out.append(Event(k * dt, *args, **kw))

    def seconds(k0: int, k1: int) -> str:
        return f"{(k1 - k0) * dt:g} s"

    if tl.payload_at != NONE:
        at(tl.payload_at, "payload", f"payload: body mass and inertia x{tl.payload_factor:g}",
           magnitude=tl.payload_factor)  # fmt: skip
    if tl.push_on != NONE:
        k, length = tl.push_on, tl.push_off - tl.push_on
        while k < tl.steps:
            at(k, "push", f"push {tl.push_n:g} N along the heading for {seconds(0, length)}", magnitude=tl.push_n,
               unit="N")  # fmt: skip
            if tl.push_period <= 0:
                break
            k += tl.push_period
    if tl.kick_on != NONE:
        way = "to the body's left" if tl.kick_lateral else "along the heading"
        at(tl.kick_on, "kick", f"kick {tl.kick_n:g} N {way} for {seconds(tl.kick_on, tl.kick_off)}",
           magnitude=tl.kick_n, unit="N", level="warning")  # fmt: skip
    if tl.bias_on != NONE:
        text = f"IMU bias step: gyro {tl.bias_gyro:g} rad/s, pitch {math.degrees(tl.bias_pitch_rad):g} deg"
        at(tl.bias_on, "imu_bias", text, magnitude=tl.bias_gyro, unit="rad/s", level="warning")
    if tl.slip_on != NONE:
        wheel = ("left", "right")[tl.slip_wheel]
        at(tl.slip_on, "encoder_slip", f"{wheel} encoder slips for {seconds(tl.slip_on, tl.slip_off)}", wheel=wheel,
           level="warning")  # fmt: skip
    if tl.gyro_limit_on != NONE:
        at(tl.gyro_limit_on, "gyro_saturation", f"gyro saturates at {tl.gyro_limit:g} rad/s",
           magnitude=tl.gyro_limit, unit="rad/s", level="warning")  # fmt: skip
    if tl.sensor_on != NONE:
        mode = "drop out (read 0)" if tl.sensor_zero else "freeze"
        at(tl.sensor_on, "sensor_fault", f"sensors {mode} for {seconds(tl.sensor_on, tl.sensor_off)}",
           level="warning")  # fmt: skip
    if tl.motor_on != NONE:
        wheel = "left" if tl.motor_left else "right"
        at(tl.motor_on, "motor_fault", f"{wheel} motor delivers {tl.motor_factor:.0%} of its torque", wheel=wheel,
           magnitude=tl.motor_factor, level="warning")  # fmt: skip
    if tl.rate_on != NONE:
        hz = 1.0 / (tl.rate_every * dt)
        at(tl.rate_on, "rate_drop", f"control rate drops to {hz:g} Hz", magnitude=hz, unit="Hz", level="warning")
    if tl.excite_on != NONE:
        text = (f"excitation: square waves of {tl.excite_common:.0%} (common) and {tl.excite_differential:.0%} "
                f"(differential) of the torque limit")  # fmt: skip
        at(tl.excite_on, "excitation", text)
    return sorted(out, key=lambda e: e.t_s)


def end_events(summary: dict) -> list[Event]:
    """Convergence and how the episode ended, from its summary (metrics.summarise)."""
    out = []
    if (t_c := summary.get("t_converge_s")) is not None and math.isfinite(t_c):
        out.append(Event(t_c, "converged", "converged: within the tolerances from here to the end"))
    status, t_end = summary.get("status", "ok"), summary.get("t_end_s", math.nan)
    if status == "fell":
        tilt = summary.get("max_abs_tilt_deg", math.nan)
        out.append(Event(t_end, "fell", f"fell (tilt {tilt:.0f} deg)", magnitude=tilt, unit="deg", level="error"))
    elif status in ("diverged", "error", "interrupted"):
        why = f": {summary['error']}" if summary.get("error") else ""
        out.append(Event(t_end, status, f"{status}{why}", level="error" if status != "interrupted" else "warning"))
    return sorted(out, key=lambda e: e.t_s)


class EventDetector:
    """The events of an episode block by block: the scenario's as their steps come, a wheel's
    saturation onsets as they are recorded, the end at close."""

    def __init__(self, tl: Timeline, dt: float):
        self.dt = dt
        self._pending = scenario_events(tl, dt)
        self._hold = max(1, round(SATURATION_HOLD_S / dt))
        self._last_saturated = [-(10**12)] * 2  # per wheel: the last saturated step seen

    def block(self, rec: dict, start: int, stop: int) -> list[Event]:
        """The events of steps [start, stop), in time order (rec: the runner's arrays, row 0 = start)."""
        t_stop = stop * self.dt - 0.5 * self.dt
        n = next((i for i, e in enumerate(self._pending) if e.t_s > t_stop), len(self._pending))
        out, self._pending = self._pending[:n], self._pending[n:]
        saturated = np.asarray(rec["saturated"][: stop - start]) > 0.5
        for w, wheel in enumerate(("left", "right")):
            steps = start + np.flatnonzero(saturated[:, w])
            if not len(steps):
                continue
            gaps = np.diff(steps, prepend=self._last_saturated[w])
            for k in steps[gaps > self._hold]:  # an onset: no saturated step in the hold before it
                tau = float(rec["tau_wheels"][k - start, w])
                text = f"{wheel} wheel saturated (applies {tau:+.2f} N m, not its command)"
                out.append(Event(k * self.dt, "saturation", text, wheel=wheel, magnitude=abs(tau), unit="N m",
                                 level="warning"))  # fmt: skip
            self._last_saturated[w] = int(steps[-1])
        return sorted(out, key=lambda e: e.t_s)

    def close(self, summary: dict | None) -> list[Event]:
        return end_events(summary or {})


# As a foxglove.Log message on the MCAP's /events channel: the kind in `name`, the wheel and the
# magnitude in the text; levels are foxglove.LogLevel's numbers.
LOG_LEVELS = {"info": 2, "warning": 3, "error": 4}
LOG_NAME = "wipmj/"


def from_log(message: dict, start_ns: int = 0) -> Event:
    """An Event back from a decoded /events message (a replay shows what the live run showed);
    start_ns: the log's wall-clock start (log metadata start_time_ns), 0 for simulated time."""
    stamp = message.get("timestamp") or {}
    sec, nsec = (int(stamp.get(k, stamp.get(alt, 0))) for k, alt in (("seconds", "sec"), ("nanos", "nsec")))
    t = (sec * 1_000_000_000 + nsec - start_ns) * 1e-9  # google.protobuf.Timestamp, as foxglove.Log has it
    level = {v: k for k, v in LOG_LEVELS.items()}.get(int(message.get("level", 2)), "info")
    kind = str(message.get("name", "")).removeprefix(LOG_NAME)
    return Event(t, kind, str(message.get("message", "")), level=level)
