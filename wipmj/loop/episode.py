"""The record of one episode: its time series and how it ended (made by runner.run_episode)."""

from __future__ import annotations

import dataclasses

import numpy as np

from wipmj.robot.sensors import SIZE as SENSOR_SIZE


@dataclasses.dataclass
class Episode:
    """Time series of one episode (n samples, one per physics step, at the start of the step)."""

    t: np.ndarray  # [s]
    truth: np.ndarray  # (n, 6) zeta, zeta_dot
    estimate: np.ndarray  # (n, 6)
    reference: np.ndarray  # (n, 6) theta_d, theta_dot_d, theta_ddot_d, alpha_d, alpha_dot_d, alpha_ddot_d
    tau_generalized: np.ndarray  # (n, 2) tau1 [N m], tau2 [N] as commanded
    tau_wheels: np.ndarray  # (n, 2) tau_l, tau_r applied to the plant (after saturation and motor faults) [N m]
    saturated: np.ndarray  # (n, 2) bool: at the mixer's limit, or held below the command by the motor's curve
    estimates: np.ndarray  # (n, k) adaptation state
    lyapunov: np.ndarray  # (n,)
    sensors: np.ndarray  # (n, 14) sensor vector as the estimator saw it
    normal_forces: np.ndarray  # (n, 2) [N], NaN on analytic plants
    qpos: np.ndarray  # (n, 9) free joint (x, y, z, quat wxyz) and wheel angles (MuJoCo layout)
    qvel: np.ndarray  # (n, 8) free joint (world linear, body angular) and wheel rates
    estimate_names: tuple[str, ...]
    status: str  # "ok", "fell", "diverged", "interrupted" (Ctrl-C) or "error" (the controller raised)
    t_end_s: float  # when the episode stopped (duration, or the fall/divergence time)
    plant: str
    controller: str
    scenario: str
    error: str = ""  # why a controller's exception ended the episode (status "error")
    error_traceback: str = ""  # that exception's traceback, formatted (a Python controller's)
    steps: int = -1  # physics steps simulated (-1: as many as samples); the arrays may hold fewer
    running: object = None  # metrics.Running: the summary taken in block by block as the episode ran
    randomised: dict = dataclasses.field(default_factory=dict)  # its scenario's [randomise] values

    @property
    def n(self) -> int:
        """Samples in the arrays (every step, unless the caller kept fewer or none)."""
        return len(self.t)

    @property
    def n_steps(self) -> int:
        return self.n if self.steps < 0 else self.steps


# The recorded row of a step (engine.record writes it at the offsets records.ROW_* derived from it):
# these columns, then the controller's state ("estimates"); the extras (for logs) in a second buffer.
LAYOUT = (("truth", 6), ("estimate", 6), ("reference", 6), ("tau_generalized", 2), ("tau_wheels", 2),
           ("saturated", 2), ("lyapunov", 1))  # then ("estimates", k_state)  # fmt: skip
EXTRAS = (("sensors", SENSOR_SIZE), ("normal_forces", 2), ("qpos", 9), ("qvel", 8))


def record_buffers(n: int, k_state: int):
    """(buf, extra_buf, rec) for n steps (one block): one flat row per step (a single numpy write)
    and named column views. Without a sink that records the extras they stay NaN."""
    buf = np.full((n, sum(w for _, w in LAYOUT) + k_state), np.nan)
    extra_buf = np.full((n, sum(w for _, w in EXTRAS)), np.nan)
    return buf, extra_buf, views(buf, extra_buf, k_state)


def views(buf: np.ndarray, extra_buf: np.ndarray, k_state: int) -> dict:
    """The named columns of the recorded row (LAYOUT, then the state; EXTRAS)."""
    rec, col = {}, 0
    for name, w in (*LAYOUT, ("estimates", k_state)):
        rec[name] = buf[:, col] if name == "lyapunov" else buf[:, col : col + w]
        col += w
    col = 0
    for name, w in EXTRAS:
        rec[name] = extra_buf[:, col : col + w]
        col += w
    return rec


NO_EXTRAS = np.zeros((1, sum(w for _, w in EXTRAS)))  # what the compiled loop gets when nothing records the extras
