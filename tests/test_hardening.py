"""Careless and hostile input to the commands' outputs (issue 22): nothing replaced that is not a
regular file, no temporary name followed, one run per output directory, no resume of another run."""

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wipmj import output
from wipmj.cli import main

SHORT = 'name = "short"\nduration_s = 0.3\n[initial]\nalpha_deg = 5.0\n'


def _special_files(tmp_path):
    """A named pipe, and (as root) a character device like /dev/null."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    made = [fifo]
    try:
        os.mknod(tmp_path / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        made.append(tmp_path / "null")
    except PermissionError:
        pass
    return made


@pytest.mark.parametrize("flag", ["--json", "--plot", "--mcap"])
def test_a_device_or_pipe_is_refused_and_left_as_it_was(tmp_path, capsys, flag):
    for target in _special_files(tmp_path):
        kind = stat.S_IFMT(os.lstat(target).st_mode)
        assert main(["run", "paper", "--duration", "0.05", flag, str(target), "--quiet"]) == 2
        assert stat.S_IFMT(os.lstat(target).st_mode) == kind  # still the pipe / the device
        err = capsys.readouterr().err
        assert "expected a new or regular file" in err and len(err.strip().splitlines()) == 1


def test_a_predictable_temporary_name_is_never_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    summary = tmp_path / "summary.json"
    (tmp_path / "summary.json.tmp").symlink_to(victim)
    main(["run", "paper", "--duration", "0.05", "--json", str(summary), "--quiet"])
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md.tmp").symlink_to(victim)
    (out / "report.json.tmp").symlink_to(victim)
    main(["validate", "--suite", "paper", "--duration", "0.05", "--out", str(out), "--quiet", "--jobs", "1"])
    assert victim.read_text() == "precious"
    assert summary.is_file() and not summary.is_symlink() and (out / "report.md").is_file()
    # Results are created as an ordinary open() would create them, and no temporary file is left.
    assert stat.S_IMODE(summary.stat().st_mode) == 0o666 & ~output._umask()
    assert not [p for p in tmp_path.rglob(".*.tmp")]


def test_an_atomic_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "report.json"
    output.write_json(path, {"a": 1})
    with pytest.raises(RuntimeError), output.atomic(path) as f:
        f.write("half")
        raise RuntimeError("killed mid-write")
    assert path.read_text() == '{\n  "a": 1\n}\n' and sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_a_second_run_into_the_same_out_is_refused_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    # The holder: another process with the directory's lock (as a running validate would have it).
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from wipmj import output\n"
         "with output.exclusive(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        sc = tmp_path / "short.toml"
        sc.write_text(SHORT)
        for args in (
            ["validate", "--suite", "paper", "--duration", "0.05", "--out", str(out)],
            ["validate", "--suite", "claims", "--case", "theorem1-lyapunov", "--duration", "0.05", "--out", str(out)],
            ["sweep", str(sc), "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--out", str(out)],
        ):
            assert main([*args, "--quiet"]) == 2
            err = capsys.readouterr().err
            assert f"in use by another wipmj run (PID {holder.pid})" in err and len(err.strip().splitlines()) == 1
        assert not (out / "report.json").exists() and not (out / "episodes.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(["validate", "--suite", "paper", "--duration", "0.05", "--out", str(out), "--quiet"]) in (0, 1)


def test_resume_refuses_results_of_another_scenario_model_or_duration(tmp_path, capsys, variant_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    sweep = ["sweep", str(sc), "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--jobs", "1", "--worst", "0"]
    assert main([*sweep, "--out", str(tmp_path / "s"), "--quiet"]) == 0
    sc.write_text(SHORT + "[ground]\nfriction = 0.02\n")  # the same name, another scenario
    assert main([*sweep, "--out", str(tmp_path / "s"), "--resume", "--quiet"]) == 2
    assert "scenario_sha256" in capsys.readouterr().err
    validate = ["validate", "--suite", "paper", "--out", str(tmp_path / "v"), "--quiet", "--jobs", "1"]
    main([*validate, "--duration", "0.05"])
    other_model = ["--duration", "0.05", "--model", str(variant_path)]
    for changed, key in ((["--duration", "0.1"], "scenario_sha256"), (other_model, "model_sha256")):
        assert main([*validate, *changed, "--resume"]) == 2
        err = capsys.readouterr().err
        assert key in err and len(err.strip().splitlines()) == 1
    assert main([*validate, "--duration", "0.05", "--resume"]) in (0, 1)  # the same command resumes


def _wipmj(*args, cwd=None):
    """The console script as a user starts it from a terminal: SIGINT and SIGTERM at their defaults."""
    return subprocess.Popen(
        [sys.executable, "-m", "wipmj", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
        preexec_fn=lambda: [signal.signal(s, signal.SIG_DFL) for s in (signal.SIGINT, signal.SIGTERM)],
    )  # fmt: skip


def _wait_for(condition, limit_s=120.0):
    deadline = time.monotonic() + limit_s
    while not condition():
        assert time.monotonic() < deadline, "the run never got there"
        time.sleep(0.05)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    """Running (a zombie, dead and waiting for init to reap it, is not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_sigterm_on_validate_keeps_finished_work_exits_143_and_takes_the_workers(tmp_path):
    out = tmp_path / "out"
    p = _wipmj("validate", "--suite", "default", "--jobs", "2", "--out", str(out), "--quiet")
    _wait_for(lambda: len(_children(p.pid)) == 2 and len(list((out / "cases").glob("*.json"))) >= 2)
    workers = _children(p.pid)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=180)
    assert p.returncode == 143, err
    assert "terminated (SIGTERM)" in err and "finished cases kept" in err and "Traceback" not in err
    _wait_for(lambda: not any(_alive(w) for w in workers), limit_s=10)
    assert len(list((out / "cases").glob("*.json"))) >= 2


def test_a_killed_validate_takes_its_workers_with_it(tmp_path):
    out = tmp_path / "out"
    p = _wipmj("validate", "--suite", "default", "--jobs", "2", "--out", str(out), "--quiet")
    _wait_for(lambda: len(_children(p.pid)) == 2)
    workers = _children(p.pid)
    p.kill()  # SIGKILL: the parent cannot do anything about it, the workers' parent-death signal does
    p.communicate(timeout=180)
    _wait_for(lambda: not any(_alive(w) for w in workers), limit_s=10)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_exits_with_the_signals_code_and_a_complete_log(tmp_path, sig, code):
    log = tmp_path / "run.mcap"
    p = _wipmj("run", "paper", "--duration", "1e5", "--mcap", str(log), "--quiet")
    _wait_for(lambda: log.exists() and log.stat().st_size > 100_000)
    p.send_signal(sig)
    out, err = p.communicate(timeout=180)
    assert p.returncode == code, err
    assert "(interrupted: file finished properly)" in out
    from wipmj.logs import mcaplog

    assert mcaplog.read_log(log, topics=set()).complete


def test_ctrl_c_on_a_sweep_drops_the_running_chunks_instead_of_waiting_for_them(tmp_path):
    sc = tmp_path / "long.toml"
    sc.write_text('name = "long"\nduration_s = 60.0\n[initial]\nalpha_deg = 5.0\n')
    out = tmp_path / "out"
    # Chunks of 8 one-minute episodes: seconds each, so a sweep that waited for the running ones
    # would write more rows after the Ctrl-C.
    p = _wipmj("sweep", str(sc), "--n", "64", "--vary", "alpha0_deg=uniform:0,10", "--chunk", "8", "--jobs", "2",
               "--worst", "0", "--out", str(out), "--quiet")  # fmt: skip
    rows = lambda: len((out / "episodes.csv").read_text().splitlines()) - 1 if (out / "episodes.csv").exists() else 0  # noqa: E731
    _wait_for(lambda: rows() >= 8)
    p.send_signal(signal.SIGINT)
    before = rows()
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert rows() in (before, before + 8)  # at most a chunk that was being written as the signal came
    assert rows() < 64 and f"{rows()} finished episodes kept" in err


def _variant(tmp_path, name, old, new):
    text = (Path(__file__).resolve().parent.parent / "models" / "wip.xml").read_text()
    assert old in text
    path = tmp_path / f"{name}.xml"
    path.write_text(text.replace(old, new))
    return path


BAD_MODELS = [
    ("gyro_is_jointpos", '<gyro name="imu_gyro" site="imu"/>', '<jointpos name="imu_gyro" joint="wheel_left"/>',
     "sensor 'imu_gyro' must be a gyro of site 'imu' (3 values)"),
    ("encoder_on_the_other_wheel", '<jointpos name="enc_left_pos" joint="wheel_left"/>',
     '<jointpos name="enc_left_pos" joint="wheel_right"/>', "'enc_left_pos' must be a jointpos of joint 'wheel_left'"),
    ("quat_is_gyro", '<framequat name="imu_quat" objtype="site" objname="imu"/>', '<gyro name="imu_quat" site="imu"/>',
     "sensor 'imu_quat' must be a framequat"),
    ("motor_on_the_other_wheel", '<motor name="tau_left" joint="wheel_left"',
     '<motor name="tau_left" joint="wheel_right"', "actuator 'tau_left' must drive joint 'wheel_left'"),
    ("timestep_0", 'timestep="0.001"', 'timestep="0"', "timestep 0 s; expected 1e-05 ... 0.01 s"),
    ("timestep_tiny", 'timestep="0.001"', 'timestep="1e-9"', "timestep 1e-09 s"),
    ("timestep_negative", 'timestep="0.001"', 'timestep="-0.001"', "timestep -0.001 s"),
    ("no_gravity", 'gravity="0 0 -9.81"', 'gravity="0 0 0"', "gravity (0, 0, 0); expected (0, 0, -g) with g > 0"),
    ("no_ground", 'name="ground"', 'name="ground" contype="0" conaffinity="0"', "no ground"),
]  # fmt: skip


@pytest.mark.parametrize("name, old, new, message", BAD_MODELS, ids=[b[0] for b in BAD_MODELS])
def test_a_model_whose_names_hide_the_wrong_things_is_one_line_exit_2(tmp_path, capsys, name, old, new, message):
    """Before: garbage estimates, a segfault of the compiled loop, a division by zero, a hang."""
    path = _variant(tmp_path, name, old, new)
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    for args in (
        ["run", "paper", "--duration", "0.05"],
        ["model-check"],
        ["sweep", str(sc), "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--jobs", "1", "--out", str(tmp_path / "s")],
    ):
        assert main([*args, "--model", str(path), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


HOSTILE_SCENARIOS = [
    ("duration_s = 1" + "0" * 400, "'duration_s' = 1000"),
    ("duration_s = 0.1\n[run]\ncontrol_rate_hz = 5e-324", "'run.control_rate_hz' = 5e-324"),
    ("duration_s = 0.1\n[push]\nt_s = 1e300\nforce_n = 10.0", "'push.t_s' = 1e+300"),
    ("duration_s = 0.1\n[actuator_delay]\nperiods = 0xDEADBEEF", "expected an integer from 0 to 10000"),
    ("duration_s = 0.1\n[sensors]\nencoder_counts_per_rev = 9223372036854775808", "encoder_counts_per_rev"),
    ("duration_s = 0.1\nz = " + "[" * 3000 + "]" * 3000, "nested too deep"),
    ("duration_s = 0.1\n[obstacle]\nheight_m = 5e-324", "'obstacle.height_m' = 5e-324"),
]


@pytest.mark.parametrize("text, message", HOSTILE_SCENARIOS, ids=[m for _, m in HOSTILE_SCENARIOS])
def test_a_hostile_scenario_is_one_line_and_exit_2(tmp_path, capsys, text, message):
    sc = tmp_path / "hostile.toml"
    sc.write_text(f'name = "hostile"\n{text}\n')
    assert main(["run", str(sc), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_duration_inside_a_multiline_description_is_not_the_duration(tmp_path, capsys):
    sc = tmp_path / "described.toml"
    sc.write_text('name = "d"\ndescription = """\nduration_s = 3\n"""\nduration_s = 0.1\n')
    assert main(["run", str(sc), "--duration", "0.05", "--json", str(tmp_path / "s.json"), "--quiet"]) in (0, 1)
    assert json.loads((tmp_path / "s.json").read_text())["t_end_s"] == pytest.approx(0.05, abs=2e-3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "paper", "--duration", "0.1", "--mcap", "X.mcap", "--log-rate", "1e-300"], "--log-rate 1e-300"),
        (["run", "paper", "--duration", "0.1", "--json", "a" * 300 + ".json"], "File name too long"),
        (["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--out", "FILE"], "is not a directory"),
        (["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--executor", "dask://"], "HOST:PORT"),
        (["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--seed", "-1"], "--seed -1"),
        (["sweep", "paper", "--n", "1000000000", "--vary", "alpha0_deg=uniform:0,5"], "--n 1000000000"),
    ],
)
def test_a_hostile_option_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("not a directory")
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_dask_timeout_that_is_no_number_is_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setenv("WIPMJ_DASK_TIMEOUT_S", "abc")
    args = ["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,5", "--executor", "dask://127.0.0.1:9"]
    assert main([*args, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "WIPMJ_DASK_TIMEOUT_S = 'abc'" in capsys.readouterr().err


def test_inspect_into_a_closed_pipe_ends_quietly():
    log = Path(__file__).resolve().parent / "data" / "wipmj-0.1-json.mcap"
    r = subprocess.run(f"{sys.executable} -m wipmj inspect {log} | head -1", shell=True, capture_output=True, text=True)
    assert r.returncode == 0 and "Traceback" not in r.stderr and r.stdout.count("\n") == 1


def test_forked_workers_see_the_parents_data_and_give_their_results_in_order():
    """workers.forked (the claims' figures): closures over data the workers inherit, run in other
    processes, their results in the order of the tasks."""
    from wipmj.studies import workers

    data = {k: list(range(k)) for k in range(6)}  # never pickled: only the results come back
    tasks = [lambda k=k: (os.getpid(), sum(data[k])) for k in range(6)]
    results = workers.forked(tasks, jobs=2)
    assert [s for _, s in results] == [0, 0, 1, 3, 6, 10]
    assert os.getpid() not in {pid for pid, _ in results}
    assert workers.forked(tasks[:1], jobs=2) == [(os.getpid(), 0)]  # one task: run here
