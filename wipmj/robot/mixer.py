"""Generalized torques (tau1 yaw, tau2 forward) <-> wheel torques (tau_l, tau_r).

Paper: B1 tau = [D (tau_r - tau_l) / (2R), (tau_l + tau_r) / R, 0], so
tau1 = D (tau_r - tau_l) / (2R) [N m] and tau2 = (tau_l + tau_r) / R [N].
"""

from __future__ import annotations

from numba.extending import register_jitable


@register_jitable
def to_wheels(R: float, D: float, tau1: float, tau2: float) -> tuple[float, float]:
    """Unsaturated (tau_l, tau_r) [N m] for the generalized torques."""
    common = 0.5 * R * tau2
    diff = R * tau1 / D
    return common - diff, common + diff


@register_jitable
def to_generalized(R: float, D: float, tau_l: float, tau_r: float) -> tuple[float, float]:
    """(tau1 [N m], tau2 [N]) produced by the wheel torques: the inverse of to_wheels."""
    return D * (tau_r - tau_l) / (2 * R), (tau_l + tau_r) / R


@register_jitable
def saturate(lim: float, tau_l: float, tau_r: float) -> tuple[float, float, bool, bool]:
    """Clip each wheel to +-lim; returns (tau_l, tau_r, left_saturated, right_saturated)."""
    return max(-lim, min(lim, tau_l)), max(-lim, min(lim, tau_r)), abs(tau_l) > lim, abs(tau_r) > lim


class Mixer:
    """Maps generalized torques to wheel torques and clips each wheel at the motor limit."""

    def __init__(self, R: float, D: float, tau_max: float):
        self.R, self.D, self.tau_max = R, D, tau_max

    def to_wheels(self, tau1: float, tau2: float) -> tuple[float, float]:
        """Unsaturated (tau_l, tau_r) [N m] for the generalized torques."""
        return to_wheels(self.R, self.D, tau1, tau2)

    def to_generalized(self, tau_l: float, tau_r: float) -> tuple[float, float]:
        """(tau1 [N m], tau2 [N]) produced by the wheel torques."""
        return to_generalized(self.R, self.D, tau_l, tau_r)

    def saturate(self, tau_l: float, tau_r: float) -> tuple[float, float, bool, bool]:
        """Clip each wheel to +-tau_max; returns (tau_l, tau_r, left_saturated, right_saturated)."""
        return saturate(self.tau_max, tau_l, tau_r)
