"""wipmj identify: the log's timing convention against MuJoCo, recovery of a variant whose truth is
in its MJCF text, identifiability, foreign logs through a mapping, and bad input."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from wipmj.cli import main
from wipmj.identify import recording
from wipmj.logs import mcaplog
from wipmj.robot import sensors
from wipmj.robot.model import DEFAULT_MODEL, extract_params

ROOT = Path(__file__).resolve().parent.parent
EXCITE = (ROOT / "wipmj/scenarios/excite.toml").read_text()
NOISY = EXCITE + "\n[sensors]\ngyro_noise_rad_s = 0.01\npitch_noise_deg = 0.1\nencoder_counts_per_rev = 4096\n"
NOISY += "encoder_rate_noise_rad_s = 0.02\n\n[run]\nseed = 3\n"


def _variant(tmp: Path) -> Path:
    """M x 1.3 and the CoM x 1.2, written into the MJCF text (the fit's writers are not used)."""
    text, n = re.subn(r'pos="0 0 0.4" mass="20"', 'pos="0 0 0.48" mass="26"', DEFAULT_MODEL.read_text())
    assert n == 1
    path = tmp / "variant.xml"
    path.write_text(text)
    return path


def _log(tmp: Path, model: Path, scenario: str, name: str, seconds: float, *extra: str) -> Path:
    sc = tmp / f"{name}.toml"
    sc.write_text(scenario)
    out = tmp / f"{name}.mcap"
    assert main(
        ["run", str(sc), "--model", str(model), "--duration", str(seconds), "--mcap", str(out), "-q", *extra]
    ) in (0, 1)
    return out


@pytest.fixture(scope="module")
def variant_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("identify")
    model = _variant(tmp)
    return tmp, model, _log(tmp, model, NOISY, "noisy", 4.0)


def test_a_log_sample_is_the_sensors_at_its_state_and_the_torque_held_until_the_next(tmp_path):
    """Recording's convention, checked on MuJoCo itself: from the true state at sample k (the log's
    /truth, which identify never reads), one mj_step with sample k's torque gives sample k+1's state,
    and the sensors MuJoCo computes there with sample k+1's torque are sample k+1's."""
    path = _log(tmp_path, DEFAULT_MODEL, EXCITE, "ideal", 0.5)
    rec = recording.from_wipmj_log(path)
    truth = mcaplog.read_log(path, {"/truth"}).messages["/truth"]
    m = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))
    d = mujoco.MjData(m)
    cols = sensors.sensordata_columns(m)
    worst = 0.0
    for k in range(50, 450, 37):
        d.qpos[:], d.qvel[:] = truth[k]["qpos"], truth[k]["qvel"]
        d.ctrl[:] = rec.torque[k]
        mujoco.mj_step(m, d)
        assert np.abs(d.qpos - truth[k + 1]["qpos"]).max() < 1e-12
        d.ctrl[:] = rec.torque[k + 1]
        mujoco.mj_forward(m, d)
        worst = max(worst, np.abs(d.sensordata[cols][:11] - rec.sensors[k + 1, :11]).max())
    assert worst < 1e-9


def test_identify_recovers_a_heavier_body_with_a_higher_com_within_3_percent_and_its_interval(variant_log):
    """Iyy is fitted too: the variant's box is heavier, so its inertia is 1.3 x the base's."""
    tmp, model, log = variant_log
    out = tmp / "fit"
    assert main(["identify", str(log), "--fit", "M,L,Iyy", "--out", str(out), "-q"]) == 0
    report = json.loads((out / "report.json").read_text())
    truth = extract_params(mujoco.MjModel.from_xml_path(str(model))).as_dict()
    rows = {r["name"]: r for r in report["parameters"]}
    for name in ("M", "L"):
        r = rows[name]
        assert r["identifiable"]
        assert abs(r["fitted"] - truth[name]) <= 0.03 * truth[name], r
        assert abs(r["fitted"] - truth[name]) <= r["ci95_half_width"], r
    fitted = extract_params(mujoco.MjModel.from_xml_path(str(out / "robot.xml")))
    # MuJoCo's XML writer keeps 6 significant digits, far inside the intervals
    assert fitted.M == pytest.approx(rows["M"]["fitted"], rel=1e-5)
    assert fitted.L == pytest.approx(rows["L"]["fitted"], rel=1e-5)
    for g in ("gyro", "enc_vel"):
        assert report["rms_after"][g] < 0.5 * report["rms_before"][g]
    assert (out / "figures" / "sensors.png").stat().st_size > 10_000
    assert "| M (body mass" in (out / "report.md").read_text()
    # the fitted robot is one the testbench runs
    assert main(["run", "paper", "--model", str(out / "robot.xml"), "--duration", "3", "-q"]) in (0, 1)


@pytest.mark.slow
def test_what_the_log_does_not_excite_is_said_and_left_at_its_base_value(tmp_path):
    """No wheel slips in this run: the ground friction is not seen, and stays at the base model's."""
    log = _log(tmp_path, DEFAULT_MODEL, NOISY, "blind", 3.0)
    out = tmp_path / "blind"
    assert main(["identify", str(log), "--fit", "M,mu", "--out", str(out), "-q"]) == 0
    rows = {r["name"]: r for r in json.loads((out / "report.json").read_text())["parameters"]}
    assert rows["M"]["identifiable"] and abs(rows["M"]["fitted"] - 20.0) <= rows["M"]["ci95_half_width"]
    assert not rows["mu"]["identifiable"] and rows["mu"]["fitted"] == rows["mu"]["initial"] == 1.0
    assert extract_params(mujoco.MjModel.from_xml_path(str(out / "robot.xml"))).mu == 1.0
    assert "**no**: left at its initial value" in (out / "report.md").read_text()


def _foreign_writer():
    spec = importlib.util.spec_from_file_location("foreign_log", ROOT / "scripts" / "foreign_log.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_foreign


def test_a_foreign_log_through_its_mapping_reads_as_the_same_run_logged_by_wipmj(tmp_path):
    """Another writer, topics, schema, units (deg/s, g, deg, rpm, mN m), a mirrored right wheel and
    wall-clock stamps: the mapping undoes each, to the round-off of the unit conversions."""
    log = _log(tmp_path, DEFAULT_MODEL, NOISY, "own", 0.5)
    foreign, mapping = tmp_path / "foreign.mcap", tmp_path / "foreign.toml"
    _foreign_writer()(log, foreign, mapping)
    from wipmj.identify import mapping as mapping_module

    own, other = recording.from_wipmj_log(log), mapping_module.read(foreign, mapping_module.load(mapping))
    assert other.groups == own.groups == ("gyro", "quat", "enc_pos", "enc_vel", "accel")
    assert np.allclose(other.t, own.t, atol=1e-9)
    assert np.allclose(other.sensors, own.sensors, atol=1e-9, equal_nan=True)
    assert np.allclose(other.torque, own.torque, atol=1e-12)
    # every second sample, at 500 Hz: the same samples, on a grid of 2 ms
    _foreign_writer()(log, foreign, mapping, every=2)
    half = mapping_module.read(foreign, mapping_module.load(mapping))
    assert half.period_s == pytest.approx(0.002) and np.allclose(half.sensors, own.sensors[::2], atol=1e-9)
    # the IMU up 0.2 s after the motors: the recording is the span every signal covers, sample 200 on
    _foreign_writer()(log, foreign, mapping, imu_from=200)
    late = mapping_module.read(foreign, mapping_module.load(mapping))
    assert len(late.t) == len(own.t) - 200 and np.allclose(late.sensors, own.sensors[200:], atol=1e-9)
    assert np.allclose(late.torque, own.torque[200:], atol=1e-12)


def test_a_sample_period_that_is_not_whole_physics_steps_is_refused():
    from types import SimpleNamespace

    from wipmj.identify import fit

    model = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))  # 1 ms steps
    assert fit.steps_per_sample(SimpleNamespace(period_s=0.01, source="x"), model) == 10
    for period in (0.0015, 0.0004):
        with pytest.raises(fit.FitError, match="not a whole number"):
            fit.steps_per_sample(SimpleNamespace(period_s=period, source="x"), model)


@pytest.mark.slow
def test_commands_larger_than_the_torques_delivered_fit_a_weaker_motor(variant_log):
    """A robot's log holds what it commanded; here 1.25 x what the wheels got (the mapping's signs):
    the torque per unit command comes out 0.8, which the variant's MJCF never says (its gear is 1).
    Izz is fitted too: the yaw the differential torque excites would otherwise take the gear."""
    tmp, _, log = variant_log
    foreign, mapping = tmp / "weak.mcap", tmp / "weak.toml"
    _foreign_writer()(log, foreign, mapping)
    mapping.write_text(mapping.read_text().replace('unit = "mN m"', 'unit = "mN m"\nsign = [1.25, 1.25]'))
    out = tmp / "weak"
    assert (
        main(
            ["identify", str(foreign), "--mapping", str(mapping), "--fit", "M,L,Iyy,Izz,gear", "--out", str(out), "-q"]
        )
        == 0
    )
    gear = next(r for r in json.loads((out / "report.json").read_text())["parameters"] if r["name"] == "gear")
    assert abs(gear["fitted"] - 0.8) <= min(0.01, gear["ci95_half_width"]), gear


@pytest.mark.slow
def test_a_100_hz_log_of_a_100_hz_controller_identifies_the_variant(tmp_path):
    model = _variant(tmp_path)
    scenario = NOISY + "control_rate_hz = 100.0\n"  # into [run], the last table
    log = _log(tmp_path, model, scenario, "slow-log", 6.0, "--log-rate", "100")
    assert main(["identify", str(log), "--fit", "M,L,Iyy", "--out", str(tmp_path / "fit"), "-q"]) == 0
    rows = {r["name"]: r for r in json.loads((tmp_path / "fit" / "report.json").read_text())["parameters"]}
    truth = extract_params(mujoco.MjModel.from_xml_path(str(model))).as_dict()
    for name in ("M", "L"):
        assert abs(rows[name]["fitted"] - truth[name]) <= 0.03 * truth[name], rows[name]


def _one_line_error(capsys, argv, *needles) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("wipmj identify: error:"), err
    for n in needles:
        assert n in err, err
    return err


def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    log = _log(tmp_path, DEFAULT_MODEL, EXCITE, "short", 0.3)
    out = tmp_path / "out"
    _one_line_error(capsys, ["identify", str(log), "--fit", "M,Lx", "--out", str(out)], "'Lx'", "Iyy")
    _one_line_error(capsys, ["identify", str(tmp_path / "none.mcap"), "--out", str(out)], "none.mcap")
    _one_line_error(capsys, ["identify", str(log), "--window", "0.001", "--out", str(out)], "window")
    _one_line_error(capsys, ["identify", str(log), "--sensors", "gyro,lidar", "--out", str(out)], "'lidar'", "accel")
    _one_line_error(capsys, ["identify", str(log), "--out", str(out)], "window(s)")  # 0.3 s: one window
    # a foreign log read without a mapping, and mappings that point at what is not there
    foreign, mapping = tmp_path / "f.mcap", tmp_path / "f.toml"
    _foreign_writer()(log, foreign, mapping)
    _one_line_error(capsys, ["identify", str(foreign), "--out", str(out)], "not a wipmj log")
    text = mapping.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('topic = "/wheel_cmd"', 'topic = "/cmd_vel"'))
    _one_line_error(
        capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "/cmd_vel", "/wheel_cmd"
    )
    bad.write_text(text.replace('"velocity[1]"', '"speed[1]"'))
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "speed[1]")
    bad.write_text(text.replace('unit = "rpm"', 'unit = "furlongs"'))
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "furlongs", "rpm")
    bad.write_text(text.replace("[torque]", "[torques]"))
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "[torques]")
    bad.write_text(text.replace('"velocity[1]"', '"velocity[7]"'))  # past the end of a list of 2
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "velocity[7]")
    bad.write_text(text.replace("sign = [1, -1]", "sign = [-1]", 1))
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "[-1]", "2 numbers")
    bad.write_text(text.replace("[torque]\n", "[torque]\nscale = 2\n"))
    _one_line_error(capsys, ["identify", str(foreign), "--mapping", str(bad), "--out", str(out)], "unknown key 'scale'")
    assert not (out / "robot.xml").exists() and not (out / "report.json").exists()


def test_a_fit_that_does_not_converge_exits_1_with_its_best_point_and_writes_no_robot(tmp_path, capsys, monkeypatch):
    from wipmj.identify import fit

    solve = fit._solve

    def stopped_early(*args, **kwargs):
        result = solve(*args, **kwargs)
        result.success, result.message = False, "The maximum number of function evaluations is exceeded."
        return result

    monkeypatch.setattr(fit, "_solve", stopped_early)
    log = _log(tmp_path, DEFAULT_MODEL, EXCITE, "short", 0.6)
    out = tmp_path / "out"
    out.mkdir()
    (out / "robot.xml").write_text("<mujoco/>")
    _one_line_error(capsys, ["identify", str(log), "--fit", "M", "--out", str(out), "-q"], "no identify report")
    (out / "report.json").write_text("{}")  # now an earlier run's robot.xml: it must not pass for this fit's
    assert main(["identify", str(log), "--fit", "M", "--out", str(out), "--force", "-q"]) == 1
    err = capsys.readouterr().err
    assert "did not converge" in err and "maximum number" in err
    report = json.loads((out / "report.json").read_text())
    assert not report["converged"] and report["parameters"][0]["fitted"] > 0  # the best point, reported
    assert not (out / "robot.xml").exists()
