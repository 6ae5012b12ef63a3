"""LQR baseline: tilt and forward speed by LQR on the linearised full model, heading by PD.

The linearisation (A, B) is computed by wipmj from the analytic model and handed
in, so this module never sees MuJoCo.  State x = [alpha - alpha_d, alpha_dot, v - v_d],
input tau2 (forward force, N).  Heading: tau1 = m11(0) (theta_dd_d - kp e - kd e_dot).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from controllers import laws
from controllers.base import Output
from controllers.reference import Reference


@dataclasses.dataclass(frozen=True)
class LqrConfig:
    """Weights of the LQR cost and the heading PD gains."""

    q_alpha: float = 100.0  # weight on tilt error [1/rad^2]
    q_alpha_dot: float = 1.0  # weight on tilt rate [s^2/rad^2]
    q_v: float = 10.0  # weight on forward speed error [s^2/m^2]
    r_tau2: float = 0.01  # weight on the forward force [1/N^2]
    kp_heading: float = 25.0  # [1/s^2]
    kd_heading: float = 10.0  # [1/s]


class Lqr:
    """Fixed-gain baseline; it has no adaptation state."""

    state_names: tuple[str, ...] = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, A: np.ndarray, B: np.ndarray, m11: float, config: LqrConfig = LqrConfig(), name: str = "lqr"):
        self.name = name
        self.config = config
        self.m11 = m11
        Q = np.diag([config.q_alpha, config.q_alpha_dot, config.q_v])
        R = np.array([[config.r_tau2]])
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        self.K = np.linalg.solve(R, B.T @ P).ravel()
        self.P = P

    def initial_state(self) -> np.ndarray:
        """No adaptation state."""
        return np.zeros(0)

    def project(self, x: np.ndarray) -> np.ndarray:
        """Nothing to bound."""
        return x

    def output(self, t: float, zeta: np.ndarray, zeta_dot: np.ndarray, ref: Reference, x: np.ndarray) -> Output:
        """tau2 = -K x_lqr; tau1 by heading PD; Lyapunov value x^T P x / 2 of the LQR part (laws.lqr_law)."""
        cfg = self.config
        tau1, tau2, lyap = laws.lqr_law(
            self.K,
            self.P,
            self.m11,
            cfg.kp_heading,
            cfg.kd_heading,
            zeta[0],
            zeta_dot[0],
            zeta_dot[1],
            zeta[2],
            zeta_dot[2],
            ref.theta,
            ref.alpha,
            ref.v_d,
        )
        return Output((float(tau1), float(tau2)), np.zeros(0), float(lyap))
