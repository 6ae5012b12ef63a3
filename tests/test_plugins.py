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
