"""Model-reference adaptive control (MRAC) of tilt and speed, an adaptive law of another family than
the paper's backstepping (docs/controller.md, "MRAC"); heading by the LQR baseline's PD.

Plant, linearised about upright (A, B handed in: catalog.linearise_forward_tilt):
x' = A x + b u, x = [alpha - alpha_d, alpha_dot - alpha_dot_d, v - v_d], u = tau2 [N]. A payload
changes A and b; the law does not know by how much. Control u = k' x with adaptive gains k, started at
the LQR baseline's, k(0) = -K. Reference model A_m = A - b K (the LQR loop of the nominal robot),
in its closed-loop form (Gibson, Annaswamy and Lavretsky 2013): x_m' = A_m x_m - l (x_m - x), l =
10 1/s, so the reference model starts at 0 and joins the plant within ~0.1 s instead of the error
e = x - x_m carrying the whole initial tilt. Adaptation, from V = e' P e + (k - k*)' G^-1 (k - k*)
with A_m' P + P A_m = -I (Lavretsky and Wise, ch. 9, for b known up to a positive factor):
    k' = -G x (e' P b),   G = gamma diag(|k0_i| / x_i,typ^2),  x_typ = (0.1 rad, 0.5 rad/s, 0.5 m/s),
with each gain held inside [k0_i / 4, 4 k0_i] (projection: the component that would leave stops).
With the projection inactive, V' = -e'e - 2 l e'Pe <= 0 (tests/test_zoo.py integrates it).
gamma = 50, chosen on the paper scenario: of 0.5, 5, 50 and 500 the largest whose gains move by at
most 20 % there (k_alpha 401 -> 479 at most; 5 moves them by 2 %, 500 by -25 to +113 %). The
reference model's state and the gains are the declared state (6 entries).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from controllers.base import LawController

X_TYPICAL = (0.1, 0.5, 0.5)
BOUND_FACTOR = 4.0
LEAD = 10.0  # l [1/s]


def mrac_law(p, x, x_dot, t, state, ref):
    """p = (m11, kp_h, kd_h, A_m (9, row-major), P b (3), G (3), k0 (3), l); x = (x_m (3), k (3))."""
    m11, kph, kdh = p[0], p[1], p[2]
    xs = (state[2] - ref[4], state[5] - ref[5], state[4] - ref[8])
    xs0, xs1, xs2 = xs
    e0, e1, e2 = xs0 - x[0], xs1 - x[1], xs2 - x[2]
    u = x[3] * xs0 + x[4] * xs1 + x[5] * xs2
    lead = p[21]
    for i in range(3):
        x_dot[i] = p[3 + 3 * i] * x[0] + p[4 + 3 * i] * x[1] + p[5 + 3 * i] * x[2] + lead * (xs[i] - x[i])
    s = e0 * p[12] + e1 * p[13] + e2 * p[14]
    for i in range(3):
        k0 = p[18 + i]
        rate = -p[15 + i] * xs[i] * s
        lo, hi = min(k0 / BOUND_FACTOR, k0 * BOUND_FACTOR), max(k0 / BOUND_FACTOR, k0 * BOUND_FACTOR)
        k = x[3 + i]
        x_dot[3 + i] = 0.0 if (k <= lo and rate < 0) or (k >= hi and rate > 0) else rate
    e, e_dot = state[0] - ref[0], state[3] - ref[1]
    tau1 = m11 * (ref[2] - kph * e - kdh * e_dot)
    return tau1, u, e0 * e0 + e1 * e1 + e2 * e2


class Mrac(LawController):
    state_names = ("xm_alpha", "xm_alpha_dot", "xm_v", "k_alpha", "k_alpha_dot", "k_v")
    n_adaptive = 0  # the gains are at the end of the state; freeze_on_saturation does not apply
    freeze_on_saturation = False
    law = mrac_law

    def __init__(self, A: np.ndarray, B: np.ndarray, K: np.ndarray, m11: float, name: str = "mrac",
                 gamma: float = 50.0, kp_heading: float = 25.0, kd_heading: float = 10.0):  # fmt: skip
        """A, B: the linearised forward-tilt model; K: the LQR baseline's gain (u = -K x)."""
        self.name = name
        b = B.reshape(3)
        A_m = A - np.outer(b, K)
        P = scipy.linalg.solve_continuous_lyapunov(A_m.T, -np.eye(3))
        k0 = -np.asarray(K, dtype=float).reshape(3)
        G = gamma * np.abs(k0) / np.square(X_TYPICAL)
        self.k0 = k0
        self._p = np.concatenate([[m11, kp_heading, kd_heading], A_m.ravel(), P @ b, G, k0, [LEAD]])

    def initial_state(self) -> np.ndarray:
        return np.concatenate([np.zeros(3), self.k0])

    def law_parameters(self) -> np.ndarray:
        return self._p
