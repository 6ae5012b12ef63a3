"""The benchmark's built-in baselines against sources of their own: sliding-mode's equivalent control
against the analytic model's accelerations, pid-cascade's gain rule against the eigenvalues of the
linearised loop, mpc's QP against scipy's discrete LQR, scipy's zero-order hold and a rollout of the
dynamics minimised by L-BFGS-B, and its torque constraint against the loop's saturation flags."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.signal

from controllers.mpc import Mpc, discretise
from wipmj import assembly, catalog
from wipmj.loop import metrics
from wipmj.loop.runner import run_episode
from wipmj.robot import analytic
from wipmj.robot.model import extract_params, load_model
from wipmj.studies import roa
from wipmj.studies.validate import load_scenario

P = extract_params(load_model(None))


def _wheels(tau1, tau2):
    return np.array([0.5 * P.R * tau2 - P.R * tau1 / P.D, 0.5 * P.R * tau2 + P.R * tau1 / P.D])


@pytest.mark.parametrize("alpha, alpha_dot, v", [(0.2, 0.5, 0.3), (-0.7, -1.5, -1.0), (1.1, 2.0, 0.0)])
def test_sliding_modes_tilt_acceleration_is_what_it_asks_for_on_the_full_model(alpha, alpha_dot, v):
    """On the full model without friction and armature (what its equivalent control assumes), the
    tilt acceleration of its tau2 is u = alpha_d'' - lam e' - k tanh(sigma / phi) - eta sigma; its
    heading torque is m11 (theta_d'' - lam_h e' - eta_h sigma_h - k_h tanh(sigma_h / phi_h)) + B D^2/(2R^2) omega
    with the gains of its docstring (the example's)."""
    bare = dataclasses.replace(P, B=0.0, armature=0.0)
    ctrl = catalog.make_controller("sliding-mode", bare)
    lam, eta, k, phi = ctrl.law_parameters()[6:10]
    w0 = math.sqrt(P.m23 * P.g / (P.m33 - P.m23**2 / P.m22))
    assert (lam, eta, k, phi) == pytest.approx((0.5 * w0, w0, 0.2 * w0**2, 0.05))
    ad = (0.05, 0.2, 0.3)  # alpha_d and its first two derivatives
    state = np.array([0.0, 0.0, alpha, 0.0, v, alpha_dot])
    ref = np.array([0.0, 0.0, 0.0, 0.0, *ad, 0.0, 0.0])
    tau1, tau2, lyap = type(ctrl).law(ctrl.law_parameters(), np.zeros(0), np.zeros(0), 0.0, state, ref)
    e, e1 = alpha - ad[0], alpha_dot - ad[1]
    sigma = e1 + lam * e
    asked = ad[2] - lam * e1 - k * math.tanh(sigma / phi) - eta * sigma
    acc = analytic.accel(bare, np.array([0.0, 0.0, alpha]), np.array([0.0, v, alpha_dot]), _wheels(tau1, tau2), "full")
    assert acc[2] == pytest.approx(asked, rel=1e-9, abs=1e-9)
    assert lyap == pytest.approx(0.5 * sigma**2)  # the heading on its reference: sigma_h = 0
    # the heading, with friction: theta 0.1 above theta_d = 0.3, omega 0.2 against theta_d' = 0.4, theta_d'' = 0.5
    friction = catalog.make_controller("sliding-mode", P)
    state = np.array([0.4, 0.0, 0.0, 0.2, 0.0, 0.0])
    ref = np.array([0.3, 0.4, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tau1, _, _ = type(friction).law(friction.law_parameters(), np.zeros(0), np.zeros(0), 0.0, state, ref)
    sig_h = (0.2 - 0.4) + 3.0 * 0.1
    by_hand = (
        P.m11_upright * (0.5 - 3.0 * (0.2 - 0.4) - 6.0 * sig_h - math.tanh(sig_h / 0.05))
        + P.B * P.D**2 / (2 * P.R**2) * 0.2
    )
    assert tau1 == pytest.approx(by_hand, rel=1e-12)


@pytest.mark.parametrize("name", ["sliding-mode", "pid-cascade", "mrac", "mpc"])
def test_each_new_baseline_passes_the_paper_scenario_tilt_and_heading(name):
    """Converged (|alpha| < 0.5 deg and |theta - theta_d| < 0.01 rad from at most 5 s on) on the full
    plant, its state as long as its names."""
    sc = load_scenario("paper")
    plant, ctrl = assembly.build("full", None, name, sc)
    assert len(ctrl.initial_state()) == len(ctrl.state_names)
    m = metrics.summarize(run_episode(plant, ctrl, sc, keep=0))
    assert m["converged"] and m["rms_heading_err_rad_after_10s"] < 0.01, m


def _pid_law(ctrl, alpha, alpha_dot, v, x0, x1):
    x_dot = np.zeros(2)
    state = np.array([0.0, 0.0, alpha, 0.0, v, alpha_dot])
    _, tau2, _ = type(ctrl).law(ctrl.law_parameters(), np.array([x0, x1]), x_dot, 0.0, state, np.zeros(9))
    return tau2, x_dot


def test_pid_cascades_law_is_its_docstrings_and_its_speed_integral_stops_while_clipped():
    ctrl = catalog.make_controller("pid-cascade", P)
    m11, kp, ki, kd, kv, kiv, a_max, kph, kdh = ctrl.law_parameters()
    from controllers.lqr import LqrConfig

    assert (kph, kdh, a_max) == (LqrConfig().kp_heading, LqrConfig().kd_heading, 0.3)
    # inside the clip: alpha_c = -(kv v + kiv x1)
    tau2, x_dot = _pid_law(ctrl, 0.05, 0.3, 0.2, 0.01, 0.1)
    alpha_c = -(kv * 0.2 + kiv * 0.1)
    assert tau2 == pytest.approx(kp * (0.05 - alpha_c) + ki * 0.01 + kd * 0.3, rel=1e-12)
    assert x_dot == pytest.approx([0.05 - alpha_c, 0.2])
    # far too fast forward: the lean clipped at -0.3 rad and the speed integral held (anti-windup) ...
    tau2, x_dot = _pid_law(ctrl, 0.0, 0.0, 5.0 / kv, 0.0, 0.0)
    assert tau2 == pytest.approx(kp * 0.3) and x_dot == pytest.approx([0.3, 0.0])
    # ... but free to wind down
    _, x_dot = _pid_law(ctrl, 0.0, 0.0, -0.1, 0.0, 1.0 / kiv)
    assert x_dot[1] == pytest.approx(-0.1)


def test_pid_cascades_gain_rule_places_the_inner_poles_and_keeps_the_whole_loop_stable():
    A, B = catalog.linearise_forward_tilt(P)
    m11, kp, ki, kd, kv, kiv, _, _, _ = catalog.make_controller("pid-cascade", P).law_parameters()
    a, a_r, b = A[1, 0], A[1, 1], B[1, 0]
    inner = np.array([[0.0, 1.0], [a + b * kp, a_r + b * kd]])
    assert np.allclose(np.linalg.eigvals(inner), -2 * math.sqrt(a), atol=1e-3)  # a double pole at -2 sqrt(a)
    # the whole linear loop, x = [alpha, alpha_dot, v, int e_a, int e_v], alpha_c = -(kv v + kiv int e_v):
    # tau2 = kp (alpha - alpha_c) + ki int e_a + kd alpha_dot
    gain = np.array([kp, kd, kp * kv, ki, kp * kiv])  # tau2 = gain @ x
    closed = np.zeros((5, 5))
    closed[:3, :3] = A
    closed[:3] += B @ gain[None, :]
    closed[3] = [1.0, 0.0, kv, 0.0, kiv]  # d/dt int e_a = alpha - alpha_c
    closed[4] = [0.0, 0.0, 1.0, 0.0, 0.0]
    assert np.linalg.eigvals(closed).real.max() < -0.1


def _mpc():
    A, B = catalog.linearise_forward_tilt(P)
    return A, B, Mpc(A, B, P.m11_upright, P.R, P.D, P.tau_max)


def test_mpc_is_the_discrete_lqr_while_no_limit_binds_and_the_cost_minimum_when_one_does():
    A, B, mpc = _mpc()
    h, w = mpc.config.sample_s, mpc.config.weights
    Ad, Bd = scipy.signal.cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), h, method="zoh")[:2]
    assert np.allclose(discretise(A, B, h)[0], Ad, atol=1e-12) and np.allclose(discretise(A, B, h)[1], Bd, atol=1e-12)
    Q, R = np.diag([w.q_alpha, w.q_alpha_dot, w.q_v]) * h, w.r_tau2 * h
    Pd = scipy.linalg.solve_discrete_are(Ad, Bd, Q, np.array([[R]]))
    K = np.linalg.solve(R + Bd.T @ Pd @ Bd, Bd.T @ Pd @ Ad).ravel()
    small = np.array([0.01, -0.02, 0.05])
    u, flag = mpc.move(small, 1e6)
    assert flag == 1 and u == pytest.approx(-K @ small, rel=1e-6)

    def cost(U, x0):  # the horizon rolled out step by step
        x, total = x0.copy(), 0.0
        for u_k in U:
            total += x @ Q @ x + R * u_k * u_k
            x = Ad @ x + Bd.ravel() * u_k
        return total + x @ Pd @ x

    big, limit = np.array([0.5, 1.0, -0.5]), 60.0  # -K x ~ -600 N: the limit binds
    N = mpc.config.horizon
    best = scipy.optimize.minimize(cost, np.zeros(N), args=(big,), method="L-BFGS-B", bounds=[(-limit, limit)] * N,
                                   options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 20000})  # fmt: skip
    u, flag = mpc.move(big, limit)
    assert flag == 1 and abs(-K @ big) > limit
    assert u == pytest.approx(best.x[0], abs=1e-3 * limit)


def test_mpcs_bound_leaves_each_wheel_its_share_after_the_heading_and_it_solves_every_10_ms():
    """With a heading error that takes part of each wheel's torque, the forward move is cut so the
    more loaded wheel sits exactly at its limit (mixer.to_wheels, its own formula); the QP runs at
    t = 0, 0.01, ... and again from t = 0 in a new episode."""
    from controllers.reference import Reference
    from wipmj.robot.mixer import to_wheels

    _, _, mpc = _mpc()
    ref = Reference(theta=(0.0, 0.0, 0.0, 0.0), alpha=(0.0, 0.0, 0.0, 0.0), v_d=0.0)
    out = mpc.output(0.0, np.array([0.3, 0.0, 0.4]), np.array([0.5, 0.0, 1.0]), ref, np.zeros(0))
    tau_l, tau_r = to_wheels(P.R, P.D, *out.tau)
    assert max(abs(tau_l), abs(tau_r)) == pytest.approx(P.tau_max, rel=1e-9)
    assert abs(out.tau[0]) > 0 and abs(out.tau[1]) > 0
    mpc.initial_state()
    mpc.solve_s.clear()
    for k in range(100):  # 0.1 s at 1 kHz
        mpc.output(k * 1e-3, np.zeros(3), np.zeros(3), ref, np.zeros(0))
    assert len(mpc.solve_s) == 10
    mpc.output(0.0, np.zeros(3), np.zeros(3), ref, np.zeros(0))  # a new episode, without initial_state
    assert len(mpc.solve_s) == 11


def test_mpc_keeps_each_wheel_within_its_limit_where_lqr_saturates():
    """From 40 deg the LQR asks for more than the motors give; the MPC's constraint, with the heading's
    share of each wheel, never does (the loop's saturation flags, set by the mixer)."""
    sc = roa.scenario_at(roa.base_scenario(), "rate", 40.0, 0.0)
    out = {}
    for name in ("lqr", "mpc"):
        plant, ctrl = assembly.build("full", None, name, sc)
        out[name] = metrics.summarize(run_episode(plant, ctrl, sc, keep=0))
    assert out["lqr"]["saturation_fraction"] > 0.0
    assert out["mpc"]["saturation_fraction"] == 0.0 and out["mpc"]["status"] == "ok"


def test_mracs_lyapunov_function_never_grows_on_a_linear_plant_with_a_stronger_motor():
    """On x' = A x + lam b u with lam = 1.5 (the gains the LQR loop needs are k0 / lam), the law's
    V = e'Pe + lam (k - k0/lam)' G^-1 (k - k0/lam) has V' = -e'e - 2 l e'Pe <= 0 (controllers/mrac.py):
    integrated through the law's own x_dot, V never grows and the tilt goes to 0."""
    from scipy.integrate import solve_ivp

    from controllers.mrac import LEAD

    A, B = catalog.linearise_forward_tilt(P)
    ctrl = catalog.make_controller("mrac", P)
    p = ctrl.law_parameters()
    A_m, Pb, G, k0 = p[3:12].reshape(3, 3), p[12:15], p[15:18], p[18:21]
    Pm = scipy.linalg.solve_continuous_lyapunov(A_m.T, -np.eye(3))
    assert np.allclose(Pm @ B.ravel(), Pb)
    lam = 1.5
    k_star = k0 / lam

    def f(_, y):
        x, z = y[:3], y[3:]
        z_dot = np.zeros(6)
        state = np.array([0.0, 0.0, x[0], 0.0, x[2], x[1]])
        _, u, _ = type(ctrl).law(p, z, z_dot, 0.0, state, np.zeros(9))
        return np.concatenate([A @ x + lam * B.ravel() * u, z_dot])

    y0 = np.concatenate([[0.17, 0.0, 0.05], ctrl.initial_state()])
    sol = solve_ivp(f, (0, 8.0), y0, rtol=1e-10, atol=1e-12, dense_output=True, max_step=0.002)
    t = np.linspace(0, 8.0, 4001)
    y = sol.sol(t)
    e = y[:3] - y[3:6]
    dk = y[6:9] - k_star[:, None]
    V = np.einsum("it,ij,jt->t", e, Pm, e) + lam * np.sum(dk * dk / G[:, None], axis=0)
    assert np.all(np.diff(V) <= 1e-9 * V[0]), np.diff(V).max()
    assert abs(y[0, -1]) < 1e-3 and LEAD > 0
    lo, hi = np.minimum(k0 / 4, 4 * k0), np.maximum(k0 / 4, 4 * k0)
    assert np.all((y[6:9] > lo[:, None]) & (y[6:9] < hi[:, None]))  # the projection never acted


def test_mracs_adaptation_gains_follow_its_rule_and_its_projection_holds_each_gain_in_its_band():
    from controllers.mrac import BOUND_FACTOR

    ctrl = catalog.make_controller("mrac", P)
    p = ctrl.law_parameters()
    G, k0 = p[15:18], p[18:21]
    A, B = catalog.linearise_forward_tilt(P)
    from controllers import Lqr

    assert k0 == pytest.approx(-Lqr(A, B, P.m11_upright).K)
    assert G == pytest.approx(50.0 * np.abs(k0) / np.square([0.1, 0.5, 0.5]))
    state = np.array([0.0, 0.0, 0.1, 0.0, 0.2, -0.3])  # alpha, v, alpha_dot away from the reference model's 0

    def rates(k):
        x_dot = np.zeros(6)
        type(ctrl).law(p, np.r_[np.zeros(3), k], x_dot, 0.0, state, np.zeros(9))
        return x_dot[3:]

    free = rates(k0)
    assert np.all(free != 0)
    lo, hi = np.minimum(k0 / BOUND_FACTOR, k0 * BOUND_FACTOR), np.maximum(k0 / BOUND_FACTOR, k0 * BOUND_FACTOR)
    at_hi, at_lo = rates(hi), rates(lo)
    for i in range(3):  # at a bound, the component that would leave stops; the one that returns goes on
        # (the rate -G x (e'Pb) does not depend on k: with x_m = 0, e = x)
        assert at_hi[i] == (0.0 if free[i] > 0 else free[i])
        assert at_lo[i] == (0.0 if free[i] < 0 else free[i])
    assert any(free > 0) and any(free < 0)  # both cases are met
