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


class LawController:
    """A controller whose whole output is one plain function, so that the compiled engine can run it:

        law(p, x, x_dot, t, state, ref) -> (tau1, tau2, lyapunov)

    p: law_parameters() (a 1-D float array: your gains and robot constants); x: the declared state;
    x_dot: an array like x, zero on entry, to fill with dx/dt; t [s]; state: the estimates
    [theta, s, alpha, omega, v, alpha_dot]; ref: [theta_d and its 3 derivatives, alpha_d and its 3
    derivatives, v_d]. Write it as a module-level function of numpy and math that numba's nopython
    mode compiles (no Python objects, no exceptions), and name it in the class: ``law = my_law``.

    The Python engine calls law as Python (the readable reference), `--engine compiled` compiles it
    into the episode loop: both give the same trajectory. project() is the identity (the compiled
    loop has no Python call after the integration step; bound your state in the law)."""

    law = None  # a function of the signature above (a plain function set on the class)

    def law_parameters(self) -> np.ndarray:
        """The law's parameters p, a 1-D float array."""
        return np.zeros(0)

    def output(self, t: float, zeta, zeta_dot, ref: Reference, x: np.ndarray) -> Output:
        x_dot = np.zeros(len(x))
        state = np.array([*zeta, *zeta_dot], dtype=float)
        r = np.array([*ref.theta, *ref.alpha, ref.v_d], dtype=float)
        tau1, tau2, lyapunov = type(self).law(self.law_parameters(), x, x_dot, t, state, r)
        return Output((tau1, tau2), x_dot, lyapunov)

    def project(self, x: np.ndarray) -> np.ndarray:
        return x
