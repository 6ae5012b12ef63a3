"""Generalized forces <-> wheel torques, by the paper's input matrix worked by hand:
B1 tau = [D (tau_r - tau_l) / (2R), (tau_l + tau_r) / R], and the clip at the motor limit."""

import pytest

from wipmj.robot import mixer
from wipmj.robot.mixer import Mixer

R, D, LIM = 0.2, 0.6, 20.0


def test_wheel_torques_of_a_pure_turn_and_a_pure_push():
    m = Mixer(R, D, LIM)
    # tau1 = 3 N m of yaw: the right wheel pushes, the left pulls, each R tau1 / D = 1 N m.
    assert m.to_wheels(3.0, 0.0) == pytest.approx((-1.0, 1.0))
    # tau2 = 50 N forward: each wheel R tau2 / 2 = 5 N m.
    assert m.to_wheels(0.0, 50.0) == pytest.approx((5.0, 5.0))
    assert m.to_generalized(-1.0, 1.0) == pytest.approx((3.0, 0.0))
    assert m.to_generalized(4.0, 6.0) == pytest.approx((D * 2.0 / (2 * R), 10.0 / R))


def test_each_wheel_is_clipped_at_the_limit_and_flagged():
    m = Mixer(R, D, LIM)
    assert m.saturate(-30.0, 25.0) == (-20.0, 20.0, True, True)
    assert m.saturate(30.0, -25.0) == (20.0, -20.0, True, True)
    assert m.saturate(-19.0, 19.5) == (-19.0, 19.5, False, False)
    assert m.saturate(-20.0, 20.0) == (-20.0, 20.0, False, False)  # at the limit, not beyond it
    assert m.saturate(5.0, -21.0) == (5.0, -20.0, False, True)


def test_the_inverse_by_hand_in_the_compiled_and_plain_forms():
    # 2 N m left, 5 N m right on R = 0.2 m wheels D = 0.6 m apart: yaw 0.6 * 3 / 0.4 = 4.5 N m, forward 7 / 0.2 = 35 N.
    assert mixer.to_generalized(0.2, 0.6, 2.0, 5.0) == pytest.approx((4.5, 35.0))
    assert mixer.Mixer(0.2, 0.6, 20.0).to_generalized(2.0, 5.0) == pytest.approx((4.5, 35.0))
