"""Sensor noise, quantisation and the sensor and actuator faults, each against a value worked by hand."""

import math

import numpy as np
import pytest

from wipmj import rolling, scenario, sensors, timeline
from wipmj.faults import Faults, control_decimation
from wipmj.sensors import SensorModel, SensorNoise


def reading(theta=0.3, alpha=0.05, enc=(0.0123, -0.0123), rates=(1.5, -0.5), gyro=(0.01, 0.02, 0.03)):
    """A sensor vector of a body at heading theta, tilt alpha (quaternion by MuJoCo's own product)."""
    return np.array([*gyro, *rolling.quat_yaw_pitch_roll(theta, alpha), *enc, *rates, 0.0, 0.0, 9.81])


def test_ideal_sensors_pass_the_reading_through_untouched():
    y = reading()
    assert SensorNoise().ideal and SensorNoise(seed=7).ideal and not SensorNoise(gyro_bias_rad_s=1e-9).ideal
    assert SensorModel(SensorNoise(seed=3)).corrupt(y) is y


def test_encoder_quantisation_counts_by_hand():
    # 1000 counts per turn: one count is 2 pi / 1000 = 6.2832 mrad. 0.0123 rad is 1.958 counts -> 2
    # counts; -0.0123 -> -2 counts; 0.0031 rad (0.49 counts) -> 0. Nothing else changes.
    y = reading(enc=(0.0123, -0.0031))
    out = SensorModel(SensorNoise(encoder_counts_per_rev=1000)).corrupt(y)
    assert out[7] == pytest.approx(2 * 2 * math.pi / 1000, abs=1e-15) and out[8] == 0.0
    out = SensorModel(SensorNoise(encoder_counts_per_rev=1000)).corrupt(reading(enc=(-0.0123, 0.0)))
    assert out[7] == pytest.approx(-2 * 2 * math.pi / 1000, abs=1e-15)
    np.testing.assert_array_equal(np.delete(out, [7, 8]), np.delete(reading(enc=(-0.0123, 0.0)), [7, 8]))
    # 16 counts per turn: 1 rad is 2.546 counts -> 3 counts = 3 pi / 8.
    out = SensorModel(SensorNoise(encoder_counts_per_rev=16)).corrupt(reading(enc=(1.0, 1.0)))
    assert out[7] == out[8] == pytest.approx(3 * math.pi / 8, abs=1e-15)


def test_gyro_bias_adds_to_every_axis_and_nothing_else():
    y = reading()
    out = SensorModel(SensorNoise(gyro_bias_rad_s=0.004)).corrupt(y)
    np.testing.assert_allclose(out[:3], y[:3] + 0.004, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out[3:], y[3:])


def test_pitch_bias_tilts_the_orientation_by_that_angle_about_the_body_axis():
    # A 2 degree AHRS pitch error on a body at heading 0.3, tilt 0.05 reads as tilt 0.05 + 2 deg at
    # the same heading: the quaternion of Rz(0.3) Ry(0.05 + 2 deg), by MuJoCo's quaternion product.
    out = SensorModel(SensorNoise(pitch_bias_deg=2.0)).corrupt(reading())
    expected = rolling.quat_yaw_pitch_roll(0.3, 0.05 + math.radians(2.0))
    np.testing.assert_allclose(out[3:7], expected, atol=1e-15)
    y = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    sensors.pitch_offset(y, 0.5)  # from the identity: (cos 0.25, 0, sin 0.25, 0)
    np.testing.assert_allclose(y[3:], [math.cos(0.25), 0.0, math.sin(0.25), 0.0], atol=1e-16)


def test_noise_has_the_stated_standard_deviation_on_the_stated_channels():
    n = 20000
    model = SensorModel(SensorNoise(gyro_noise_rad_s=0.01, encoder_rate_noise_rad_s=0.2, pitch_noise_deg=0.5, seed=1))
    y = reading(theta=0.0, alpha=0.0)
    out = np.array([model.corrupt(y) for _ in range(n)])
    tilt = np.array([rolling.yaw_pitch(q)[1] for q in out[:, 3:7]])
    # The sample std of n normal draws is within 3.5 % of sigma with probability > 0.9999 (n = 2e4).
    for col, sigma in [(0, 0.01), (1, 0.01), (2, 0.01), (9, 0.2), (10, 0.2)]:
        assert out[:, col].std() == pytest.approx(sigma, rel=0.035), col
        assert abs(out[:, col].mean() - y[col]) < 5 * sigma / math.sqrt(n), col
    assert np.degrees(tilt).std() == pytest.approx(0.5, rel=0.035)
    assert abs(np.corrcoef(out[:, 9], out[:, 10])[0, 1]) < 0.05  # independent draws per wheel
    np.testing.assert_array_equal(out[:, 7:9], np.broadcast_to(y[7:9], (n, 2)))  # encoders: no noise
    np.testing.assert_array_equal(out[:, 11:], np.broadcast_to(y[11:], (n, 3)))  # accelerometer: none


def test_an_imu_bias_step_starts_at_its_time_with_its_gyro_and_pitch_offsets():
    f = Faults({"imu_bias_step": {"t_s": 1.0, "pitch_deg": -3.0, "gyro_rad_s": 0.05}}, 1e-3)
    y = reading()
    assert f.sensors(0.999, y) is y
    out = f.sensors(1.0, y)
    np.testing.assert_allclose(out[:3], y[:3] + 0.05, atol=1e-15)
    np.testing.assert_allclose(out[3:7], rolling.quat_yaw_pitch_roll(0.3, 0.05 - math.radians(3.0)), atol=1e-15)
    np.testing.assert_array_equal(out[7:], y[7:])
    np.testing.assert_array_equal(y, reading())  # the plant's own reading is not changed


def test_a_sensor_dropout_lasts_its_duration():
    f = Faults({"sensor_fault": {"t_s": 1.0, "duration_s": 0.5, "mode": "zero"}}, 1e-3)
    y = reading()
    assert f.sensors(0.99, y) is y and f.sensors(1.5, y) is y  # [t_s, t_s + duration)
    out = f.sensors(1.0, y)
    assert list(out) == [0.0, 0.0, 0.0, 1.0] + [0.0] * 10  # identity orientation, nothing else


def test_a_weak_left_motor_scales_only_the_left_wheel_from_its_time():
    f = Faults({"motor_fault": {"t_s": 2.0, "wheel": "left", "torque_factor": 0.5}}, 1e-3)
    assert f.motor_output(1.999, 4.0, -6.0) == (4.0, -6.0)
    assert f.motor_output(2.0, 4.0, -6.0) == f.motor_output(9.5, 4.0, -6.0) == (2.0, -6.0)  # and on


def test_an_actuator_delay_sends_zero_torque_until_its_first_command_arrives():
    f = Faults({"actuator_delay": {"periods": 2}}, 1e-3)
    assert [f.delayed(float(i), -float(i)) for i in range(1, 5)] == [(0.0, 0.0), (0.0, 0.0), (1.0, -1.0), (2.0, -2.0)]


def test_a_rate_drop_lengthens_the_control_period():
    # 100 Hz control on a 1 ms step is every 10 steps; a drop to 20 Hz makes it every 50 steps;
    # a "drop" to 400 Hz cannot speed the controller up.
    f = Faults({"rate_drop": {"t_s": 3.0, "control_rate_hz": 20.0}}, 1e-3)
    assert f.decimation(2.99, 10) == 10 and f.decimation(3.0, 10) == f.decimation(7.5, 10) == 50
    assert control_decimation(400.0, 1e-3, 10) == 10 and control_decimation(30.0, 1e-3, 10) == 33


def test_a_kick_starts_at_its_step_and_ends_after_its_duration():
    # 40 N lateral from 6 s for 0.2 s on a 1 ms step: on at step 6000, off at step 6200.
    def edges(kick: str, steps):
        text = scenario.load("paper").source_text.replace("[reference]", f"[kick]\n{kick}\n\n[reference]")
        tl = timeline.build(scenario.parse(text, "test"), 1e-3)
        return {k: e for k in steps if (e := timeline.pulse(k, tl.kick_on, tl.kick_off, 0))}

    assert edges("t_s = 6.0\nduration_s = 0.2\nforce_n = 40.0", range(5990, 6210)) == {6000: 1, 6200: -1}
    # A kick shorter than a step still lasts one step.
    assert edges("t_s = 0.01\nduration_s = 1e-5\nforce_n = 5.0", range(20)) == {10: 1, 11: -1}


def test_each_draw_goes_to_its_channel_with_its_sign():
    # corrupt() takes 6 standard normal draws per reading, in the order 3 gyro, 1 pitch, 2 encoder
    # rates (sensors.py); the same seed's draws, taken here from numpy directly, give each value.
    noise = SensorNoise(gyro_noise_rad_s=0.01, pitch_noise_deg=0.5, encoder_rate_noise_rad_s=0.2, seed=11)
    model, draws = SensorModel(noise), np.random.default_rng(11).standard_normal((2, 6))
    y = reading(theta=0.0, alpha=0.0)
    for n in draws:  # two readings: the second uses the next six draws
        out = model.corrupt(y)
        np.testing.assert_allclose(out[:3], y[:3] + 0.01 * n[:3], atol=1e-15)
        np.testing.assert_allclose(out[3:7], rolling.quat_yaw_pitch_roll(0.0, math.radians(0.5 * n[3])), atol=1e-15)
        np.testing.assert_allclose(out[9:11], y[9:11] + 0.2 * n[4:6], atol=1e-15)


@pytest.mark.parametrize("rad", [1.0, -1.0])
def test_a_pitch_error_of_exactly_one_radian_is_applied(rad):
    out = SensorModel(SensorNoise(pitch_bias_deg=math.degrees(rad))).corrupt(reading(theta=0.0, alpha=0.0))
    np.testing.assert_allclose(out[3:7], rolling.quat_yaw_pitch_roll(0.0, rad), atol=1e-15)
    f = Faults({"imu_bias_step": {"t_s": 0.0, "pitch_deg": math.degrees(rad), "gyro_rad_s": 0.0}}, 1e-3)
    stepped = f.sensors(0.0, reading(theta=0.0, alpha=0.0))
    np.testing.assert_allclose(stepped[3:7], rolling.quat_yaw_pitch_roll(0.0, rad), atol=1e-15)
