"""State estimator: sensor vector -> zeta = [theta, s, alpha], zeta_dot = [omega, v, alpha_dot].

Uses only what a real robot measures (sensors.py), never the free joint:
  theta, alpha   from the orientation quaternion (yaw unwrapped across +-pi),
  omega          = -sin(alpha) g_x + cos(alpha) g_z   (body-frame gyro -> world yaw rate),
  alpha_dot      = g_y,
  v              = R (phi_dot_l + phi_dot_r) / 2 + R alpha_dot   (encoders are relative to the body),
  s              = R (mean phi - mean phi(0)) + R (alpha - alpha(0)).
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from wipmj.robot.rolling import yaw_pitch


@register_jitable
def estimate(R: float, y, offset_phi: float, offset_alpha: float):
    """(theta_wrapped, s, alpha, omega, v, alpha_dot) from one sensor vector (sensors.py layout)."""
    theta_wrapped, alpha = yaw_pitch(y[3:7])
    mean_phi = 0.5 * (y[7] + y[8])
    gx, gy, gz = y[0], y[1], y[2]
    sa, ca = math.sin(alpha), math.cos(alpha)
    s = R * (mean_phi - offset_phi) + R * (alpha - offset_alpha)
    v = R * 0.5 * (y[9] + y[10]) + R * gy
    return theta_wrapped, s, alpha, -sa * gx + ca * gz, v, gy


@register_jitable
def nearest_turn(wrapped: float, theta0: float) -> float:
    """The continuous heading equal to `wrapped` modulo 2 pi that is nearest theta0."""
    return wrapped + 2 * math.pi * round((theta0 - wrapped) / (2 * math.pi))
