"""The controller interface: a block whose output depends on its inputs and its declared state.

A controller sees only (t, zeta, zeta_dot, reference) and its adaptation state x;
it returns the generalized torques tau = [tau1 (yaw, N m), tau2 (forward, N)],
the time derivative of x, and the Lyapunov candidate's tracking part.  The
runner owns x and integrates it (Drake-style declared continuous state), so
``reset`` is just ``x = controller.initial_state()``.  Nothing here imports MuJoCo.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from controllers.reference import Reference


class Output(NamedTuple):
    tau: tuple[float, float]  # (tau1 yaw torque N m, tau2 forward force N)
    x_dot: np.ndarray  # derivative of the adaptation state
    lyapunov: float  # tracking part of the Lyapunov candidate


class Controller(Protocol):
    """What the runner needs from a controller."""

    name: str
    state_names: tuple[str, ...]  # one name per entry of the declared state x
    n_adaptive: int  # leading entries of x that are adaptation (frozen under saturation if asked)
    freeze_on_saturation: bool

    def initial_state(self) -> np.ndarray:
        """Initial adaptation state x(0)."""

    def output(self, t: float, zeta: np.ndarray, zeta_dot: np.ndarray, ref: Reference, x: np.ndarray) -> Output:
        """Generalized torques, dx/dt and Lyapunov value at one instant."""

    def project(self, x: np.ndarray) -> np.ndarray:
        """Apply the configured bounds to the adaptation state after an integration step."""
