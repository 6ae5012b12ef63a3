"""Sliding-mode controller for the two-wheeled inverted pendulum (a wipmj plugin).

Tilt (forward force tau2, N): sliding surface sigma = e_a' + lam*e_a, e_a = alpha - alpha_d
(alpha > 0 leaning forward). From the planar model with c = cos(alpha),
Delta = m33 - (m23 c)^2 / m22, the tilt acceleration is
    alpha'' = [m23 g sin(alpha) - (m23 c / m22)(tau2 + m23 sin(alpha) alpha'^2)] / Delta,
and we ask for alpha'' = alpha_d'' - lam e_a' - k tanh(sigma/phi) - eta sigma, i.e.
    tau2 = (m22 / (m23 c)) [m23 g sin(alpha) - Delta * u] - m23 sin(alpha) alpha'^2.
tau2 grows with alpha (drive forward to catch a forward lean). The tanh boundary layer
(width phi, rad/s) replaces sign(sigma) to avoid chattering; eta*sigma is the proportional term.

Heading (yaw torque tau1, N m, positive counter-clockwise): e = theta - theta_d,
sigma_h = e' + lam_h e,
    tau1 = m11_upright (theta_d'' - lam_h e' - k_h tanh(sigma_h/phi_h) - eta_h sigma_h)
           + (B D^2 / (2 R^2)) omega,   (the last term cancels the wheel-hinge friction in yaw).

Default gains scale with the robot: w0 = sqrt(m23 g / Delta(0)) is the pendulum's
open-loop divergence rate; lam = 0.5 w0, eta = w0, k = 0.2 w0^2 (rad/s^2), phi = 0.05 rad/s.
Heading: lam_h = 3, eta_h = 6 [1/s], k_h = 1 [rad/s^2], phi_h = 0.05. Every one can be set
from the scenario's [controller] table: lam, eta, k, phi, lam_h, eta_h, k_h, phi_h.
No state. Run:
    wipmj run paper --controller examples/sliding_mode.py:SlidingMode --plant full
"""

import math

import numpy as np

from wipmj.api import Output


class SlidingMode:
    name = "sliding-mode"
    state_names = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, params, config):
        self.p = p = params
        w0 = math.sqrt(p.m23 * p.g / (p.m33 - p.m23**2 / p.m22))

        def get(key, default):
            return float(config.get(key, default))

        self.lam, self.eta = get("lam", 0.5 * w0), get("eta", w0)
        self.k, self.phi = get("k", 0.2 * w0**2), get("phi", 0.05)
        self.lam_h, self.eta_h = get("lam_h", 3.0), get("eta_h", 6.0)
        self.k_h, self.phi_h = get("k_h", 1.0), get("phi_h", 0.05)
        self.b_yaw = p.B * p.D**2 / (2 * p.R**2)  # hinge friction seen in yaw [N m s/rad]

    def initial_state(self):
        return np.zeros(0)

    def project(self, x):
        return x

    def output(self, t, zeta, zeta_dot, ref, x):
        p = self.p
        theta, _, alpha = zeta
        omega, _, alpha_dot = zeta_dot
        # tilt
        ad, ad1, ad2 = ref.alpha[0], ref.alpha[1], ref.alpha[2]
        ea, ea1 = alpha - ad, alpha_dot - ad1
        sig = ea1 + self.lam * ea
        u = ad2 - self.lam * ea1 - self.k * math.tanh(sig / self.phi) - self.eta * sig
        sa, ca = math.sin(alpha), max(math.cos(alpha), 0.2)
        delta = p.m33 - (p.m23 * ca) ** 2 / p.m22
        tau2 = p.m22 / (p.m23 * ca) * (p.m23 * p.g * sa - delta * u) - p.m23 * sa * alpha_dot**2
        # heading
        e, e1 = theta - ref.theta[0], omega - ref.theta[1]
        sig_h = e1 + self.lam_h * e
        tau1 = (
            p.m11_upright
            * (ref.theta[2] - self.lam_h * e1 - self.eta_h * sig_h - self.k_h * math.tanh(sig_h / self.phi_h))
            + self.b_yaw * omega
        )
        return Output((float(tau1), float(tau2)), np.zeros(0), 0.5 * (sig**2 + sig_h**2))
