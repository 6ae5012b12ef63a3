"""Regressor identities and the Lyapunov arguments of the paper's law and ours, on the analytic models."""

import ast
import copy
import inspect
import math
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from controllers import AdaptiveBackstepping, BacksteppingConfig, RampHeading, Reference, laws
from tests import hand
from wipmj.robot import analytic, model
from wipmj.robot.mixer import Mixer

P = model.extract_params(model.load_model())
MIXER = Mixer(P.R, P.D, P.tau_max)


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        zeta = np.array([rng.uniform(-3, 3), rng.uniform(-1, 1), rng.uniform(-0.6, 0.6)])
        yield zeta, rng.uniform(-2, 2, 3), rng.uniform(-20, 20, 2), rng


def varpi(alpha):
    return P.m22 * P.m33 / (P.m23 * math.cos(alpha)) - P.m23 * math.cos(alpha)


def paper_truth(alpha):
    """The paper law's parameters from the robot's numbers (docs/controller.md), at tilt alpha."""
    return np.array(
        [
            2 * P.K,
            P.B * P.D**2 / (2 * P.R**2),
            P.m11(alpha),
            P.m22 * P.g,
            P.m22 * P.K / P.m23,
            P.m23,
            2 * P.B / P.R**2,
            varpi(alpha),
        ]
    )


def random_reference(rng):
    """Desired heading and tilt with every derivative non-zero, so that each term of the law matters."""
    return Reference(theta=tuple(rng.uniform(-1, 1, 4)), alpha=tuple(rng.uniform(-0.1, 0.1, 4)))


def test_paper_regressors_are_exact_for_the_paper_model():
    # Heading: m11 zeta1_ddot + theta1^T Psi1 = tau1; tilt in the paper's sign: varpi zeta3_ddot = theta2^T Psi2 - tau2.
    for zeta, zd, tau, _ in random_states(200):
        acc = analytic.accel(P, zeta, zd, tau, "paper")
        a, (omega, v, alpha_dot) = zeta[2], zd
        s, c = math.sin(a), math.cos(a)
        truth = paper_truth(a)
        psi1 = np.array([s * c * alpha_dot * omega, omega])
        psi2 = np.array([math.tan(a), s * omega**2, -s * alpha_dot**2, v])
        tau1 = P.D * (tau[1] - tau[0]) / (2 * P.R)
        tau2 = (tau[0] + tau[1]) / P.R
        assert P.m11(a) * acc[0] + truth[:2] @ psi1 == pytest.approx(tau1, rel=1e-9, abs=1e-9)
        assert varpi(a) * acc[2] - truth[3:7] @ psi2 == pytest.approx(-tau2, rel=1e-9, abs=1e-9)


def paper_lyapunov_rate(ctrl, zeta, zd, ref, x):
    """(V2_dot + V4_dot, -sum c_i z_i^2, V2 + V4) along the paper model under ctrl, m11 and varpi frozen.

    Written from the paper's definitions (19)-(21), (39)-(41), (31), (51), independently of the law's code.
    """
    cfg = ctrl.config
    out = ctrl.output(0.0, zeta, zd, ref, x)
    acc = analytic.accel(P, zeta, zd, np.array(MIXER.to_wheels(*out.tau)), "paper")  # no saturation
    a, (omega, _, alpha_dot) = zeta[2], zd
    th, al = ref.theta, ref.alpha
    z1 = zeta[0] - th[0]
    z2 = omega - th[1] + cfg.c1 * z1
    z3 = a - al[0]
    z4 = alpha_dot - al[1] + cfg.c3 * z3
    z1d = omega - th[1]
    z2d = acc[0] - th[2] + cfg.c1 * z1d
    z3d = alpha_dot - al[1]
    z4d = acc[2] - al[2] + cfg.c3 * z3d
    err = x - paper_truth(a)
    g = ctrl.gains
    m11, w = P.m11(a), varpi(a)
    rate = z1 * z1d + z2 * z2d + z3 * z3d + z4 * z4d
    rate += np.sum(err[:3] * out.x_dot[:3] / g[:3]) / m11 + np.sum(err[3:] * out.x_dot[3:] / g[3:]) / w
    value = 0.5 * (z1**2 + z2**2 + z3**2 + z4**2)
    value += 0.5 * np.sum(err[:3] ** 2 / g[:3]) / m11 + 0.5 * np.sum(err[3:] ** 2 / g[3:]) / w
    target = -(cfg.c1 * z1**2 + cfg.c2 * z2**2 + cfg.c3 * z3**2 + cfg.c4 * z4**2)
    return rate, target, value, out.lyapunov


def paper_law_cases(n, seed):
    for zeta, zd, _, rng in random_states(n, seed=seed):
        yield zeta, zd, random_reference(rng), paper_truth(zeta[2]) * rng.uniform(0.3, 1.7, 8)


@pytest.mark.parametrize("normalised", [False, True])  # True: a different adaptation gain per estimate
def test_paper_law_gives_the_papers_lyapunov_identities_33_and_53_on_the_paper_model(normalised):
    ctrl = AdaptiveBackstepping(P, BacksteppingConfig(law="paper", normalised_gains=normalised))
    assert len(set(ctrl.gains)) == (8 if normalised else 2)
    for zeta, zd, ref, x in paper_law_cases(250, seed=3):
        rate, target, value, reported = paper_lyapunov_rate(ctrl, zeta, zd, ref, x)
        assert rate == pytest.approx(target, rel=1e-9, abs=1e-9)
        assert reported == pytest.approx(value, rel=1e-12)  # the controller reports the paper's whole V2 + V4


TAGGED = ("26", "27", "29", "30", "46", "47", "49", "50")


def sign_mutant_modules():
    """Every single-sign mutant of the lines of paper_law tagged with equations (26)-(30), (46)-(50),
    as (label, the mutated controllers/laws.py module's syntax tree).

    Each '+' becomes '-' and back, each unary minus is dropped, and each right-hand side is negated.
    """
    source = inspect.getsource(laws)
    tree = ast.parse(source)
    lines = source.splitlines()
    func = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "paper_law")
    for i, stmt in enumerate(func.body):
        tag = re.search(r"# \((\d+)\)", lines[stmt.lineno - 1])
        if not (isinstance(stmt, ast.Assign) and tag and tag.group(1) in TAGGED):
            continue
        sites = [
            j
            for j, node in enumerate(ast.walk(stmt.value))
            if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Sub))
            or (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub))
        ]
        for site in [None, *sites]:
            mutant = copy.deepcopy(tree)
            target = next(n for n in mutant.body if isinstance(n, ast.FunctionDef) and n.name == "paper_law").body[i]
            if site is None:
                target.value = ast.UnaryOp(op=ast.USub(), operand=target.value)
            else:
                node = list(ast.walk(target.value))[site]
                if isinstance(node, ast.UnaryOp):
                    node.op = ast.UAdd()
                else:
                    node.op = ast.Sub() if isinstance(node.op, ast.Add) else ast.Add()
            ast.fix_missing_locations(mutant)
            yield f"({tag.group(1)}) line {stmt.lineno} site {site}", mutant


def sign_mutants():
    """(label, the mutated paper_law) for each of sign_mutant_modules."""
    for label, mutant in sign_mutant_modules():
        namespace = {}
        exec(compile(mutant, "<laws mutant>", "exec"), namespace)
        yield label, namespace["paper_law"]


def test_every_sign_flip_in_the_papers_laws_breaks_the_identity():
    mutants = list(sign_mutants())
    assert {label[1:3] for label, _ in mutants} == set(TAGGED)  # every tagged equation was found and mutated
    cases = list(paper_law_cases(5, seed=4))
    survivors = []
    for label, law in mutants:
        ctrl = AdaptiveBackstepping(P, BacksteppingConfig(law="paper"))
        ctrl._law = law
        if all(
            math.isclose(*paper_lyapunov_rate(ctrl, zeta, zd, ref, x)[:2], rel_tol=1e-6, abs_tol=1e-6)
            for zeta, zd, ref, x in cases
        ):
            survivors.append(label)
    assert survivors == []


def lyapunov_rate(ctrl, plant_variant, zeta, zd, ref, x):
    """dV/dt along the analytic model under the controller, by the chain rule, and -sum c z^2 + extra terms."""
    cfg = ctrl.config
    out = ctrl.output(0.0, zeta, zd, ref, x)
    mixer = Mixer(P.R, P.D, P.tau_max)
    tau_w = np.array(mixer.to_wheels(*out.tau))  # no saturation: the identity is about the law itself
    acc = analytic.accel(P, zeta, zd, tau_w, plant_variant)
    a, (omega, _, alpha_dot) = zeta[2], zd
    s, c = math.sin(a), math.cos(a)
    z1 = zeta[0] - ref.theta[0]
    z2 = omega - (ref.theta[1] - cfg.c1 * z1)
    z3 = a - ref.alpha[0]
    z4 = alpha_dot - (ref.alpha[1] - cfg.c3 * z3)
    z1d = omega - ref.theta[1]
    z2d = acc[0] - (ref.theta[2] - cfg.c1 * z1d)
    z3d = alpha_dot - ref.alpha[1]
    z4d = acc[2] - (ref.alpha[2] - cfg.c3 * z3d)
    m11_dot = 2 * P.K * s * c * alpha_dot
    varpi_dot = (P.m22 * P.m33 / P.m23 * s / c**2 + P.m23 * s) * alpha_dot
    tracking = z1 * z1d + P.m11(a) * z2 * z2d + 0.5 * m11_dot * z2**2 + z3 * z3d + varpi(a) * z4 * z4d
    tracking += 0.5 * varpi_dot * z4**2
    error = x - ctrl.true_state
    parameters = float(np.sum(error * out.x_dot / ctrl.gains))
    target = -(cfg.c1 * z1**2 + cfg.c2 * z2**2 + cfg.c3 * z3**2 + cfg.c4 * z4**2)
    # Our V (docs/controller.md): 1/2 z1^2 + 1/2 m11 z2^2 + 1/2 z3^2 + 1/2 varpi z4^2 + 1/2 sum x~^2 / Gamma.
    value = 0.5 * (z1**2 + P.m11(a) * z2**2 + z3**2 + varpi(a) * z4**2) + 0.5 * float(np.sum(error**2 / ctrl.gains))
    assert out.lyapunov == pytest.approx(value, rel=1e-12), "the reported Lyapunov value"
    return tracking + parameters, target, 0.5 * m11_dot * z2**2 + 0.5 * varpi_dot * z4**2


def test_full_regressor_gives_exact_lyapunov_decrease_on_the_full_model():
    ctrl = AdaptiveBackstepping(P, BacksteppingConfig(law="full"))
    for zeta, zd, _, rng in random_states(200, seed=1):
        x = ctrl.true_state * rng.uniform(0.3, 1.7, len(ctrl.true_state))
        rate, target, _ = lyapunov_rate(ctrl, "full", zeta, zd, random_reference(rng), x)  # every derivative used
        assert rate == pytest.approx(target, rel=1e-7, abs=1e-7)


@pytest.mark.parametrize("normalised", [False, True])
def test_weighted_law_on_paper_model_decreases_up_to_the_terms_it_neglects(normalised):
    # Ours treats m11 and varpi in V as constants: V_dot is -sum c z^2 plus 1/2 m11_dot z2^2 + 1/2 varpi_dot z4^2.
    ctrl = AdaptiveBackstepping(P, BacksteppingConfig(law="weighted", normalised_gains=normalised))
    for zeta, zd, _, rng in random_states(200, seed=2):
        x = ctrl.true_state.copy()
        x[[2, 7]] = [P.m11(zeta[2]), varpi(zeta[2])]  # exact at this tilt
        x = x * rng.uniform(0.3, 1.7, len(x))
        ctrl.true_state[[2, 7]] = [P.m11(zeta[2]), varpi(zeta[2])]
        rate, target, neglected = lyapunov_rate(ctrl, "paper", zeta, zd, random_reference(rng), x)
        assert rate == pytest.approx(target + neglected, rel=1e-7, abs=1e-7)


def test_flipping_the_tilt_sign_is_caught_by_the_identity():
    # The same check fails for the sign error the issue warns about (heading-loop signs copied to the tilt loop).
    ctrl = AdaptiveBackstepping(P, BacksteppingConfig(law="full"))
    ref = RampHeading(rate_rad_s=0.4)
    original = ctrl.output

    def wrong_sign(*args):
        out = original(*args)
        return out._replace(tau=out.tau * np.array([1.0, -1.0]))

    ctrl.output = wrong_sign
    zeta, zd, _, rng = next(random_states(1, seed=5))
    rate, target, _ = lyapunov_rate(ctrl, "full", zeta, zd, ref(1.0), ctrl.true_state.copy())
    assert rate != pytest.approx(target, rel=1e-3)


def test_mixer_round_trip_and_saturation_flags():
    mixer = Mixer(P.R, P.D, P.tau_max)
    rng = np.random.default_rng(0)
    for _ in range(100):
        tau1, tau2 = rng.uniform(-10, 10), rng.uniform(-200, 200)
        assert mixer.to_generalized(*mixer.to_wheels(tau1, tau2)) == pytest.approx((tau1, tau2))
    # B1 of the paper: tau1 = D (tau_r - tau_l) / (2R), tau2 = (tau_l + tau_r) / R.
    assert mixer.to_generalized(1.0, 3.0) == pytest.approx((P.D * 2 / (2 * P.R), 4 / P.R))
    tl, tr, sl, sr = mixer.saturate(25.0, -3.0)
    assert (tl, tr, sl, sr) == (P.tau_max, -3.0, True, False)


def test_lqr_gain_equals_the_one_of_a_hand_linearisation():
    # Forward/tilt of the full model at rest upright, by hand from the robot's numbers (docs/model.md):
    #   m22 v' + ML a''  =  tau2      - 2B/R (v/R - a')     (wheel force, hinge friction on the wheels)
    #   ML v' + m33 a'' = -R tau2 + 2B (v/R - a') + ML g a  (the motors' reaction on the body, gravity)
    # with m22 = M + 2m + 2Ja/R^2, m33 = M L^2 + Iyy worked by hand from the MJCF (tests/hand.py).
    from controllers.lqr import Lqr
    from wipmj import catalog

    R, B, g, m22, ML, m33 = hand.R, hand.B, hand.G, hand.M22, hand.ML, hand.M33
    mass = np.array([[m22, ML], [ML, m33]])
    # rows: generalized force on (v, alpha) per unit of (alpha, alpha_dot, v) and of tau2
    force_x = np.array([[0.0, 2 * B / R, -2 * B / R**2], [ML * g, -2 * B, 2 * B / R]])
    force_u = np.array([[1.0], [-R]])
    acc_x, acc_u = np.linalg.solve(mass, force_x), np.linalg.solve(mass, force_u)
    A = np.array([[0.0, 1.0, 0.0], acc_x[1], acc_x[0]])
    Bm = np.array([[0.0], acc_u[1], acc_u[0]])
    A_code, B_code = catalog.linearise_forward_tilt(P)
    np.testing.assert_allclose(A_code, A, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(B_code, Bm, rtol=1e-6, atol=1e-10)
    lqr = catalog.make_controller("lqr", P)
    # The weights and heading gains docs/controller.md gives: "(Q = diag(100, 1, 10), R = 0.01);
    # heading tau1 = m11(0)(theta_dd_d - 25 e - 10 e_dot)".
    doc = (Path(__file__).parents[1] / "docs" / "controller.md").read_text()
    q = re.search(r"Q = diag\(([\d.]+), ([\d.]+), ([\d.]+)\), R = ([\d.]+)\)", doc)
    kp, kd = map(float, re.search(r"θ̈d − ([\d.]+) e − ([\d.]+) ė", doc).groups())
    Q, Rw = np.diag([float(x) for x in q.groups()[:3]]), float(q.group(4))
    P_hand = scipy.linalg.solve_continuous_are(A, Bm, Q, np.array([[Rw]]))
    np.testing.assert_allclose(lqr.K, (Bm.T @ P_hand).ravel() / Rw, rtol=1e-5)
    # The controller's output on a state, by hand: tau2 = -K [alpha - alpha_d, alpha_dot - alpha_dot_d, v - v_d].
    ref = Reference(theta=(0.2, 0.4, 0.1, 0.0), alpha=(0.01, 0.02, 0.0, 0.0), v_d=0.3)
    out = lqr.output(0.0, np.array([0.25, 1.0, 0.05]), np.array([0.3, 0.5, -0.1]), ref, lqr.initial_state())
    x = np.array([0.05 - 0.01, -0.1 - 0.02, 0.5 - 0.3])
    assert out.tau[1] == pytest.approx(-lqr.K @ x)
    assert out.tau[0] == pytest.approx(P.m11_upright * (0.1 - kp * 0.05 - kd * (0.3 - 0.4)))
    assert out.lyapunov == pytest.approx(0.5 * x @ P_hand @ x, rel=1e-5) and len(out.x_dot) == 0
    assert len(lqr.initial_state()) == lqr.n_adaptive == 0
    # The optimal gain makes the closed loop stable, and the cost x0^T P x0 of the closed loop is what
    # integrating x^T Q x + R u^2 along it gives (an independent check of P and of K = R^-1 B^T P).
    K = lqr.K.reshape(1, 3)
    closed = A - Bm @ K
    assert np.all(np.linalg.eigvals(closed).real < 0)
    x0, dt = np.array([0.1, 0.0, 0.0]), 1e-3
    step = scipy.linalg.expm(closed * dt)
    xs = [x0]
    for _ in range(30000):
        xs.append(step @ xs[-1])
    xs = np.array(xs)
    cost = np.trapezoid(np.einsum("ti,ij,tj->t", xs, Q, xs) + Rw * (xs @ K.ravel()) ** 2, dx=dt)
    assert cost == pytest.approx(x0 @ lqr.P @ x0, rel=1e-4)

    def cost_of(gain):  # x0^T X x0 with (A - B k)^T X + X (A - B k) = -(Q + k^T R k)
        a = A - Bm @ gain
        assert np.all(np.linalg.eigvals(a).real < 0)  # the formula holds for a stable loop only
        return x0 @ scipy.linalg.solve_continuous_lyapunov(a.T, -(Q + Rw * gain.T @ gain)) @ x0

    # ... and no nearby gain does better: each gain perturbed either way costs more.
    assert cost_of(K) == pytest.approx(cost, rel=1e-4)
    for dk in np.eye(3):
        for sign in (1, -1):
            assert cost_of(K + sign * 0.05 * np.abs(K).max() * dk) > cost
    assert Lqr(A, Bm, 1.0).K == pytest.approx(lqr.K, rel=1e-5)


def test_lqr_law_by_hand():
    # tau2 = -K x with x = [alpha - alpha_d, alpha_dot - alpha_dot_d, v - v_d]; tau1 = m11 (theta_dd_d
    # - kp e - kd e_dot); lyapunov x^T P x / 2.
    k, p = np.array([2.0, 3.0, 5.0]), np.array([[1.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 4.0]])
    tau1, tau2, lyap = laws.lqr_law(
        k, p, 1.5, 25.0, 10.0, 0.3, 0.2, 0.7, 0.1, -0.4, (0.1, 0.4, 0.05, 0.0), (0.02, 0.1, 0.0, 0.0), 0.5
    )
    x = np.array([0.08, -0.5, 0.2])
    assert tau2 == pytest.approx(-(2 * 0.08 - 3 * 0.5 + 5 * 0.2))
    assert tau1 == pytest.approx(1.5 * (0.05 - 25 * 0.2 - 10 * (0.2 - 0.4)))
    assert lyap == pytest.approx(0.5 * (0.08**2 + 2 * 0.5 * 0.08 * -0.5 + 2 * 0.25 + 4 * 0.04))
    assert lyap == pytest.approx(0.5 * x @ p @ x)


def test_speed_filter_by_hand():
    # Raw tilt command clip(k_v (v_d - v), +-alpha_max), then a_ddd = w^3 (raw - a) - 3 w^2 a_d - 3 w a_dd.
    a_dot, a_ddot, a_dddot = laws.speed_filter(0.5, 2.0, 0.1, 1.0, 0.8, 0.02, 0.3, -0.4)
    assert (a_dot, a_ddot) == (0.3, -0.4)
    assert a_dddot == pytest.approx(8 * (0.1 - 0.02) - 12 * 0.3 + 6 * 0.4)  # raw = 0.5 * 0.2 = 0.1
    assert laws.speed_filter(0.5, 2.0, 0.05, 1.0, 0.8, 0.0, 0.0, 0.0)[2] == pytest.approx(8 * 0.05)  # clipped
    assert laws.speed_filter(0.5, 2.0, 0.05, -1.0, 0.8, 0.0, 0.0, 0.0)[2] == pytest.approx(-8 * 0.05)
    assert laws.speed_filter(0.5, 2.0, 0.5, 0.0, 0.4, 0.0, 0.0, 0.0)[2] == pytest.approx(8 * -0.2)


def test_safeguards_and_configuration_by_hand():
    # docs/controller.md, "Safeguards": bounds keep m11_hat, varpi_hat >= 10 % of their true values;
    # leakage sigma adds -sigma (x - x0); estimates start at initial_fraction of the true values.
    truth = paper_truth(0.0)
    plain = AdaptiveBackstepping(P, BacksteppingConfig())
    np.testing.assert_allclose(plain.initial_state(), 0.5 * truth)
    # The gains docs/controller.md gives: "c1 = c2 = 3, c3 = 10, c4 = 20 [1/s], Γ = γ = 1, Λ = λ = 2".
    doc = (Path(__file__).parents[1] / "docs" / "controller.md").read_text()
    c12, c3, c4 = map(float, re.search(r"c1 = c2 = ([\d.]+), c3 = ([\d.]+), c4 = ([\d.]+) \[1/s\]", doc).groups())
    heading, tilt = map(float, re.search(r"Γ = γ = ([\d.]+), Λ = λ = ([\d.]+)", doc).groups())
    cfg = plain.config
    assert (cfg.c1, cfg.c2, cfg.c3, cfg.c4) == (c12, c12, c3, c4)
    np.testing.assert_allclose(plain.gains, [heading] * 3 + [tilt] * 5)
    np.testing.assert_allclose(plain.true_parameters(0.3)[[2, 7]], [P.m11(0.3), varpi(0.3)])
    both = plain.true_parameters(np.array([0.0, 0.3]))  # one column per tilt
    np.testing.assert_allclose(both, np.column_stack([truth, plain.true_parameters(0.3)]))
    low = truth * 0.01
    np.testing.assert_array_equal(plain.project(low.copy()), low)  # no bounds in the paper's form
    bounded = AdaptiveBackstepping(P, BacksteppingConfig(bounds=True))
    expected = low.copy()
    expected[[2, 7]] = 0.1 * truth[[2, 7]]
    np.testing.assert_allclose(bounded.project(low.copy()), expected)
    high = truth * 3.0
    np.testing.assert_array_equal(bounded.project(high.copy()), high)
    full = AdaptiveBackstepping(P, BacksteppingConfig(law="full"))
    x = full.initial_state()
    x[-1] = -0.2
    assert full.project(x)[-1] == 0.0 and full.inertia_indices() == [0, 4, 12]
    # The full law's gains are normalised: Gamma_i = gamma x0_i^2.
    heading = np.arange(13) < 4
    np.testing.assert_allclose(full.gains, np.where(heading, 1.0, 2.0) * full.initial_state() ** 2)
    assert np.all(AdaptiveBackstepping(P, BacksteppingConfig(adapt=False)).gains == 0.0)
    leaky = AdaptiveBackstepping(P, BacksteppingConfig(leakage=0.05))
    zeta, zd, ref = np.array([0.1, 0.0, 0.05]), np.array([0.2, 0.1, -0.3]), Reference((0.0, 0.4, 0.0, 0.0), (0.0,) * 4)
    x = plain.initial_state() * 1.3
    diff = leaky.output(0.0, zeta, zd, ref, x).x_dot - plain.output(0.0, zeta, zd, ref, x).x_dot
    np.testing.assert_allclose(diff, -0.05 * (x - plain.initial_state()), rtol=1e-12)
    fixed = AdaptiveBackstepping(P, BacksteppingConfig(adapt=False, leakage=0.05, initial_fraction=1.0))
    assert np.all(fixed.output(0.0, zeta, zd, ref, x).x_dot == 0.0)  # adaptation off: nothing moves
    np.testing.assert_allclose(fixed.initial_state(), truth)


def test_the_tracking_errors_and_the_full_laws_constant_parameters():
    # errors() gives z1..z4 of the paper's definitions (19)-(21), (39)-(41); the full law's true
    # parameters are constants (no m11(alpha) or varpi(alpha) entries to refresh).
    ctrl = AdaptiveBackstepping(P, BacksteppingConfig())
    zeta, zd = np.array([0.3, 1.0, 0.05]), np.array([0.2, 0.5, -0.1])
    ref = Reference((0.1, 0.4, 0.0, 0.0), (0.01, 0.02, 0.0, 0.0))
    c1, c3 = ctrl.config.c1, ctrl.config.c3
    z = ctrl.errors(zeta, zd, ref.theta, ref.alpha, ctrl.initial_state())
    expected = (0.3 - 0.1, 0.2 - 0.4 + c1 * 0.2, 0.05 - 0.01, -0.1 - 0.02 + c3 * 0.04)
    np.testing.assert_allclose(z, expected, rtol=1e-12)
    full = AdaptiveBackstepping(P, BacksteppingConfig(law="full"))
    np.testing.assert_array_equal(full.true_parameters(0.3), full.true_state)
