"""Adaptive backstepping for the heading and tilt subsystems (paper Sections 3-4).

The laws themselves are pure functions in controllers/laws.py; this module holds the
gains, the true parameters (from the robot model, for the Lyapunov value and the initial
estimates), the adaptation state and its safeguards.  Three laws (docs/controller.md):

``paper``     the paper's law as printed, eqs. (19)-(30) and (39)-(50), typos fixed as listed;
              V2 = 1/2 z1^2 + 1/2 z2^2 + parameter terms (31), V4 likewise (51).
``weighted``  ours: the same regressors, V weighted by m11 and varpi (the former default).
``full``      ours: the weighted design with regressors exact for the ``full`` model.

The params object needs the attributes of wipmj.robot.model.WipParams (duck-typed, so
this package never imports MuJoCo).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from controllers import laws
from controllers.base import Output
from controllers.reference import Reference

LAWS = ("paper", "weighted", "full")


@dataclasses.dataclass(frozen=True)
class BacksteppingConfig:
    """Gains, adaptation and safeguards.  Defaults are the paper's law without safeguards."""

    law: str = "paper"  # "paper" (the paper's equations), "weighted" or "full" (ours)
    c1: float = 3.0  # heading position gain [1/s]
    c2: float = 3.0  # heading rate gain [1/s] (paper law; N m s/rad in the weighted laws)
    c3: float = 10.0  # tilt position gain [1/s]
    c4: float = 20.0  # tilt rate gain [1/s] (paper law; N s/rad in the weighted laws)
    gamma_heading: float = 1.0  # adaptation gain of theta1_hat and m11_hat (Gamma, gamma)
    gamma_tilt: float = 2.0  # adaptation gain of theta2_hat and varpi_hat (Lambda, lambda)
    # Normalised gains: Gamma_i = gamma x0_i^2, i.e. every estimate adapts in units of its initial
    # value (parameters span 0.2 ... 250).  Off in the paper's form (scalar gains); always on for "full".
    normalised_gains: bool = False
    initial_fraction: float = 0.5  # estimates start at this fraction of their true values
    adapt: bool = True  # False: estimates stay at their initial values
    # Practical safeguards, all off in the paper's form:
    bounds: bool = False  # keep inertia-like estimates >= 10 % of their true values
    leakage: float = 0.0  # sigma-modification: x_dot -= leakage * (x - x0)
    freeze_on_saturation: bool = False  # stop adapting while a wheel saturates


def varpi(p, alpha):
    """The tilt inertia of the paper model, varpi(a) = m22 m33 / (M L cos a) - M L cos a [kg m]."""
    c = np.cos(alpha)
    return p.m22 * p.m33 / (p.m23 * c) - p.m23 * c


def _true_parameters(p, law: str) -> np.ndarray:
    """True parameter vector of the law's regressors, upright (alpha = 0)."""
    friction_yaw = p.B * p.D**2 / (2 * p.R**2)
    if law == "full":
        return np.array(
            [
                p.m11_upright,
                p.K,
                friction_yaw,
                p.m23,
                p.m22 * p.m33 / p.m23,  # p1
                p.m23,  # p2
                p.m23,  # centripetal M L
                p.m22 * p.K / p.m23,
                p.m22 * p.g,
                2 * p.B / p.R**2,
                2 * p.B / p.R,
                2 * p.B * p.m22 / p.m23,
                p.m22 * p.R / p.m23,  # p5: reaction-torque gain
            ]
        )
    return np.array(
        [2 * p.K, friction_yaw, p.m11_upright, p.m22 * p.g, p.m22 * p.K / p.m23, p.m23, 2 * p.B / p.R**2, varpi(p, 0.0)]
    )


class AdaptiveBackstepping:
    """Heading and tilt adaptive backstepping; state x = the law's parameter estimates."""

    def __init__(self, params, config: BacksteppingConfig = BacksteppingConfig(), name: str = "backstepping"):
        if config.law not in LAWS:
            raise ValueError(f"unknown law {config.law!r}; choose from {', '.join(LAWS)}")
        self.name = name
        self.config = config
        self.params = params
        self.freeze_on_saturation = config.freeze_on_saturation
        self.true_state = _true_parameters(params, config.law)
        regressor = "full" if config.law == "full" else "paper"
        self.n_heading = laws.N_HEADING[regressor]
        self.state_names = laws.FULL_NAMES if regressor == "full" else laws.PAPER_NAMES
        self.n_adaptive = len(self.true_state)
        self.x0 = config.initial_fraction * self.true_state
        self.floor = 0.1 * np.abs(self.true_state)
        heading = np.arange(len(self.x0)) < self.n_heading
        gains = np.where(heading, config.gamma_heading, config.gamma_tilt)
        if config.normalised_gains or config.law == "full":
            gains = gains * np.maximum(np.abs(self.x0), 1e-3) ** 2
        self.gains = gains if config.adapt else np.zeros_like(gains)
        self._law = {
            "paper": laws.paper_law,
            "weighted": laws.weighted_law,
            "full": functools.partial(laws.full_law, radius=params.R),
        }[config.law]
        self._args = (config.c1, config.c2, config.c3, config.c4, tuple(self.gains.tolist()))

    def initial_state(self) -> np.ndarray:
        """Estimates at initial_fraction of the true values."""
        return self.x0.copy()

    def true_parameters(self, alpha):
        """What the estimates estimate at tilt alpha (a float or an array of n tilts: shape (k,) or (k, n)).

        m11(alpha) and varpi(alpha) vary with the tilt; the paper treats them as constants.
        """
        a = np.asarray(alpha, dtype=float)
        x = np.broadcast_to(self.true_state.reshape((-1,) + (1,) * a.ndim), self.true_state.shape + a.shape).copy()
        if self.config.law != "full":
            x[2], x[7] = self.params.m11(a), varpi(self.params, a)
        return x

    def project(self, x: np.ndarray) -> np.ndarray:
        """Bound inertia-like estimates away from zero (option ``bounds``).

        The full law always keeps p5_hat >= 0: it divides by 1 + p5_hat / cos(alpha).
        """
        if self.config.law == "full":
            x[-1] = max(x[-1], 0.0)
        if not self.config.bounds:
            return x
        inertia = self.inertia_indices()
        x[inertia] = np.maximum(x[inertia], self.floor[inertia])
        return x

    def inertia_indices(self) -> list[int]:
        """Indices of the estimates that must stay positive (m11_hat, varpi_hat; p3, p1, p5 for full)."""
        return [0, 4, 12] if self.config.law == "full" else [2, 7]

    def _evaluate(self, zeta, zeta_dot, ref_theta, ref_alpha, x, trig=math):
        """The law at a state; trig is math for floats (the per-step path) or numpy for arrays."""
        alpha = zeta[2]
        return self._law(
            *self._args,
            zeta[0],
            zeta_dot[0],
            zeta_dot[1],
            alpha,
            zeta_dot[2],
            trig.sin(alpha),
            trig.cos(alpha),
            ref_theta,
            ref_alpha,
            x,
        )

    def lyapunov_parts(self, alpha, z, x, truth_alpha=None):
        """(V_heading, V_tilt) with the parameter terms of the adapted estimates (laws.lyapunov, docs/controller.md).

        m11 = m11(a) and varpi = varpi(a) at a = truth_alpha (default: alpha).  Floats, or arrays of n
        samples (alpha, z_i of shape (n,), x of shape (k, n)).
        """
        a = alpha if truth_alpha is None else truth_alpha
        m11 = self.params.m11(a)
        if self.config.law == "full":  # varpi = p1 / cos a - p2 cos a with the true p1, p2
            w = self.true_state[4] / np.cos(a) - self.true_state[5] * np.cos(a)
        else:
            w = varpi(self.params, a)
        i_m11, i_w = (-1, -1) if self.config.law == "full" else (2, 7)
        return laws.lyapunov(
            self.config.law == "paper", *z, x, self.true_state, self.gains, self.n_heading, m11, w, i_m11, i_w
        )

    def errors(self, zeta, zeta_dot, ref_theta, ref_alpha, x):
        """(z1, z2, z3, z4) of the law at a state: floats, or arrays over samples (x of shape (k, n))."""
        return self._evaluate(zeta, zeta_dot, ref_theta, ref_alpha, x, np)[3]

    def output(self, t: float, zeta: np.ndarray, zeta_dot: np.ndarray, ref: Reference, x: np.ndarray) -> Output:
        """tau = [tau1, tau2], adaptation law, Lyapunov value V_heading + V_tilt."""
        xs = x.tolist()  # plain floats: this runs every control step
        tau1, tau2, x_dot, z = self._evaluate(zeta, zeta_dot, ref.theta, ref.alpha, xs)
        x_dot = np.array(x_dot)
        if self.config.leakage and self.config.adapt:
            x_dot -= self.config.leakage * (x - self.x0)
        return Output((tau1, tau2), x_dot, float(sum(self.lyapunov_parts(zeta[2], z, xs))))
