"""Sensor noise, quantisation and the sensor and actuator faults, each against a value worked by hand."""

import math

import numpy as np
import pytest

from wipmj import scenario
from wipmj.loop import engine, records, timeline
from wipmj.robot import rolling, sensors
from wipmj.robot.sensors import SensorModel, SensorNoise


def reading(theta=0.3, alpha=0.05, enc=(0.0123, -0.0123), rates=(1.5, -0.5), gyro=(0.01, 0.02, 0.03)):
    """A sensor vector of a body at heading theta, tilt alpha (quaternion by MuJoCo's own product)."""
    return np.array([*gyro, *rolling.quat_yaw_pitch_roll(theta, alpha), *enc, *rates, 0.0, 0.0, 9.81])


class _Stages:
    """The loop's own fault stages (wipmj/loop/engine.py) on a scenario with these TOML tables, run as Python
    step by step on a given reading: the settings and state records as the Python loop holds them."""

    def __init__(self, tables: str, dt: float = 1e-3):
        text = scenario.load("paper").source_text.replace("[reference]", tables + "\n[reference]")
        sc = scenario.parse(text, "test")
        tl = timeline.build(sc, dt)
        self.c = {**records.as_dict(records.new(records.SETTINGS)), **timeline.settings(tl), "dt": dt}
        self.s = records.as_dict(records.new(records.STATE))
        depth = max(self.c["imu_delay"], self.c["enc_delay"]) + 1
        self.sig = (np.zeros(sensors.SIZE), np.zeros(sensors.SIZE), np.zeros(3), np.zeros((self.c["delay"] + 1, 2)),
                    np.zeros((depth, sensors.SIZE)), np.zeros(sensors.SIZE))  # fmt: skip

    def sensors(self, k: int, y) -> np.ndarray:
        """What the estimator gets at step k when the sensors read y."""
        self.sig[0][:] = y
        engine.sensor_faults(k, self.c, self.s, self.sig)
        return self.sig[0].copy()

    def timed(self, k: int, y) -> np.ndarray:
        """What sensor_timing passes on at step k when the sensors read y."""
        self.sig[0][:] = y
        engine.sensor_timing(k, self.c, self.sig[0], self.sig[4], self.sig[5])
        return self.sig[0].copy()

    def motors(self, k: int, tau_l: float, tau_r: float) -> tuple:
        self.s["wl"], self.s["wr"] = tau_l, tau_r
        return engine.actuate(k, self.c, self.s, engine.control_period(k, self.c))

    def delayed(self, tau_l: float, tau_r: float) -> tuple:
        self.s["wl"], self.s["wr"] = tau_l, tau_r
        engine.delay(self.c, self.s, self.sig[3])
        return self.s["wl"], self.s["wr"]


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
    f = _Stages("[imu_bias_step]\nt_s = 1.0\npitch_deg = -3.0\ngyro_rad_s = 0.05\n")
    y = reading()
    np.testing.assert_array_equal(f.sensors(999, y), y)
    out = f.sensors(1000, y)
    np.testing.assert_allclose(out[:3], y[:3] + 0.05, atol=1e-15)
    np.testing.assert_allclose(out[3:7], rolling.quat_yaw_pitch_roll(0.3, 0.05 - math.radians(3.0)), atol=1e-15)
    np.testing.assert_array_equal(out[7:], y[7:])
    np.testing.assert_array_equal(f.sensors(9000, y), out)  # and on


def test_a_sensor_dropout_lasts_its_duration():
    f = _Stages('[sensor_fault]\nt_s = 1.0\nduration_s = 0.5\nmode = "zero"\n')
    y = reading()
    np.testing.assert_array_equal(f.sensors(999, y), y)  # [t_s, t_s + duration)
    np.testing.assert_array_equal(f.sensors(1500, y), y)
    assert list(f.sensors(1000, y)) == list(f.sensors(1499, y)) == [0.0, 0.0, 0.0, 1.0] + [0.0] * 10


def test_a_sensor_freeze_holds_the_reading_at_its_start():
    f = _Stages('[sensor_fault]\nt_s = 1.0\nduration_s = 0.5\nmode = "freeze"\n')
    first, later = reading(theta=0.3), reading(theta=0.9)
    np.testing.assert_array_equal(f.sensors(1000, first), first)
    np.testing.assert_array_equal(f.sensors(1200, later), first)
    np.testing.assert_array_equal(f.sensors(1500, later), later)


def test_a_weak_left_motor_scales_only_the_left_wheel_from_its_time():
    f = _Stages('[motor_fault]\nt_s = 2.0\nwheel = "left"\ntorque_factor = 0.5\n')
    assert f.motors(1999, 4.0, -6.0) == (4.0, -6.0)
    assert f.motors(2000, 4.0, -6.0) == f.motors(9500, 4.0, -6.0) == (2.0, -6.0)  # and on


def test_the_excitation_adds_square_waves_held_at_the_control_rate_within_the_limit():
    # 10 % and 5 % of a 20 N m limit from t = 1 s; common period 0.4 s (200 steps up, 200 down),
    # differential period round(400 sqrt 2) = 566 steps (283 up); at 100 Hz held for 10 steps.
    f = _Stages("[run]\ncontrol_rate_hz = 100.0\n\n[excitation]\nt_s = 1.0\ncommon_of_limit = 0.1\n"
                "differential_of_limit = 0.05\nperiod_s = 0.4\n")  # fmt: skip
    f.c["tau_max"] = 20.0
    assert f.motors(999, 3.0, -3.0) == (3.0, -3.0)  # not yet
    assert f.motors(1000, 3.0, -3.0) == (3.0 + 2.0 - 1.0, -3.0 + 2.0 + 1.0)
    assert f.motors(1199, 3.0, -3.0) == f.motors(1190, 3.0, -3.0) == (4.0, 0.0)  # the tick at 1190 is held
    assert f.motors(1200, 3.0, -3.0) == (3.0 - 2.0 - 1.0, -3.0 - 2.0 + 1.0)  # common flips at 200 steps
    # the differential flips at 283 steps, but the controller's tick is 1280: held until 1290
    assert f.motors(1289, 3.0, -3.0) == (0.0, -4.0) and f.motors(1290, 3.0, -3.0) == (3.0 - 2.0 + 1.0, -3.0 - 2.0 - 1.0)
    assert f.motors(1000, 19.5, -19.5) == (20.0, -19.5 + 2.0 + 1.0)  # 20.5 clipped to the limit


def test_an_actuator_delay_sends_zero_torque_until_its_first_command_arrives():
    f = _Stages("[actuator_delay]\nperiods = 2\n")
    assert [f.delayed(float(i), -float(i)) for i in range(1, 5)] == [(0.0, 0.0), (0.0, 0.0), (1.0, -1.0), (2.0, -2.0)]


def test_a_rate_drop_lengthens_the_control_period():
    # 100 Hz control on a 1 ms step is every 10 steps; a drop to 20 Hz makes it every 50 steps;
    # a "drop" to 400 Hz cannot speed the controller up.
    f = _Stages("[run]\ncontrol_rate_hz = 100.0\n\n[rate_drop]\nt_s = 3.0\ncontrol_rate_hz = 20.0\n")
    assert engine.control_period(2999, f.c) == 10
    assert engine.control_period(3000, f.c) == engine.control_period(7500, f.c) == 50
    assert _Stages("[run]\ncontrol_rate_hz = 100.0\n\n[rate_drop]\ncontrol_rate_hz = 400.0\n").c["rate_every"] == 10
    assert timeline.control_period(30.0, 1e-3) == 33 and timeline.control_period(0.0, 1e-3) == 1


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
    f = _Stages(f"[imu_bias_step]\nt_s = 0.0\npitch_deg = {math.degrees(rad)!r}\ngyro_rad_s = 0.0\n")
    stepped = f.sensors(0, reading(theta=0.0, alpha=0.0))
    np.testing.assert_allclose(stepped[3:7], rolling.quat_yaw_pitch_roll(0.0, rad), atol=1e-15)


def test_each_sensor_reads_its_own_delay_and_holds_between_its_samples():
    # IMU 3 steps late, sampled every step; encoders 1 step late, sampled every 2nd step. Reading k is
    # the vector filled with k: what arrives at step k, by hand (the first reading until there is one).
    stages = _Stages("[sensor_timing]\nimu_delay_s = 0.003\nencoder_delay_s = 0.001\nencoder_interval_s = 0.002")
    imu = [j for j in range(sensors.SIZE) if not sensors.ENC_FIRST <= j < sensors.ENC_END]
    enc = list(range(sensors.ENC_FIRST, sensors.ENC_END))
    expected_imu = [0, 0, 0, 0, 1, 2, 3, 4]
    expected_enc = [0, 0, 1, 1, 3, 3, 5, 5]  # sampled at 0, 2, 4, 6 the reading of the step before
    for k in range(8):
        out = stages.timed(k, np.full(sensors.SIZE, float(k)))
        assert (out[imu] == expected_imu[k]).all() and (out[enc] == expected_enc[k]).all(), (k, out)


def test_no_sensor_timing_passes_the_reading_through():
    stages = _Stages("")
    y = reading()
    for k in range(3):
        assert np.array_equal(stages.timed(k, y), y)


@pytest.mark.parametrize("value", [0.0015, 11.0])
def test_a_sensor_delay_that_is_no_whole_number_of_steps_is_refused(value):
    with pytest.raises(scenario.ScenarioError, match=f"imu_delay_s = {value:g}: expected a whole number"):
        _Stages(f"[sensor_timing]\nimu_delay_s = {value}")
