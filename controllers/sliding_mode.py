"""Sliding-mode baseline: tilt and heading each on a sliding surface with a tanh boundary layer
(docs/controller.md, "Sliding mode"). Ours: examples/sliding_mode.py's surfaces and gains, with the
equivalent control of the full model (the example's is the paper model's, which has no motor
reaction torque on the body: on the full model and MuJoCo it gets about twice the tilt acceleration
it asks for).

Tilt (forward force tau2, N): sigma = e_a' + lam e_a, e_a = alpha - alpha_d. The full model's forward
and tilt rows (docs/model.md, omega = 0, hinge friction and armature left to the switching term),
s, c = sin, cos(alpha):
    m22 v' + m23 c alpha'' - m23 s alpha'^2 = tau2,     m23 c v' + m33 alpha'' - m23 g s = -R tau2,
so with Delta = m33 - (m23 c)^2 / m22,
    Delta alpha'' = m23 g s - (R + m23 c / m22) tau2 - (m23 c / m22) m23 s alpha'^2,
solved for the tau2 that gives alpha'' = u = alpha_d'' - lam e_a' - k tanh(sigma / phi) - eta sigma:
    tau2 = [m23 g s - Delta u - (m23 c / m22) m23 s alpha'^2] / (R + m23 c / m22)
(R -> 0 is the paper model's, the example's law). Heading (tau1, N m): sigma_h = e' + lam_h e,
    tau1 = m11(0) (theta_d'' - lam_h e' - k_h tanh(sigma_h / phi_h) - eta_h sigma_h) + B D^2/(2 R^2) omega.
Like the paper's law it leaves v alone (the surface holds the tilt, not the speed).

Gains, scaled to the robot: w0 = sqrt(m23 g / Delta(0)); lam = 0.5 w0, eta = w0, k = 0.2 w0^2
[rad/s^2], phi = 0.05 rad/s; heading lam_h = 3, eta_h = 6 [1/s], k_h = 1 [rad/s^2], phi_h = 0.05
rad/s (the example's, chosen on the paper scenario, not on the benchmark).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.base import LawController


def sliding_mode_law(p, x, x_dot, t, state, ref):
    """p = (m11, m22, m23, m33, g, b_yaw, lam, eta, k, phi, lam_h, eta_h, k_h, phi_h, R); LawController's
    state and ref. Returns (tau1, tau2, (sigma^2 + sigma_h^2) / 2)."""
    m11, m22, m23, m33, g, b_yaw = p[0], p[1], p[2], p[3], p[4], p[5]
    lam, eta, k, phi, lam_h, eta_h, k_h, phi_h = p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13]
    theta, alpha, omega, alpha_dot = state[0], state[2], state[3], state[5]
    ea, ea1 = alpha - ref[4], alpha_dot - ref[5]
    sig = ea1 + lam * ea
    u = ref[6] - lam * ea1 - k * math.tanh(sig / phi) - eta * sig
    sa, ca = math.sin(alpha), max(math.cos(alpha), 0.2)  # cos floored beyond 78 deg: no lying down
    delta = m33 - m23 * ca * m23 * ca / m22  # products, not **: Python's pow and numba's x*x differ by an ulp
    couple = m23 * ca / m22
    tau2 = (m23 * g * sa - delta * u - couple * m23 * sa * alpha_dot * alpha_dot) / (p[14] + couple)
    e, e1 = theta - ref[0], omega - ref[1]
    sig_h = e1 + lam_h * e
    tau1 = m11 * (ref[2] - lam_h * e1 - eta_h * sig_h - k_h * math.tanh(sig_h / phi_h)) + b_yaw * omega
    return tau1, tau2, 0.5 * (sig * sig + sig_h * sig_h)


@dataclasses.dataclass(frozen=True)
class SlidingModeGains:
    """None: the robot-scaled default of the module docstring."""

    lam: float | None = None  # [1/s]
    eta: float | None = None  # [1/s]
    k: float | None = None  # [rad/s^2]
    phi: float = 0.05  # boundary layer [rad/s]
    lam_h: float = 3.0
    eta_h: float = 6.0
    k_h: float = 1.0
    phi_h: float = 0.05


class SlidingMode(LawController):
    state_names: tuple[str, ...] = ()
    n_adaptive = 0
    freeze_on_saturation = False
    law = sliding_mode_law

    def __init__(self, params, gains: SlidingModeGains = SlidingModeGains(), name: str = "sliding-mode"):
        self.name = name
        p = params
        w0 = math.sqrt(p.m23 * p.g / (p.m33 - p.m23**2 / p.m22))
        lam = 0.5 * w0 if gains.lam is None else gains.lam
        eta = w0 if gains.eta is None else gains.eta
        k = 0.2 * w0**2 if gains.k is None else gains.k
        self._p = np.array([
            p.m11_upright, p.m22, p.m23, p.m33, p.g, p.B * p.D**2 / (2 * p.R**2),
            lam, eta, k, gains.phi, gains.lam_h, gains.eta_h, gains.k_h, gains.phi_h, p.R,
        ], dtype=float)  # fmt: skip

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def law_parameters(self) -> np.ndarray:
        return self._p
