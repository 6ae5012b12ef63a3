"""Parameters come from the compiled MJCF, by name, for any robot with the wipmj naming."""

import math

import mujoco
import pytest

from tests import hand
from wipmj.robot import model


def test_default_robot_parameters_match_the_design_card():
    p = model.extract_params(model.load_model())
    # Design values (issue 2): M 20 kg, L 0.4 m, R 0.2 m, m 2 kg, D 0.6 m, 20 N m motors, mu 1.
    assert (p.M, p.L, p.R, p.m, p.D, p.tau_max, p.mu) == pytest.approx((20, 0.4, 0.2, 2, 0.6, 20, 1))
    # Uniform disc of half-thickness 0.025 m: spin m R^2 / 2, diameter m (3 R^2 + h^2) / 12.
    assert (p.Ja, p.Jd) == pytest.approx((hand.JA, hand.JD))
    # Box 0.2 x 0.5 x 0.8 m: I = M (b^2 + c^2) / 12 about each axis.
    assert (p.Ixx, p.Iyy, p.Izz) == pytest.approx(hand.box_inertia())
    assert p.g == pytest.approx(9.81) and p.dt == pytest.approx(1e-3)


def test_variant_robot_gets_its_own_parameters(variant_path):
    p = model.extract_params(model.load_model(variant_path))
    assert (p.M, p.L, p.R, p.m, p.D, p.B, p.tau_max) == pytest.approx((60, 0.8, 0.25, 3, 0.7, 0.1, 30))
    assert p.Iyy == pytest.approx(60 * ((2 * 0.15) ** 2 + (2 * 0.8) ** 2) / 12)
    assert p.Ja == pytest.approx(3 * 0.25**2 / 2)
    assert p.m22 == pytest.approx(60 + 2 * 3 + 2 * p.Ja / 0.25**2)


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(model.ModelError, match="not found"):
        model.load_model(tmp_path / "nope.xml")


def test_xml_mujoco_rejects_is_a_model_error(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='sphere'/></worldbody")
    with pytest.raises(model.ModelError, match="MuJoCo rejected"):
        model.load_model(bad)


@pytest.mark.parametrize("name", ["imu_gyro", "enc_left_vel", "tau_right", "wheel_left"])
def test_missing_names_are_listed(tmp_path, name):
    from tests.conftest import variant_xml

    xml = variant_xml().replace(f'name="{name}"', f'name="{name}_renamed"')
    path = tmp_path / "renamed.xml"
    path.write_text(xml)
    with pytest.raises(model.ModelError) as err:
        model.load_model(path)
    assert f"'{name}'" in str(err.value) and "missing" in str(err.value)


def test_sphere_collider_and_free_joint_at_axle():
    m = model.load_model()
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pendulum")
    assert m.body_ipos[body][2] == pytest.approx(0.4)
    assert math.isclose(model.extract_params(m).R, 0.2)
