"""Linear MPC baseline: the LQR baseline's cost over a finite horizon, with the wheels' torque limit
as a constraint (docs/controller.md, "MPC"); heading by the LQR baseline's PD.

Model: x = [alpha - alpha_d, alpha_dot, v - v_d], u = tau2 [N], the full model linearised about
upright (A, B handed in: catalog.linearise_forward_tilt), held over the MPC's sample time h:
x+ = Ad x + Bd u, [Ad Bd] from the matrix exponential of [[A B], [0 0]] h.
Cost: sum_{k<N} (x_k' Q x_k + R u_k^2) h + x_N' P x_N, with Q, R the LQR baseline's weights
(LqrConfig) and P the discrete Riccati solution, so with no constraint active the first move is
the discrete LQR's, u_0 = -K_d x.
Constraint, on every move: each wheel within its limit, |R u / 2| + |R tau1 / D| <= tau_max
(mixer.py: tau_l,r = R tau2 / 2 -/+ R tau1 / D), tau1 the heading PD's of this instant.
Condensed (x_k = Ad^k x_0 + sum_j Ad^(k-1-j) Bd u_j): min 1/2 U' H U + (F x_0)' U over the box;
solved by DAQP, a dual active-set solver: exact on this small dense box-constrained QP, about 70 us
for N = 50 here (OSQP's ADMM needs its polishing step for the same accuracy; 116 us; measured
2026-12-18).
Sampling: the QP every h = 10 ms of t (the MPC's own rate, as on an embedded controller), the move
held in between; the heading PD at every call. N = 50 (0.5 s, three times the upright pendulum's
divergence time 1/sqrt(a) = 0.15 s).
"""

from __future__ import annotations

import dataclasses
import time

import daqp
import numpy as np
import scipy.linalg

from controllers.base import Output
from controllers.lqr import LqrConfig
from controllers.reference import Reference


@dataclasses.dataclass(frozen=True)
class MpcConfig:
    sample_s: float = 0.01  # h [s]
    horizon: int = 50  # N moves
    weights: LqrConfig = LqrConfig()  # Q, R and the heading PD gains


def discretise(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold over h: (Ad, Bd) from expm([[A, B], [0, 0]] h)."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    e = scipy.linalg.expm(block * h)
    return e[:n, :n], e[:n, n:]


def condensed(Ad, Bd, Q, R, P, N):
    """(H, F) of the condensed cost 1/2 U' H U + (F x0)' U (the constant x0' ... x0 dropped)."""
    n = Ad.shape[0]
    powers = [np.linalg.matrix_power(Ad, k) for k in range(N + 1)]
    Gamma = np.zeros((N * n, N))  # rows of x_1..x_N
    for k in range(1, N + 1):
        for j in range(k):
            Gamma[(k - 1) * n : k * n, j] = (powers[k - 1 - j] @ Bd).ravel()
    Phi = np.vstack(powers[1:])
    Qbar = scipy.linalg.block_diag(*([Q] * (N - 1) + [P]))
    H = 2 * (Gamma.T @ Qbar @ Gamma + R * np.eye(N))
    F = 2 * Gamma.T @ Qbar @ Phi
    return 0.5 * (H + H.T), F


class Mpc:
    """A Python controller (the compiled loop asks it at each control tick): the QP is DAQP's C code."""

    state_names: tuple[str, ...] = ()
    n_adaptive = 0
    freeze_on_saturation = False

    def __init__(self, A, B, m11: float, R: float, D: float, tau_max: float, config: MpcConfig = MpcConfig(),
                 name: str = "mpc"):  # fmt: skip
        self.name, self.config = name, config
        self.m11, self.R, self.D, self.tau_max = m11, R, D, tau_max
        w = config.weights
        h = config.sample_s
        self.Ad, self.Bd = discretise(A, B, h)
        Q = np.diag([w.q_alpha, w.q_alpha_dot, w.q_v]) * h  # the continuous cost's weights over one sample
        Rw = np.array([[w.r_tau2 * h]])
        self.P = scipy.linalg.solve_discrete_are(self.Ad, self.Bd, Q, Rw)
        self.K = np.linalg.solve(Rw + self.Bd.T @ self.P @ self.Bd, self.Bd.T @ self.P @ self.Ad).ravel()
        self.H, self.F = condensed(self.Ad, self.Bd, Q, float(Rw[0, 0]), self.P, config.horizon)
        self._none = np.zeros((0, config.horizon))
        self.solve_s: list[float] = []  # wall time of each QP solve [s]
        self.initial_state()

    def initial_state(self) -> np.ndarray:
        """No declared state; the held move is reset (a new episode)."""
        self._t_next, self._u, self._t_last = -np.inf, 0.0, -np.inf
        return np.zeros(0)

    def project(self, x: np.ndarray) -> np.ndarray:
        return x

    def move(self, x0: np.ndarray, u_max: float) -> tuple[float, int]:
        """The first move of the QP from state x0 with |u| <= u_max, and DAQP's exit flag (1: optimal)."""
        bound = np.full(self.config.horizon, u_max)
        start = time.perf_counter()
        u, _, flag, _ = daqp.solve(self.H, self.F @ x0, self._none, bound, -bound)
        self.solve_s.append(time.perf_counter() - start)
        return float(u[0]), int(flag)

    def output(self, t: float, zeta, zeta_dot, ref: Reference, x: np.ndarray) -> Output:
        w = self.config.weights
        e, e_dot = zeta[0] - ref.theta[0], zeta_dot[0] - ref.theta[1]
        tau1 = self.m11 * (ref.theta[2] - w.kp_heading * e - w.kd_heading * e_dot)
        x0 = np.array([zeta[2] - ref.alpha[0], zeta_dot[2] - ref.alpha[1], zeta_dot[1] - ref.v_d])
        u_max = max(0.0, self.tau_max - abs(self.R * tau1 / self.D)) * 2.0 / self.R
        if t >= self._t_next or t < self._t_last:  # a sample instant, or a new episode from t = 0
            self._u, flag = self.move(x0, u_max)
            if flag not in (1, 2):  # not solved (not seen: a box with u_max >= 0 is feasible): LQR, clipped
                self._u = float(-self.K @ x0)
            self._t_next = t + self.config.sample_s - 1e-9
        self._t_last = t
        # the held move within this instant's bound (the heading's share of each wheel changes between samples)
        tau2 = min(u_max, max(-u_max, self._u))
        return Output((float(tau1), tau2), np.zeros(0), float(0.5 * x0 @ self.P @ x0))
