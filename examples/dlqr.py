"""A discrete LQR designed from api.linearize, as a control engineer would write one: the forward /
tilt subsystem x = [alpha, alpha_dot, v - v_d] and the heading x = [theta - theta_d, omega -
theta_dot_d], each by scipy's discrete Riccati solver, at the control rate.

    wipmj run paper --controller examples/dlqr.py:Dlqr
    wipmj run paper --controller examples/dlqr.py:Dlqr --plant full   # (or a scenario with [run] control_rate_hz)

The rate is the [controller] table's rate_hz (default: the physics rate); run the scenario at the
same rate ([run] control_rate_hz) for the design to hold.
"""

import numpy as np
import scipy.linalg

from wipmj import api


def dlqr(Ad, Bd, Q, R):
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)


class Dlqr:
    name = "dlqr"
    state_names = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, params, config):
        rate = config.get("rate_hz", 1.0 / params.dt)
        lin = api.linearize(params, rate_hz=rate)
        # Bryson's rule: 1 / (largest acceptable value)^2 per state and input
        q_forward = np.diag([1 / np.radians(2.0) ** 2, 1 / 0.5**2, 1 / 0.5**2])
        self.k_forward = dlqr(lin.Ad_forward, lin.Bd_forward, q_forward, np.array([[1 / 100.0**2]]))
        self.k_heading = dlqr(lin.Ad_heading, lin.Bd_heading, np.diag([1 / 0.01**2, 1 / 0.1**2]),
                              np.array([[1 / 5.0**2]]))  # fmt: skip

    def initial_state(self):
        return np.zeros(0)

    def project(self, x):
        return x

    def output(self, t, zeta, zeta_dot, ref, x):
        forward = np.array([zeta[2] - ref.alpha[0], zeta_dot[2] - ref.alpha[1], zeta_dot[1] - ref.v_d])
        heading = np.array([zeta[0] - ref.theta[0], zeta_dot[0] - ref.theta[1]])
        tau2 = float(-(self.k_forward @ forward)[0])
        tau1 = float(-(self.k_heading @ heading)[0])
        return api.Output((tau1, tau2), np.zeros(0), 0.0)
