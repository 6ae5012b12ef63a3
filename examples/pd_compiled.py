"""The PD balancer of examples/pd_balancer.py as a LawController: its law is one plain function, so
`--engine compiled` (and auto) compiles it into the episode loop and runs it at a built-in law's
speed; `--engine python` calls the same function as Python (docs/controllers.md, "At compiled speed").

    wipmj run paper --controller examples/pd_compiled.py:PdCompiled --plant full
"""

import numpy as np

from wipmj.api import LawController


def pd_law(p, x, x_dot, t, state, ref):
    """tau1 = m11 (theta_dd_d - 9 e - 6 e_dot), tau2 = k_alpha (alpha - alpha_d) + k_rate alpha_dot.

    p = (m11, k_alpha, k_rate); state = (theta, s, alpha, omega, v, alpha_dot); ref = (theta_d, its
    three derivatives, alpha_d, its three derivatives, v_d). No state: x and x_dot are empty."""
    e, e_dot = state[0] - ref[0], state[3] - ref[1]
    tau1 = p[0] * (ref[2] - 9.0 * e - 6.0 * e_dot)
    tau2 = p[1] * (state[2] - ref[4]) + p[2] * state[5]
    return tau1, tau2, 0.0


class PdCompiled(LawController):
    name = "pd-compiled"
    state_names = ()
    n_adaptive = 0
    freeze_on_saturation = False
    law = pd_law

    def __init__(self, params, config):
        self.p = np.array([
            params.m11_upright,
            config.get("k_alpha", 2.0 * params.m22 * params.g),
            config.get("k_rate", 0.3 * params.m22 * params.g),
        ])  # fmt: skip

    def initial_state(self):
        return np.zeros(0)

    def law_parameters(self):
        return self.p
