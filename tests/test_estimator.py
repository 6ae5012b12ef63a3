"""The state estimator against rolling kinematics worked by hand (docs/model.md): sensors of a known
motion in, the motion out."""

import math

import numpy as np
import pytest

from wipmj.loop import engine, records
from wipmj.robot import rolling
from wipmj.robot.estimator import estimate, nearest_turn

R = 0.2


class Estimator:
    """The loop's estimate stage (engine.estimate), run as Python on one reading after another."""

    def __init__(self, R: float, theta0: float = 0.0):
        self.c = {"R": R, "theta0": theta0}
        self.s = records.as_dict(records.new(records.STATE))

    def update(self, y) -> tuple[tuple, tuple]:
        engine.estimate(self.c, self.s, np.asarray(y, dtype=float))
        e = self.s["estimate"].tolist()
        return tuple(e[:3]), tuple(e[3:])


def sensors(theta, alpha, omega, alpha_dot, phi=(0.0, 0.0), phi_dot=(0.0, 0.0)):
    """What a body at heading theta, tilt alpha, turning at omega and pitching at alpha_dot reads:
    the body-frame gyro is Ry(alpha)^T (0, 0, omega) + (0, alpha_dot, 0); encoders are relative."""
    gyro = (-math.sin(alpha) * omega, alpha_dot, math.cos(alpha) * omega)
    return [*gyro, *rolling.quat_yaw_pitch_roll(theta, alpha), *phi, *phi_dot, 0.0, 0.0, 9.81]


def test_rates_from_the_gyro_and_encoders():
    # Rolling at 0.5 m/s: the wheels turn at v / R = 2.5 rad/s in the world, i.e. 2.5 - alpha_dot
    # relative to a body pitching at alpha_dot = 0.3 rad/s.
    y = sensors(0.7, 0.2, omega=0.4, alpha_dot=0.3, phi_dot=(2.5 - 0.3 - 0.1, 2.5 - 0.3 + 0.1))
    theta, s, alpha, omega, v, alpha_dot = estimate(R, y, 0.0, 0.0)
    assert (theta, alpha) == pytest.approx((0.7, 0.2), abs=1e-12)
    assert (omega, v, alpha_dot) == pytest.approx((0.4, 0.5, 0.3), abs=1e-12)


def test_distance_is_the_wheels_world_rotation_since_the_start():
    # Start: tilted 0.1 rad, encoders at (1.0, 3.0). Later: tilted -0.05, encoders at (1.8, 3.6):
    # the mean relative angle grew by 0.7 rad and the body pitched by -0.15, so the wheels turned
    # 0.55 rad in the world and the axle moved 0.55 R = 0.11 m.
    est = Estimator(R)
    zeta, _ = est.update(sensors(0.0, 0.1, 0.0, 0.0, phi=(1.0, 3.0)))
    assert zeta == pytest.approx((0.0, 0.0, 0.1), abs=1e-12)
    zeta, _ = est.update(sensors(0.0, -0.05, 0.0, 0.0, phi=(1.8, 3.6)))
    assert zeta[1] == pytest.approx(0.55 * R, abs=1e-12) and zeta[2] == pytest.approx(-0.05, abs=1e-12)


def test_heading_starts_in_the_reference_frame_and_unwraps():
    assert nearest_turn(0.1, 2 * math.pi + 0.3) == pytest.approx(2 * math.pi + 0.1)
    assert nearest_turn(0.1, -2 * math.pi) == pytest.approx(-2 * math.pi + 0.1)
    assert nearest_turn(-3.0, 3.0) == pytest.approx(2 * math.pi - 3.0)  # nearer 3.0 than -3.0 is
    assert nearest_turn(0.1, 4 * math.pi + 0.2) == pytest.approx(4 * math.pi + 0.1)  # two turns away
    assert nearest_turn(-0.1, -6 * math.pi) == pytest.approx(-6 * math.pi - 0.1)
    est = Estimator(R, theta0=4.0)  # the robot starts at 4.0 rad: its AHRS reads 4.0 - 2 pi
    headings = [est.update(sensors(th, 0.0, 0.0, 0.0))[0][0] for th in np.linspace(4.0, 10.0, 61)]
    np.testing.assert_allclose(headings, np.linspace(4.0, 10.0, 61), atol=1e-9)  # through +-pi and 2 pi
    est = Estimator(R)
    down = [est.update(sensors(th, 0.0, 0.0, 0.0))[0][0] for th in np.linspace(0.0, -7.0, 71)]
    np.testing.assert_allclose(down, np.linspace(0.0, -7.0, 71), atol=1e-9)


def test_without_a_reference_heading_the_start_is_taken_as_read():
    # theta0 = 0 by default: an AHRS reading 2.5 rad is heading 2.5 (the nearest turn to 0), and -2.5 is -2.5.
    for th in (2.5, -2.5, 3.1):
        assert Estimator(R).update(sensors(th, 0.0, 0.0, 0.0))[0][0] == pytest.approx(th)
