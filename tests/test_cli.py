"""End-to-end tests of the user-facing commands, and their exit codes for bad input."""

import json
import subprocess
import sys

import pytest

from wipmj import catalog
from wipmj.cli import main


def wipmj(*args, **kw):
    return subprocess.run([sys.executable, "-m", "wipmj", *args], capture_output=True, text=True, **kw)


def test_run_paper_end_to_end(tmp_path):
    out = wipmj("run", "paper", "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.png"))
    assert out.returncode == 0, out.stderr
    assert "converged" in out.stdout
    summary = json.loads((tmp_path / "r.json").read_text())
    for key in [
        "converged",
        "t_converge_s",
        "max_abs_tilt_deg",
        "rms_tilt_deg_after_10s",
        "rms_heading_err_rad_after_10s",
        "peak_wheel_torque_nm",
        "saturation_fraction",
        "fell",
        "estimator_rms_err",
        "final_estimates",
    ]:
        assert key in summary
    assert summary["converged"] is True
    assert (tmp_path / "r.png").stat().st_size > 10_000


def test_model_check_end_to_end(tmp_path):
    out = wipmj("model-check", "--states", "200", "--json", str(tmp_path / "m.json"))
    assert out.returncode == 0, out.stderr
    figures = json.loads((tmp_path / "m.json").read_text())
    assert {"mass_matrix_max_rel_err", "accel_max_rel_err_full", "accel_max_rel_err_paper", "n_states"} <= set(figures)
    assert figures["n_states"] == 200
    assert "mass matrix" in out.stdout


def test_not_converging_exits_1(tmp_path):
    path = tmp_path / "fall.toml"
    path.write_text("duration_s = 2.0\n[initial]\nalpha_deg = 40.0\nalpha_dot_rad_s = 3.0\n")
    assert main(["run", str(path)]) == 1


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["run", "nonesuch"], "built-ins: "),
        (["run", "paper", "--plant", "moon"], "available: mujoco, full, paper"),
        (["run", "paper", "--controller", "pid"], "available: backstepping"),
        (["run", "paper", "--model", "/nonexistent.xml"], "model file not found"),
        (["run", "paper", "--json", "/nonexistent-dir/out.json"], "does not exist"),
        (["run", "paper", "--duration", "-1"], "--duration -1.0"),
        (["model-check", "--model", "/nonexistent.xml"], "model file not found"),
        (["model-check", "--states", "0"], "--states 0"),
        (["run", "paper", "--rrd", "x.rrd", "--rerun"], "choose one Rerun output"),
        (["bench", "--seconds", "nan"], "--seconds nan"),
        (["run", "paper", "--duration", "1e-9"], "shorter than one physics step; expected >= 0.001 s"),
        (["run", "paper", "--log-rate", "5000"], "above the physics rate; expected <= 1000 Hz"),
        (["validate", "--suite", "paper", "--duration", "1e-9", "--out", "/tmp/wipmj-never"], "expected >= 0.001 s"),
        (["validate", "--suite", "claims", "--log-rate", "2000", "--out", "/tmp/wipmj-never"], "expected <= 1000 Hz"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, fragment, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1


def test_a_control_rate_above_the_physics_rate_is_refused(tmp_path, capsys):
    path = tmp_path / "fast.toml"
    path.write_text("duration_s = 1.0\n[run]\ncontrol_rate_hz = 5000\n")
    assert main(["run", str(path)]) == 2
    assert "control_rate_hz = 5000: above the physics rate; expected <= 1000 Hz" in capsys.readouterr().err


def test_bad_scenario_file_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("duration_s = 'x'\n")
    assert main(["run", str(path)]) == 2
    assert "duration_s" in capsys.readouterr().err


def test_model_missing_names_exit_2(tmp_path, capsys):
    path = tmp_path / "m.xml"
    path.write_text(
        "<mujoco><worldbody><body name='pendulum'><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    assert main(["model-check", "--model", str(path)]) == 2
    err = capsys.readouterr().err
    assert "missing" in err and "imu_gyro" in err


def test_help_explains_every_option():
    out = wipmj("run", "--help")
    for option in ["--plant", "--controller", "--model", "--json", "--plot", "--duration", "backstepping-full"]:
        assert option in out.stdout


def test_version_and_lists(capsys):
    import mujoco

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert f"mujoco {mujoco.__version__}" in capsys.readouterr().out
    assert main(["list", "controllers"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == list(catalog.CONTROLLERS)
    assert main(["list", "scenarios"]) == 0 and "paper" in capsys.readouterr().out
    assert main(["list", "nothing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["wipmj list: error: unknown list 'nothing'; available: scenarios, controllers, plants"]
