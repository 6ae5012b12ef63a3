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
    assert "runs on the Python engine" in r.stderr  # a plugin has no compiled form: said once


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
