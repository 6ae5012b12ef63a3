"""The backstepping control laws as pure functions, one line per equation.

Each law takes the gains, the state (theta, omega, v, alpha, alpha_dot), sin and cos of alpha (so the
same code runs on floats and on numpy arrays, one column per episode), the reference
(theta_d, alpha_d with two derivatives), the estimates ``x`` (anything indexable, x[i] a
float or an array) and the gains, and returns (tau1, tau2, x_dot, z) with
tau1 the yaw torque [N m], tau2 the forward force [N] (tau2 = (tau_l + tau_r)/R) and
z = (z1, z2, z3, z4).  Derivations and the list of typos fixed: docs/controller.md.

``paper_law``     the paper's law as printed, eqs. (19)-(30) and (39)-(50).
``weighted_law``  ours: the same regressors with the mass-weighted Lyapunov function
                  V = 1/2 z1^2 + 1/2 m11 z2^2 + 1/2 z3^2 + 1/2 varpi z4^2 + ...
``full_law``      ours: the weighted design with regressors exact for the ``full`` model.

Parameter vectors (paper regressors), 8 entries:
  [2K, B D^2/(2R^2) | m11 | m22 g, m22 K/(M L), M L, 2B/R^2 | varpi]
"""

from __future__ import annotations

PAPER_NAMES = (
    "theta1_2K",
    "theta1_friction",
    "m11",
    "theta2_m22g",
    "theta2_m22K_ML",
    "theta2_ML",
    "theta2_friction",
    "varpi",
)
FULL_NAMES = (
    "p3_m11_upright",
    "K",
    "friction_yaw",
    "ML_yaw",
    "p1",
    "p2",
    "ML_tilt",
    "m22K_m23",
    "m22g",
    "fric_v",
    "fric_va",
    "fric_alpha",
    "p5_reaction",
)
N_HEADING = {"paper": 3, "full": 4}


def paper_law(c1, c2, c3, c4, gain, theta, omega, v, alpha, alpha_dot, s, c, ref_theta, ref_alpha, x):
    """The paper's adaptive backstepping, literally.  gain[i] is the adaptation gain of x[i].

    Heading plant (paper structure): m11 zeta1_ddot + h1 = tau1, h1 = theta1^T Psi1.
    Tilt plant: varpi zeta3_ddot = h2 - tau2, h2 = theta2^T Psi2 (the sign of h2 for which
    (46)-(50) give V4_dot = -c3 z3^2 - c4 z4^2; docs/controller.md).
    """
    # Heading, eqs. (19)-(30).
    z1 = theta - ref_theta[0]  # (19)
    alpha1 = -c1 * z1  # (20) virtual control, so that x2d = zeta1d_dot + alpha1
    z2 = omega - ref_theta[1] - alpha1  # (21)
    alpha1_dot = -c1 * (omega - ref_theta[1])
    psi1_0 = s * c * alpha_dot * omega  # Psi1 = [sin a cos a alpha_dot omega, omega] of h1 = theta1^T Psi1
    psi1_1 = omega
    tau_bar1 = -c2 * z2 - z1 + ref_theta[2] + alpha1_dot  # (27)
    tau1 = x[2] * tau_bar1 + x[0] * psi1_0 + x[1] * psi1_1  # (26) tau1 = m11_hat tau_bar1 + h1_hat
    d_theta1_0 = -gain[0] * psi1_0 * z2  # (29)
    d_theta1_1 = -gain[1] * psi1_1 * z2  # (29)
    d_m11 = -gain[2] * tau_bar1 * z2  # (30)
    # Tilt, eqs. (39)-(50).
    z3 = alpha - ref_alpha[0]  # (39)
    alpha2 = -c3 * z3  # (40)
    z4 = alpha_dot - ref_alpha[1] - alpha2  # (41)
    alpha2_dot = -c3 * (alpha_dot - ref_alpha[1])
    psi2_0 = s / c  # Psi2 = [tan a, sin a omega^2, -sin a alpha_dot^2, v] of h2 = theta2^T Psi2
    psi2_1 = s * omega * omega
    psi2_2 = -s * alpha_dot * alpha_dot
    psi2_3 = v
    tau_bar2 = c4 * z4 + z3 - ref_alpha[2] - alpha2_dot  # (47), zeta3d_hat -> zeta3d_ddot
    tau2 = x[7] * tau_bar2 + x[3] * psi2_0 + x[4] * psi2_1 + x[5] * psi2_2 + x[6] * psi2_3  # (46), h2 -> h2_hat
    d_theta2_0 = gain[3] * psi2_0 * z4  # (49)
    d_theta2_1 = gain[4] * psi2_1 * z4  # (49)
    d_theta2_2 = gain[5] * psi2_2 * z4  # (49)
    d_theta2_3 = gain[6] * psi2_3 * z4  # (49)
    d_varpi = gain[7] * tau_bar2 * z4  # (50)
    x_dot = (d_theta1_0, d_theta1_1, d_m11, d_theta2_0, d_theta2_1, d_theta2_2, d_theta2_3, d_varpi)
    return tau1, tau2, x_dot, (z1, z2, z3, z4)


def weighted_law(c1, c2, c3, c4, gain, theta, omega, v, alpha, alpha_dot, s, c, ref_theta, ref_alpha, x):
    """Ours: paper regressors, Lyapunov function weighted by m11 and varpi (docs/controller.md).

    tau1 = theta1_hat^T Psi1 + m11_hat x2d_dot - z1 - c2 z2 (the stabilising part unscaled),
    m11_hat and varpi_hat adapted with x2d_dot, x4d_dot instead of tau_bar1, tau_bar2.
    """
    z1 = theta - ref_theta[0]
    x2d = ref_theta[1] - c1 * z1
    z2 = omega - x2d
    x2d_dot = ref_theta[2] - c1 * (omega - ref_theta[1])
    z3 = alpha - ref_alpha[0]
    x4d = ref_alpha[1] - c3 * z3
    z4 = alpha_dot - x4d
    x4d_dot = ref_alpha[2] - c3 * (alpha_dot - ref_alpha[1])
    phi_h = (s * c * alpha_dot * omega, omega, x2d_dot)
    tau1 = x[0] * phi_h[0] + x[1] * phi_h[1] + x[2] * phi_h[2] - z1 - c2 * z2
    # Our h2 = theta2^T Psi2 with the opposite sign convention: varpi alpha_ddot + h2 = -tau2.
    phi_t = (-s / c, -s * omega * omega, s * alpha_dot * alpha_dot, -v, x4d_dot)
    tau2 = -(x[3] * phi_t[0] + x[4] * phi_t[1] + x[5] * phi_t[2] + x[6] * phi_t[3] + x[7] * phi_t[4] - z3 - c4 * z4)
    x_dot = (
        -gain[0] * phi_h[0] * z2,
        -gain[1] * phi_h[1] * z2,
        -gain[2] * phi_h[2] * z2,
        -gain[3] * phi_t[0] * z4,
        -gain[4] * phi_t[1] * z4,
        -gain[5] * phi_t[2] * z4,
        -gain[6] * phi_t[3] * z4,
        -gain[7] * phi_t[4] * z4,
    )
    return tau1, tau2, x_dot, (z1, z2, z3, z4)


def full_law(c1, c2, c3, c4, gain, theta, omega, v, alpha, alpha_dot, s, c, ref_theta, ref_alpha, x, radius):
    """Ours: the weighted design with regressors exact for the ``full`` model (docs/controller.md).

    x = [p3, K, B D^2/(2R^2), M L | p1, p2, M L, m22 K/(M L), m22 g, 2B/R^2, 2B/R, 2B m22/(M L), p5];
    the input gain (1 + p5_hat / cos a) must stay positive (the controller keeps p5_hat >= 0).
    """
    z1 = theta - ref_theta[0]
    z2 = omega - (ref_theta[1] - c1 * z1)
    x2d_dot = ref_theta[2] - c1 * (omega - ref_theta[1])
    z3 = alpha - ref_alpha[0]
    z4 = alpha_dot - (ref_alpha[1] - c3 * z3)
    x4d_dot = ref_alpha[2] - c3 * (alpha_dot - ref_alpha[1])
    phi_h = (
        x2d_dot,
        s * s * x2d_dot + 2 * s * c * alpha_dot * omega - s * c * alpha_dot * z2,
        omega,
        s * v * omega,
    )
    tau1 = x[0] * phi_h[0] + x[1] * phi_h[1] + x[2] * phi_h[2] + x[3] * phi_h[3] - z1 - c2 * z2
    phi_t = (
        x4d_dot / c - 0.5 * s / (c * c) * alpha_dot * z4,
        -c * x4d_dot - 0.5 * s * alpha_dot * z4,
        s * (alpha_dot * alpha_dot + omega * omega),
        -s * omega * omega,
        -s / c,
        -v,
        alpha_dot,
        (alpha_dot - v / radius) / c,
    )
    h2 = (
        x[4] * phi_t[0]
        + x[5] * phi_t[1]
        + x[6] * phi_t[2]
        + x[7] * phi_t[3]
        + x[8] * phi_t[4]
        + x[9] * phi_t[5]
        + x[10] * phi_t[6]
        + x[11] * phi_t[7]
    )
    tau2 = -(h2 - z3 - c4 * z4) / (1.0 + x[12] / c)
    x_dot = (
        -gain[0] * phi_h[0] * z2,
        -gain[1] * phi_h[1] * z2,
        -gain[2] * phi_h[2] * z2,
        -gain[3] * phi_h[3] * z2,
        -gain[4] * phi_t[0] * z4,
        -gain[5] * phi_t[1] * z4,
        -gain[6] * phi_t[2] * z4,
        -gain[7] * phi_t[3] * z4,
        -gain[8] * phi_t[4] * z4,
        -gain[9] * phi_t[5] * z4,
        -gain[10] * phi_t[6] * z4,
        -gain[11] * phi_t[7] * z4,
        -gain[12] * tau2 / c * z4,
    )
    return tau1, tau2, x_dot, (z1, z2, z3, z4)


def lyapunov(paper, z1, z2, z3, z4, x, true_state, gain, n_heading, m11, w, i_m11, i_w):
    """(V_heading, V_tilt) of a backstepping law, with the parameter terms of the adapted estimates.

    Paper law (paper=True): V2 = 1/2 z1^2 + 1/2 z2^2 + (sum th1~_i^2 / Gamma_i + m11~^2 / gamma) / (2 m11) (31),
    V4 likewise with varpi (51).  Ours: 1/2 z1^2 + 1/2 m11 z2^2 + 1/2 sum x~_i^2 / Gamma_i, and for the tilt.
    x~ = x_hat - x_true; the true m11 and varpi are m11, w (at the current tilt): entries i_m11, i_w of
    x (-1: none, the full law's parameters are constants).  Floats, or arrays over samples (x[i] arrays).
    """
    heading = 0.0 * z1
    tilt = 0.0 * z1
    for i in range(len(gain)):
        if gain[i] > 0.0:
            if i == i_m11:
                e = x[i] - m11
            elif i == i_w:
                e = x[i] - w
            else:
                e = x[i] - true_state[i]
            if i < n_heading:
                heading = heading + e * e / gain[i]
            else:
                tilt = tilt + e * e / gain[i]
    if paper:
        return 0.5 * (z1 * z1 + z2 * z2 + heading / m11), 0.5 * (z3 * z3 + z4 * z4 + tilt / w)
    return 0.5 * (z1 * z1 + m11 * z2 * z2 + heading), 0.5 * (z3 * z3 + w * z4 * z4 + tilt)


def lqr_law(k, p, m11, kp, kd, theta, omega, v, alpha, alpha_dot, ref_theta, ref_alpha, v_d):
    """LQR baseline (controllers/lqr.py): tau2 = -K [alpha - alpha_d, alpha_dot - alpha_dot_d, v - v_d],
    tau1 = m11 (theta_dd_d - kp e - kd e_dot); returns (tau1, tau2, x^T P x / 2)."""
    e = theta - ref_theta[0]
    e_dot = omega - ref_theta[1]
    tau1 = m11 * (ref_theta[2] - kp * e - kd * e_dot)
    x0, x1, x2 = alpha - ref_alpha[0], alpha_dot - ref_alpha[1], v - v_d
    tau2 = -(k[0] * x0 + k[1] * x1 + k[2] * x2)
    quad = 0.0
    xs = (x0, x1, x2)
    for i in range(3):
        for j in range(3):
            quad += xs[i] * p[i, j] * xs[j]
    return tau1, tau2, 0.5 * quad


def speed_filter(k_v, w_f, alpha_max, v_d, v, a, a_dot, a_ddot):
    """Outer speed loop (controllers/speed_loop.py): raw tilt command clip(k_v (v_d - v)) through a
    critically damped third-order filter; returns (a_dot, a_ddot, a_dddot)."""
    raw = min(alpha_max, max(-alpha_max, k_v * (v_d - v)))
    a_dddot = w_f * (w_f * w_f) * (raw - a) - 3 * (w_f * w_f) * a_dot - 3 * w_f * a_ddot
    return a_dot, a_ddot, a_dddot
