"""The full model linearised about upright rest, for control design (api.linearize).

The full analytic model (wipmj/robot/analytic.py, docs/model.md: the paper's Lagrangian plus the
motors' reaction on the body, hinge friction B on each wheel's rate relative to the body, and the
wheels' armature) splits at upright rest into two decoupled linear subsystems (M1 is block-diagonal,
yaw apart from (v, alpha), and every coupling term is of second order there):

    forward / tilt  x = [alpha, alpha_dot, v],  u = tau2 [N] (the common wheel force, (tau_l + tau_r) / R)
    heading         x = [theta, omega],         u = tau1 [N m] (D (tau_r - tau_l) / (2R))

A and B are central differences of analytic.accel (the same equations the `full` plant steps), so
they carry exactly what that model carries; tests/test_linear.py checks them against MuJoCo's own
finite-difference linearisation (mjd_transitionFD) of models/wip.xml. With a rate, the discrete
pair is the zero-order hold of the continuous one (the wheel torque held over a control period).
"""

from __future__ import annotations

import numpy as np

from controllers.mpc import discretise
from wipmj.robot import analytic, mixer
from wipmj.robot.model import WipParams

_H = 1e-6  # central-difference step: the model is smooth, the error ~1e-10 of the entries


def _jacobians(f, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(df/dx, df/du) at x = 0, u = 0 of f(x, u) -> R^n, u scalar."""
    x0 = np.zeros(n)
    A = np.column_stack([(f(x0 + _H * e, 0.0) - f(x0 - _H * e, 0.0)) / (2 * _H) for e in np.eye(n)])
    B = ((f(x0, _H) - f(x0, -_H)) / (2 * _H)).reshape(n, 1)
    return A, B


def forward_tilt(p: WipParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x = [alpha, alpha_dot, v], u = tau2 [N], for the full model at upright rest."""

    def f(x, u):
        tau_l, tau_r = mixer.to_wheels(p.R, p.D, 0.0, u)
        acc = analytic.accel(p, np.array([0.0, 0.0, x[0]]), np.array([0.0, x[2], x[1]]), np.array([tau_l, tau_r]))
        return np.array([x[1], acc[2], acc[1]])

    return _jacobians(f, 3)


def heading(p: WipParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x = [theta, omega], u = tau1 [N m], for the full model at upright rest."""

    def f(x, u):
        tau_l, tau_r = mixer.to_wheels(p.R, p.D, u, 0.0)
        acc = analytic.accel(p, np.array([x[0], 0.0, 0.0]), np.array([x[1], 0.0, 0.0]), np.array([tau_l, tau_r]))
        return np.array([x[1], acc[0]])

    return _jacobians(f, 2)


# (Ad, Bd) of x[k+1] = Ad x[k] + Bd u[k] with u held over dt: expm([[A, B], [0, 0]] dt), the MPC's own
zero_order_hold = discretise
