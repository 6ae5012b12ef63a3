"""A controller of your own, written only against the documented protocol (docs/api.md):
a PD balancer on tilt and heading, with no adaptation.

    wipmj run paper --controller examples/pd_balancer.py:PdBalancer --plant full

tau1 [N m] = m11(0) (theta_dd_d - kp_h e - kd_h e_dot), e = theta - theta_d;
tau2 [N] = k_a (alpha - alpha_d) + k_d alpha_dot: leaning forward (alpha > 0) drives the wheels
forward, which brings the body back up (a positive forward force tilts it back).
"""

import numpy as np

from wipmj.api import Output


class PdBalancer:
    name = "pd-balancer"
    state_names = ()  # no declared state
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, params, config):
        # Gains in units of the robot: stiffness well above the gravity term m22 g (per rad).
        self.k_alpha = config.get("k_alpha", 2.0 * params.m22 * params.g)
        self.k_rate = config.get("k_rate", 0.3 * params.m22 * params.g)
        self.m11 = params.m11_upright

    def initial_state(self):
        return np.zeros(0)

    def project(self, x):
        return x

    def output(self, t, zeta, zeta_dot, ref, x):
        e, e_dot = zeta[0] - ref.theta[0], zeta_dot[0] - ref.theta[1]
        tau1 = self.m11 * (ref.theta[2] - 9.0 * e - 6.0 * e_dot)
        tau2 = self.k_alpha * (zeta[2] - ref.alpha[0]) + self.k_rate * zeta_dot[2]
        return Output((tau1, tau2), np.zeros(0), 0.0)
