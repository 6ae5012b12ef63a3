"""Fault injection for an episode (scenario sections listed in scenario.FAULT_SECTIONS, docs/faults.md).

Each fault acts where a real one would: on the sensor vector before the estimator, on the
wheel torques between mixer and plant, on the controller's rate, or as a force on the body.
"""

from __future__ import annotations

from numba.extending import register_jitable

from wipmj.robot import sensors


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
def gyro_saturation(y, limit_rad_s: float) -> None:
    """A gyro at the end of its measurement range, in place: each axis clipped to +-limit_rad_s."""
    for j in range(3):
        y[j] = max(-limit_rad_s, min(limit_rad_s, y[j]))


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
