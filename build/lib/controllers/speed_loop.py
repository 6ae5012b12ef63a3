"""Optional outer speed loop: sets the tilt reference from the speed error.

Nothing in the paper's scheme controls v or s, so the robot keeps rolling (and a pitch
bias makes v grow without bound). This wrapper sets

    alpha_d_raw = k_v (v_d - v)            (lean forward to speed up)

and passes it through a third-order critically damped command filter (pole w_f, state in
the controller's declared state) so that alpha_d, alpha_dot_d, alpha_ddot_d exist for the
inner backstepping law (docs/controller.md, "Outer speed loop").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers import laws
from controllers.base import Output
from controllers.reference import Reference


@dataclasses.dataclass(frozen=True)
class SpeedLoopConfig:
    k_v: float = 0.05  # tilt per speed error [rad per m/s]
    w_f: float = 4.0  # command-filter pole [rad/s]
    alpha_max: float = 0.1  # limit on the raw tilt command [rad]


class SpeedLoop:
    """Wraps a controller; state = [inner state, alpha_d, alpha_dot_d, alpha_ddot_d]."""

    def __init__(self, inner, config: SpeedLoopConfig = SpeedLoopConfig(), name: str | None = None):
        self.inner = inner
        self.config = config
        self.name = name or f"{inner.name}+speed"
        self.state_names = tuple(inner.state_names) + ("alpha_d_filter", "alpha_dot_d_filter", "alpha_ddot_d_filter")
        self.freeze_on_saturation = inner.freeze_on_saturation
        self._k = len(inner.state_names)
        self.n_adaptive = self._k  # the runner freezes only these under saturation, not the command filter

    def initial_state(self) -> np.ndarray:
        """Inner state, filter at rest at alpha_d = 0."""
        return np.concatenate([self.inner.initial_state(), np.zeros(3)])

    def project(self, x: np.ndarray) -> np.ndarray:
        """Inner bounds; the filter is unbounded."""
        x[: self._k] = self.inner.project(x[: self._k])
        return x

    def output(self, t: float, zeta: np.ndarray, zeta_dot: np.ndarray, ref: Reference, x: np.ndarray) -> Output:
        """Inner law with the filtered tilt reference; filter dynamics appended to x_dot."""
        cfg = self.config
        a, a_dot, a_ddot = x[self._k :].tolist()
        _, _, a_dddot = laws.speed_filter(cfg.k_v, cfg.w_f, cfg.alpha_max, ref.v_d, zeta_dot[1], a, a_dot, a_ddot)
        inner_ref = Reference(theta=ref.theta, alpha=(a, a_dot, a_ddot, a_dddot), v_d=ref.v_d)
        out = self.inner.output(t, zeta, zeta_dot, inner_ref, x[: self._k])
        return Output(out.tau, np.concatenate([out.x_dot, [a_dot, a_ddot, a_dddot]]), out.lyapunov)
