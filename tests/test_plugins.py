"""Your own controller through the command line: FILE.py:NAME and package.module:NAME plugins."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def wipmj(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "wipmj", *args], capture_output=True, text=True, cwd=cwd)


def test_the_example_plugin_balances_the_paper_scenario(tmp_path):
    out = tmp_path / "pd.json"
    r = wipmj(
        "run", "paper", "--controller", "examples/pd_balancer.py:PdBalancer", "--duration", "5", "--json", str(out)
    )
    assert r.returncode == 0, r.stderr  # converged by 5 s
    summary = json.loads(out.read_text())
    assert summary["controller"] == "pd-balancer" and summary["status"] == "ok"
    assert r.stderr == ""  # a plugin without a compiled law runs in the compiled loop, which asks it at each tick


def test_a_law_controller_plugin_runs_compiled_with_the_python_engines_result(tmp_path):
    # examples/pd_compiled.py is pd_balancer.py as a LawController: the same numbers, now compiled.
    summaries = {}
    for spec, engine in (("examples/pd_compiled.py:PdCompiled", "compiled"),
                         ("examples/pd_compiled.py:PdCompiled", "python"),
                         ("examples/pd_balancer.py:PdBalancer", "python")):  # fmt: skip
        out = tmp_path / f"{engine}{len(summaries)}.json"
        r = wipmj("run", "paper", "--controller", spec, "--engine", engine, "--duration", "5", "--json", str(out))
        assert r.returncode == 0, r.stderr
        summaries[(spec, engine)] = json.loads(out.read_text())
    compiled, python, plain = summaries.values()
    for key in ("t_converge_s", "max_abs_tilt_deg", "peak_wheel_torque_nm", "final_distance_m"):
        assert compiled[key] == python[key] == plain[key], key


def test_a_law_that_does_not_compile_is_one_line_and_exit_2_under_engine_compiled(tmp_path):
    plugin = tmp_path / "bad_law.py"
    plugin.write_text(
        "import numpy as np\nfrom wipmj.api import LawController\n"
        "def helper(v):\n    return v\n"
        "def law(p, x, x_dot, t, state, ref):\n    return helper(1.0), 0.0, 0.0\n"
        "class Bad(LawController):\n    name, state_names, n_adaptive, freeze_on_saturation = 'bad', (), 0, False\n"
        "    law = law\n    def __init__(self, params, config):\n        pass\n"
        "    def initial_state(self):\n        return np.zeros(0)\n"
    )
    r = wipmj("run", "paper", "--controller", f"{plugin}:Bad", "--engine", "compiled", "--duration", "0.1")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "controller 'bad': its law does not compile (Untyped global name 'helper'" in r.stderr
    r = wipmj("run", "paper", "--controller", f"{plugin}:Bad", "--duration", "0.1")  # auto: Python, with why
    assert "'bad' has a law that does not compile" in r.stderr and "runs on the Python engine" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "spec, message",
    [
        ("nowhere.py:X", "controller plugin file not found: nowhere.py"),
        ("examples/pd_balancer.py:Nope", "has no 'Nope'"),
        ("no_such_package.mod:X", "importing no_such_package.mod failed: ModuleNotFoundError"),
        ("json:dumps", "raised TypeError"),
        ("builtins:slice", "the controller lacks name"),  # slice(params, config) builds, but is no controller
    ],
)
def test_a_bad_plugin_is_one_line_and_exit_2(spec, message):
    r = wipmj("run", "paper", "--controller", spec, "--duration", "0.1")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in r.stderr


PLUGIN = """
import numpy as np
from wipmj.api import Output

class Raises:
    name, state_names, n_adaptive, freeze_on_saturation = "raises", (), 0, False
    def __init__(self, params, config):
        pass
    def initial_state(self):
        return np.zeros(0)
    def project(self, x):
        return x
    def output(self, t, zeta, zeta_dot, ref, x):
        if t > 0.05:
            raise RuntimeError("boom")
        return Output((0.0, 0.0), np.zeros(0), 0.0)

class WrongShape(Raises):
    name = "wrong-shape"
    def output(self, t, zeta, zeta_dot, ref, x):
        return Output((0.0, 0.0, 1.0), np.zeros(0), 0.0)
"""


@pytest.mark.parametrize(
    "name, reason",
    [("Raises", "raises at t = 0.051 s: RuntimeError: boom"), ("WrongShape", "output tau of 3 values")],
)
def test_a_plugin_that_fails_mid_episode_ends_it_as_error_with_the_reason(tmp_path, name, reason):
    (tmp_path / "mine.py").write_text(PLUGIN)
    out = tmp_path / "s.json"
    r = wipmj("run", "paper", "--controller", f"{tmp_path / 'mine.py'}:{name}", "--duration", "1", "--json", str(out))
    assert r.returncode == 1 and "Traceback" not in r.stderr  # the episode did not converge: a check failed
    summary = json.loads(out.read_text())
    assert summary["status"] == "error" and reason in summary["error"]
    assert reason in r.stdout


def test_validate_compares_plugins_with_the_built_ins_side_by_side(tmp_path, capsys):
    from wipmj.cli import main

    out = tmp_path / "v"
    specs = ["examples/pd_balancer.py:PdBalancer", "examples/sliding_mode.py:SlidingMode", "lqr"]
    args = ["validate", "--suite", "paper", "--duration", "4", "--jobs", "2", "--out", str(out), "--quiet"]
    code = main([*args, *(a for s in specs for a in ("--controller", s))])
    report = json.loads((out / "report.json").read_text())
    names = [c["name"] for c in report["cases"]]
    assert names == ["paper/pd_balancer.py:PdBalancer", "paper/sliding_mode.py:SlidingMode", "paper/lqr"]
    for case in report["cases"]:  # each balances the robot on contact physics from 10 degrees
        assert case["plants"]["mujoco"]["status"] == "ok", case["name"]
    # The CLI's contract: exit 1 exactly when a check of some case failed (docs/validation.md).
    assert report["passed"] == all(k["passed"] for c in report["cases"] for k in c["checks"])
    assert code == (0 if report["passed"] else 1)
    table = capsys.readouterr().out
    head = next(line for line in table.splitlines() if line.startswith("scenario "))
    assert head.split()[2:] == ["pd_balancer.py:PdBalancer", "sliding_mode.py:SlidingMode", "lqr"]
    assert len(list((out / "logs").glob("*.mcap"))) == 9  # 3 controllers x 3 plants


def test_sweep_runs_a_plugin(tmp_path):
    from wipmj.cli import main
    from wipmj.studies import sweep

    sc = tmp_path / "short.toml"
    sc.write_text('name = "short"\nduration_s = 0.5\n[initial]\nalpha_deg = 5.0\n')
    out = tmp_path / "s"
    args = ["sweep", str(sc), "--controller", "examples/pd_balancer.py:PdBalancer", "--n", "4"]
    assert main([*args, "--vary", "alpha0_deg=grid:2,8,4", "--worst", "0", "--jobs", "1", "--out", str(out)]) == 0
    rows = sweep.read_done(out / "episodes.csv")
    assert sorted(float(r["alpha0_deg"]) for r in rows.values()) == [2.0, 4.0, 6.0, 8.0]
    assert all(r["status"] == "ok" for r in rows.values())


def test_a_plugin_setting_reaches_the_plugin_and_a_built_in_refuses_it(tmp_path, capsys):
    from wipmj.cli import main

    sc = tmp_path / "own.toml"
    sc.write_text('name = "own"\nduration_s = 0.2\n[controller]\nlam = 2.5\n')
    assert main(["run", str(sc), "--quiet"]) == 2
    assert "[controller] lam: not a setting of backstepping" in capsys.readouterr().err
    from wipmj import catalog, scenario
    from wipmj.robot import model

    params = model.extract_params(model.load_model())
    ctrl = catalog.make_controller("examples/sliding_mode.py:SlidingMode", params, scenario.load(str(sc)).controller)
    assert ctrl.lam == 2.5


def test_validate_refuses_a_broken_plugin_before_any_work(tmp_path, capsys):
    from wipmj.cli import main

    out = tmp_path / "v"
    assert main(["validate", "--suite", "paper", "--controller", "builtins:slice", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("wipmj validate: error: controller plugin 'builtins:slice': the controller lacks name")
    assert not (out / "logs").exists() or not list((out / "logs").glob("*.mcap"))
