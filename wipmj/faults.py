"""Fault injection for an episode (scenario sections listed in scenario.FAULT_SECTIONS, docs/faults.md).

Each fault acts where a real one would: on the sensor vector before the estimator, on the
wheel torques between mixer and plant, on the controller's rate, or as a force on the body.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from numba.extending import register_jitable

from wipmj import sensors


@register_jitable
def imu_bias(y, gyro_rad_s: float, pitch_rad: float) -> None:
    """An IMU bias step, in place: the same offset on each gyro axis and an AHRS pitch error."""
    y[0] += gyro_rad_s
    y[1] += gyro_rad_s
    y[2] += gyro_rad_s
    if pitch_rad != 0.0:
        sensors.pitch_offset(y, pitch_rad)


@register_jitable
def encoder_slip(y, wheel: int, slipping: bool, held) -> None:
    """One wheel's encoder (0 left, 1 right) slipping on its shaft, in place: while slipping it reads
    the angle it had when the slip began and no rate; after, the true angle less what it missed.
    held = [slip begun (0/1), the angle read then, the angle missed so far] (the fault's state)."""
    pos, rate = 7 + wheel, 9 + wheel  # sensors.ENC_POS, ENC_VEL
    if slipping:
        if held[0] == 0.0:
            held[0], held[1] = 1.0, y[pos]
        held[2] = y[pos] - held[1]
        y[pos], y[rate] = held[1], 0.0
    elif held[0] == 1.0:
        y[pos] -= held[2]


@register_jitable
def dropout(y) -> None:
    """Readings drop to zero (orientation to the identity), in place."""
    y[:] = 0.0
    y[3] = 1.0


@register_jitable
def motor_output(left: bool, factor: float, tau_l: float, tau_r: float) -> tuple[float, float]:
    """What a weak (factor < 1) or dead (factor 0) motor on one wheel delivers."""
    if left:
        return tau_l * factor, tau_r
    return tau_l, tau_r * factor


@register_jitable
def control_decimation(rate_hz: float, dt: float, default: int) -> int:
    """Control period in physics steps after a rate drop to rate_hz."""
    return max(default, int(round(1.0 / (rate_hz * dt))))


class Faults:
    """The scenario's faults, applied step by step by the runner."""

    def __init__(self, faults: dict, dt: float):
        self.dt = dt
        self.sensor = faults.get("sensor_fault")
        self.bias = faults.get("imu_bias_step")
        self.motor = faults.get("motor_fault")
        delay = faults.get("actuator_delay")
        self.delay = delay["periods"] if delay else 0
        self._queue = collections.deque(maxlen=self.delay + 1)
        self.rate = faults.get("rate_drop")
        self.kick = faults.get("kick")
        self.slip = faults.get("encoder_slip")
        self._slip = np.zeros(3)  # encoder_slip's state
        self._held = None
        self.active = bool(faults)

    def sensors(self, t: float, y: list) -> list:
        """IMU bias step, encoder slip, then dropout (readings 0, identity orientation) or freeze (reading
        at the fault's start)."""
        if self.bias and t >= self.bias["t_s"]:
            y = np.array(y, dtype=float)
            imu_bias(y, self.bias["gyro_rad_s"], math.radians(self.bias["pitch_deg"]))
        slip = self.slip
        if slip:
            y = np.array(y, dtype=float)
            slipping = slip["t_s"] <= t < slip["t_s"] + slip["duration_s"]
            encoder_slip(y, 1 if slip["wheel"] == "right" else 0, slipping, self._slip)
        s = self.sensor
        if s and s["t_s"] <= t < s["t_s"] + s["duration_s"]:
            if s["mode"] == "zero":
                y = np.array(y, dtype=float)
                dropout(y)
                return y
            if self._held is None:
                self._held = np.array(y, dtype=float)
            return self._held
        return y

    def decimation(self, t: float, default: int) -> int:
        """Control period in physics steps, lengthened after a rate drop."""
        if self.rate and t >= self.rate["t_s"]:
            return control_decimation(self.rate["control_rate_hz"], self.dt, default)
        return default

    def delayed(self, tau_l: float, tau_r: float) -> tuple[float, float]:
        """The command of `periods` control updates ago (zero torque until there is one)."""
        if not self.delay:
            return tau_l, tau_r
        self._queue.append((tau_l, tau_r))
        return self._queue[0] if len(self._queue) > self.delay else (0.0, 0.0)

    def motor_output(self, t: float, tau_l: float, tau_r: float) -> tuple[float, float]:
        """What a weak (factor < 1) or dead (factor 0) motor delivers."""
        m = self.motor
        if m and t >= m["t_s"]:
            return motor_output(m["wheel"] == "left", m["torque_factor"], tau_l, tau_r)
        return tau_l, tau_r
