"""Desired trajectories with derivatives up to third order (paper: theta_d = 0.4 t, alpha_d = 0)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple


class Reference(NamedTuple):  # a tuple: built every control step, cheaply
    """Desired heading and tilt at one instant: value and first three time derivatives.

    theta [rad, rad/s, rad/s^2, rad/s^3], alpha likewise, v_d forward speed [m/s]
    (used only by the optional outer speed loop).
    """

    theta: Sequence[float]
    alpha: Sequence[float]
    v_d: float = 0.0


@dataclasses.dataclass(frozen=True)
class RampHeading:
    """theta_d = theta0 + rate t, alpha_d constant (the paper's Section 5 reference)."""

    theta0_rad: float = 0.0
    rate_rad_s: float = 0.4
    alpha_rad: float = 0.0
    v_d_m_s: float = 0.0

    def __call__(self, t: float) -> Reference:
        """The reference at time t [s]."""
        return Reference(
            theta=(self.theta0_rad + self.rate_rad_s * t, self.rate_rad_s, 0.0, 0.0),
            alpha=(self.alpha_rad, 0.0, 0.0, 0.0),
            v_d=self.v_d_m_s,
        )
