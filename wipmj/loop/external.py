"""Wheel torques from outside the loop: the action of the Gymnasium environment (wipmj/gym_env.py).

Not a control law (so not in controllers/, which knows nothing of the testbench): the environment
writes (tau_l, tau_r) [N m] before each control update, and the loop applies them as it would a
controller's (saturation at the motor limit, actuator faults).
The loop reads the torques from its state (engine.Loop.set_external: s["ext_l"], s["ext_r"]);
output() turns them into the generalized forces, for a subclass the loop asks as Python.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Output
from wipmj.robot.mixer import to_generalized


class ExternalTorques:
    name = "external"
    state_names: tuple[str, ...] = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, R: float, D: float):
        self.R, self.D = R, D
        self.torques = (0.0, 0.0)  # (tau_l, tau_r) [N m]

    def initial_state(self) -> np.ndarray:
        return np.zeros(0)

    def project(self, x: np.ndarray) -> np.ndarray:
        return x

    def output(self, t, zeta, zeta_dot, ref, x) -> Output:
        return Output(to_generalized(self.R, self.D, *self.torques), np.zeros(0), 0.0)
