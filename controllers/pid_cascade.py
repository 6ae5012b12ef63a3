"""PID cascade baseline, the structure most hobby balancing robots run (docs/controller.md, "PID
cascade"): an outer PI loop on the forward speed sets the tilt to hold, an inner PID loop on the
tilt sets the forward force, a PD loop on the heading sets the yaw torque.

    alpha_c = alpha_d - clip(k_v e_v + k_iv int e_v, +-alpha_max),   e_v = v - v_d
    tau2    = k_p (alpha - alpha_c) + k_i int (alpha - alpha_c) + k_d alpha'   (D on the measurement)
    tau1    = m11(0) (theta_d'' - k_ph e - k_dh e'),                 e = theta - theta_d

Leaning back (alpha_c < 0) is how the robot slows down, hence the minus sign of the outer loop.
The speed integral stops while alpha_c is clipped (anti-windup). State x = [int (alpha - alpha_c),
int e_v].

Gains by a stated rule from the linearised full model about upright (catalog.linearise_forward_tilt:
alpha'' = a alpha + a_r alpha' + ... + b tau2):
- inner: the tilt's closed loop alpha'' = -w^2 alpha - 2 w alpha' (critically damped) at w = 2 sqrt(a),
  twice the upright pendulum's divergence rate: k_p = -(a + w^2)/b, k_d = -(2 w + a_r)/b; k_i = k_p w/10,
  the integral's corner a decade below w;
- outer: holding a tilt alpha (alpha'' = 0, so tau2 = -a alpha / b) the base accelerates at
  v' = c alpha, c = A[2,0] - B[2] a / b (5.9 m/s^2 per rad on models/wip.xml, not g: the motors'
  reaction torque on the body holds part of the lean); the speed loop s^2 + c k_v s + c k_iv = 0 is
  critically damped with time constant tau_v: k_v = 1/(c tau_v), k_iv = c k_v^2 / 4. tau_v = 2 s:
  at 1 s the cascade falls on the paper's model (chosen on the paper scenario), whose tilt answers
  tau2 with 0.61 of the full model's b and whose held lean accelerates at g per rad (no motor
  reaction torque): the margin that model error needs. alpha_max = 0.3 rad;
- heading: k_ph = 25 [1/s^2], k_dh = 10 [1/s] (the LQR baseline's).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import LawController


def pid_cascade_law(p, x, x_dot, t, state, ref):
    """p = (m11, k_p, k_i, k_d, k_v, k_iv, alpha_max, k_ph, k_dh); LawController's state and ref."""
    m11, kp, ki, kd, kv, kiv, a_max, kph, kdh = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    theta, alpha, omega, v, alpha_dot = state[0], state[2], state[3], state[4], state[5]
    e_v = v - ref[8]
    lean = kv * e_v + kiv * x[1]
    clipped = lean > a_max or lean < -a_max
    alpha_c = ref[4] - min(a_max, max(-a_max, lean))
    e_a = alpha - alpha_c
    tau2 = kp * e_a + ki * x[0] + kd * alpha_dot
    x_dot[0] = e_a
    x_dot[1] = 0.0 if clipped and lean * e_v > 0 else e_v
    e, e1 = theta - ref[0], omega - ref[1]
    tau1 = m11 * (ref[2] - kph * e - kdh * e1)
    return tau1, tau2, 0.5 * (e_a * e_a + e_v * e_v)


class PidCascade(LawController):
    state_names = ("int_tilt_error", "int_speed_error")
    n_adaptive = 0
    freeze_on_saturation = False
    law = pid_cascade_law

    def __init__(self, A: np.ndarray, B: np.ndarray, m11: float, name: str = "pid-cascade", tau_v: float = 2.0,
                 alpha_max: float = 0.3, kp_heading: float = 25.0, kd_heading: float = 10.0):  # fmt: skip
        """A, B: the linearised forward-tilt model of x = [alpha, alpha_dot, v], u = tau2."""
        self.name = name
        a, a_r, b = float(A[1, 0]), float(A[1, 1]), float(B[1, 0])
        w = 2.0 * math.sqrt(a)
        kp, kd = -(a + w * w) / b, -(2.0 * w + a_r) / b
        c = float(A[2, 0] - B[2, 0] * a / b)
        kv = 1.0 / (c * tau_v)
        self._p = np.array([m11, kp, kp * w / 10.0, kd, kv, c * kv * kv / 4.0, alpha_max, kp_heading, kd_heading])

    def initial_state(self) -> np.ndarray:
        return np.zeros(2)

    def law_parameters(self) -> np.ndarray:
        return self._p
