"""End-to-end tests of the user-facing commands, and their exit codes for bad input."""

import csv
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from wipmj import catalog
from wipmj.cli import main

PERFORMANCE_MD = Path(__file__).resolve().parent.parent / "docs" / "performance.md"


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
        (["run", "paper", "--log-rate", "5000"], "--log-rate 5000: expected 0.001 ... 1000 Hz"),
        (["validate", "--suite", "paper", "--duration", "1e-9", "--out", "/tmp/wipmj-never"], "expected >= 0.001 s"),
        (
            ["validate", "--suite", "claims", "--log-rate", "2000", "--out", "/tmp/wipmj-never"],
            "--log-rate 2000: expected 0.001 ... 1000 Hz",
        ),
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


def test_every_commands_help_prints_clean_text():
    """No argparse escapes (`%%`, `%(...)s`) left in what a user reads, in any command's --help."""
    import argparse

    from wipmj.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert {"run", "validate", "sweep", "identify"} <= set(sub.choices)
    for name, command in sub.choices.items():
        text = command.format_help()
        assert "%%" not in text and "%(" not in text, name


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
    assert err == ["wipmj list: error: unknown list 'nothing'; available: scenarios, controllers, plants, robots"]


def assert_close(a, b, path="", rel=1e-6):
    """Nested results equal, numbers to a relative tolerance (the two engines agree to ~1e-9, not bitwise)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_close(a[k], b[k], f"{path}/{k}", rel)
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_close(x, y, f"{path}[{i}]", rel)
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=rel, abs=1e-12), path
    else:
        assert a == b, path


@pytest.mark.slow
@pytest.mark.parametrize("command", ["validate", "sweep"])
def test_ctrl_c_is_exit_130_and_resume_finishes_the_work(tmp_path, command):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    if command == "validate":
        args = ["validate", "--suite", "ci", "--duration", "10", "--engine", "python", "--jobs", "2", "--out", str(out)]
        done = lambda: len(list((out / "cases").glob("*.json"))) if (out / "cases").is_dir() else 0  # noqa: E731
    else:
        args = ["sweep", "paper", "--n", "40", "--vary", "alpha0_deg=uniform:0,20", "--chunk", "2", "--jobs", "2"]
        args += ["--worst", "0", "--out", str(out)]
        csv_path = out / "episodes.csv"
        done = lambda: max(0, len(csv_path.read_text().splitlines()) - 1) if csv_path.exists() else 0  # noqa: E731
    # SIGINT as a terminal delivers it, even when the test runner (pytest-xdist) ignores it: an
    # ignored SIGINT is inherited, and Python then installs no KeyboardInterrupt handler.
    proc = subprocess.Popen(
        [sys.executable, "-m", "wipmj", *args, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    deadline = time.time() + 120
    while done() == 0 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    kept = done()
    assert kept >= 1
    r = subprocess.run([sys.executable, "-m", "wipmj", *args, "--resume", "--quiet"], capture_output=True, text=True)
    assert done() == (4 if command == "validate" else 40)  # ci: 4 cases (each on 3 plants)
    # The interrupted and resumed work ends as the same work never interrupted: the same verdict
    # (exit code) and the same results (the compiled engine's results equal the Python engine's).
    whole = tmp_path / "whole"
    again = [a if a != str(out) else str(whole) for a in args]
    if command == "validate":
        again[again.index("python")] = "compiled"
    u = subprocess.run([sys.executable, "-m", "wipmj", *again, "--quiet"], capture_output=True, text=True)
    assert r.returncode == u.returncode and u.returncode in (0, 1), (r.stderr, u.stderr)
    if command == "validate":
        resumed, fresh = (json.loads((d / "report.json").read_text())["cases"] for d in (out, whole))
        assert [c["checks"] for c in resumed] == [c["checks"] for c in fresh]
        assert_close([c["plants"] for c in resumed], [c["plants"] for c in fresh])  # engines agree to 1e-9
    else:
        strip = lambda d: sorted(  # noqa: E731
            ({k: v for k, v in row.items() if k != "chunk"} for row in csv.DictReader(open(d / "episodes.csv"))),
            key=lambda row: int(row["index"]),
        )
        assert strip(out) == strip(whole)


def test_bench_end_to_end(tmp_path):
    # Every figure is there, a finite positive throughput or ratio; how fast is the bench's output
    # (docs/performance.md), never a test's assertion: a loaded machine changes it.
    out = tmp_path / "bench.json"
    r = wipmj("bench", "--repeats", "1", "--seconds", "0.3", "--json", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    figures = json.loads(out.read_text())
    rates = {k: v for k, v in figures.items() if k != "settings"}
    documented = set(re.findall(r"`([a-z0-9_]+(?:_steps_per_s|_vs_[a-z0-9_]+|_scaling))`", PERFORMANCE_MD.read_text()))
    documented -= STUDY_RATIOS  # bench --studies' (test_bench_studies_end_to_end)
    assert len(documented) >= 15 and documented <= rates.keys(), documented - rates.keys()
    assert all(math.isfinite(v) and v > 0 for v in rates.values())
    assert json.loads(r.stdout) == figures  # the JSON on stdout is the file's


STUDY_RATIOS = {"validate_vs_bare", "claims_vs_bare", "sweep_vs_bare"}


def test_bench_studies_bare_side_runs_each_studys_episodes():
    """bench --studies times each command against bare(): the same episodes, here 0.05 s each (an
    8-episode sweep); every study's bare run completes, and the ratios are documented."""
    from wipmj.studies import bench

    for study in ("validate", "claims", "sweep"):
        bench.bare(study, jobs=2, n_sweep=8, duration_s=0.05)
    assert all(f"`{k}`" in PERFORMANCE_MD.read_text() for k in STUDY_RATIOS)
