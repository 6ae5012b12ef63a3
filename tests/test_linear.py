"""api.linearize against MuJoCo's own finite-difference linearisation (mjd_transitionFD) of the
robot standing upright at rest on the ground (issue 30): an independent source, the contact
physics, for the full model's A and B, hinge friction and armature included."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import scipy.linalg

from wipmj import api
from wipmj.robot import plants
from wipmj.scenario import load


@pytest.fixture(scope="module", params=["wip.xml", "a heavier, taller, wider robot"])
def mujoco_step(request, tmp_path_factory):
    """(Ad, Bd) of one MuJoCo step in the tangent space (2 nv states, the wheel actuators as inputs),
    the lift of each reduced coordinate into it (as the plant sets a state), and the plant."""
    from tests.conftest import variant_xml

    path = None
    if request.param != "wip.xml":
        path = tmp_path_factory.mktemp("robot") / "variant.xml"
        path.write_text(variant_xml())
    plant = plants.make_plant("mujoco", path, load("paper"))
    plant.robot = api.load_robot(path)
    m, d = plant.model, plant.data
    plant.reset(np.zeros(3), np.zeros(3))
    q0, v0 = d.qpos.copy(), d.qvel.copy()
    A, B = np.zeros((2 * m.nv, 2 * m.nv)), np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, A, B, None, None)

    def lift(zeta, zeta_dot, eps=1e-6):
        plant.reset(eps * np.asarray(zeta, float), eps * np.asarray(zeta_dot, float))
        dq = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, dq, 1.0, q0, d.qpos)
        return np.concatenate([dq, d.qvel - v0]) / eps

    return A, B, lift, plant


def reduced(mujoco_step, lifts, readout, wheels):
    """Ad, Bd of the reduced state: C A E, C B w (C reads MuJoCo's coordinates, E lifts the state)."""
    A, B, lift, plant = mujoco_step
    nv, r = plant.model.nv, plant.idx.root_dof
    E = np.column_stack([lift(*x) for x in lifts])
    C = np.zeros((len(readout), 2 * nv))
    for row, column in enumerate(readout):
        C[row, column(nv, r)] = 1.0
    np.testing.assert_allclose(C @ E, np.eye(len(readout)), atol=1e-6)  # the conventions agree
    return C @ A @ E, C @ B @ np.array(wheels).reshape(2, 1)


def compare(Ad, Bd, A, B, dt, kinematic_rows):
    """MuJoCo's step is semi-implicit Euler; its acceleration rows are (Ad - I)/dt to O(dt)."""
    n = len(A)
    rows = [i for i in range(n) if i not in kinematic_rows]
    np.testing.assert_allclose(((Ad - np.eye(n)) / dt)[rows], A[rows], rtol=0.02, atol=1e-3)
    np.testing.assert_allclose((Bd / dt)[rows], B[rows], rtol=0.02)
    for i in kinematic_rows:  # the position rows: x_i' = the velocity, one step later
        assert np.argmax(np.abs(Ad[i] - np.eye(n)[i])) == np.argmax(np.abs(A[i]))


def test_the_forward_and_tilt_subsystem_is_mujocos(mujoco_step):
    p = mujoco_step[3].params
    lin = api.linearize(mujoco_step[3].robot)
    # x = [alpha, alpha_dot, v]: pitch about the body's y, its rate, the forward speed
    Ad, Bd = reduced(
        mujoco_step,
        [([0, 0, 1], [0, 0, 0]), ([0, 0, 0], [0, 0, 1]), ([0, 0, 0], [0, 1, 0])],
        [lambda nv, r: r + 4, lambda nv, r: nv + r + 4, lambda nv, r: nv + r],
        [0.5 * p.R, 0.5 * p.R],  # u = tau2: each wheel R tau2 / 2
    )
    compare(Ad, Bd, lin.A_forward, lin.B_forward, p.dt, kinematic_rows=[0])
    assert lin.A_forward[1, 0] > 0 and lin.A_forward[1, 1] < 0  # unstable upright, damped by the hinge friction


def test_the_heading_subsystem_is_mujocos(mujoco_step):
    p = mujoco_step[3].params
    lin = api.linearize(mujoco_step[3].robot)
    Ad, Bd = reduced(
        mujoco_step,
        [([1, 0, 0], [0, 0, 0]), ([0, 0, 0], [1, 0, 0])],
        [lambda nv, r: r + 5, lambda nv, r: nv + r + 5],
        [-p.R / p.D, p.R / p.D],  # u = tau1: the wheels -/+ R tau1 / D
    )
    compare(Ad, Bd, lin.A_heading, lin.B_heading, p.dt, kinematic_rows=[0])
    assert lin.A_heading[1, 1] < 0  # friction and armature damp the yaw rate


def test_the_discrete_pair_is_the_zero_order_hold_of_the_continuous_one():
    lin = api.linearize(rate_hz=100.0)
    dt = 0.01
    for A, B, Ad, Bd in ((lin.A_forward, lin.B_forward, lin.Ad_forward, lin.Bd_forward),
                         (lin.A_heading, lin.B_heading, lin.Ad_heading, lin.Bd_heading)):  # fmt: skip
        np.testing.assert_allclose(Ad, scipy.linalg.expm(A * dt), rtol=1e-12)
        # Bd = integral of expm(A s) B over the period, by the trapezoidal rule on a fine grid
        s = np.linspace(0.0, dt, 2001)
        integrand = np.array([scipy.linalg.expm(A * si) @ B for si in s])
        np.testing.assert_allclose(Bd, np.trapezoid(integrand, s, axis=0), rtol=1e-6)
    assert api.linearize().Ad_forward is None
    with pytest.raises(ValueError, match="rate_hz 0"):
        api.linearize(rate_hz=0)


def test_the_example_designed_from_it_balances_on_mujoco():
    example = Path(__file__).resolve().parents[1] / "examples" / "dlqr.py"
    result = api.run("paper", controller=f"{example}:Dlqr", duration_s=3.0)
    assert result.summary["converged"] and result.summary["t_converge_s"] < 2.0
