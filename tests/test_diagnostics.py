"""Diagnostics that point at the line (issue 30): a controller that raises, a non-finite torque, a
short or failed episode's summary, --traceback, and the API's own repr and dir."""

import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from wipmj import api
from wipmj.cli import main

PLUGIN = textwrap.dedent("""
    import numpy as np
    from wipmj.api import LawController, Output


    class Raises:
        name, state_names, n_adaptive, freeze_on_saturation = "raises", (), 0, False

        def __init__(self, params, config):
            self.k = 2.0 * params.m22 * params.g

        def initial_state(self):
            return np.zeros(0)

        def project(self, x):
            return x

        def output(self, t, zeta, zeta_dot, ref, x):
            if t > 0.5:
                raise RuntimeError("gain table exhausted")  # line 20
            return Output((0.0, self.k * zeta[2]), np.zeros(0), 0.0)


    def nan_law(p, x, x_dot, t, state, ref):
        tau2 = p[0] * state[2]
        return 0.0, tau2 * np.nan if t >= 1.0 else tau2, 0.0


    class NanLaw(LawController):
        name, state_names, n_adaptive, freeze_on_saturation = "nan-law", (), 0, False
        law = nan_law

        def __init__(self, params, config):
            self.p = np.array([2.0 * params.m22 * params.g])

        def initial_state(self):
            return np.zeros(0)

        def law_parameters(self):
            return self.p


    raise_on_import = False
""")


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "mine.py"
    path.write_text(PLUGIN)
    assert "line 20" in path.read_text().splitlines()[19]  # the raise is on the line its message names
    return path


def run(*argv):
    return subprocess.run([sys.executable, "-m", "wipmj", "run", "paper", "--plant", "full", "--quiet", *argv],
                          capture_output=True, text=True)  # fmt: skip


def test_a_controller_that_raises_is_named_with_its_file_and_line_and_the_summary_stops(plugin):
    r = run("--duration", "2", "--controller", f"{plugin}:Raises")
    assert r.returncode == 1
    head, *rest = r.stdout.strip().splitlines()
    assert "error at t = 0.50 s" in head and f"RuntimeError: gain table exhausted ({plugin}:20)" in head
    assert len(rest) == 1 and "--traceback" in rest[0]  # no rows of nan after it
    assert "nan" not in r.stdout and "Traceback" not in r.stderr
    shown = run("--duration", "2", "--controller", f"{plugin}:Raises", "--traceback")
    assert f'File "{plugin}", line 20, in output' in shown.stderr and "RuntimeError" in shown.stderr


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_a_non_finite_torque_is_the_controllers(plugin, engine):
    r = run("--duration", "2", "--controller", f"{plugin}:NanLaw", "--engine", engine)
    head = r.stdout.splitlines()[0]
    assert "diverged at t = 1.00 s" in head and "nan-law returned a non-finite torque at t = 1.000 s" in head
    assert "torque was not finite" in r.stdout


def test_an_import_error_is_one_line_and_its_traceback_on_request(plugin, capsys):
    plugin.write_text(PLUGIN.replace("raise_on_import = False", "1 / 0"))
    assert main(["run", "paper", "--controller", f"{plugin}:Raises"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ZeroDivisionError" in err
    assert main(["run", "paper", "--controller", f"{plugin}:Raises", "--traceback"]) == 2
    err = capsys.readouterr().err
    line = PLUGIN.splitlines().index("raise_on_import = False") + 1
    assert f'File "{plugin}", line {line}' in err and err.strip().splitlines()[-1].startswith("wipmj run: error:")


def test_a_short_episodes_summary_says_what_it_cannot_know_instead_of_nan(capsys):
    assert main(["run", "paper", "--plant", "full", "--duration", "2", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and " inf " not in out and "shorter than 10 s" in out
    assert "paper's scheme" not in out  # the text never assumes the paper's law


def test_the_api_prints_the_traceback_when_asked(plugin, capsys):
    controller = f"{plugin}:Raises"
    result = api.run("paper", controller=controller, plant="full", duration_s=1.0)
    assert result.summary["status"] == "error" and "Traceback" not in capsys.readouterr().err
    api.run("paper", controller=controller, plant="full", duration_s=1.0, traceback=True)
    assert re.search(rf'File "{re.escape(str(plugin))}", line 20', capsys.readouterr().err)


def test_a_result_prints_short_and_the_api_lists_only_its_own_names():
    result = api.run("paper", plant="paper", duration_s=0.5)
    text = repr(result)
    assert len(text) < 300 and "array(" not in text and "500 samples" in text
    assert dir(api) == sorted(api.__all__) and "np" not in dir(api)
    assert np.isfinite(result.tilt_deg).all()


def test_a_sweep_whose_controller_raises_says_where(plugin, tmp_path, capsys):
    argv = ["sweep", "paper", "--controller", f"{plugin}:Raises", "--n", "2", "--jobs", "1", "--out",
            str(tmp_path / "s"), "--quiet"]  # fmt: skip
    main(argv)
    err = capsys.readouterr().err
    assert "2 episodes ended in an error" in err and f"({plugin}:20)" in err and "--traceback" in err
    main([*argv, "--force", "--traceback"])
    assert f'File "{plugin}", line 20, in output' in capsys.readouterr().err


def test_validate_says_why_a_case_failed_on_the_terminal_and_in_the_report(plugin, tmp_path, capsys):
    out = tmp_path / "v"
    argv = ["validate", "--suite", "paper", "--duration", "1", "--controller", f"{plugin}:Raises", "--out", str(out)]
    assert main([*argv, "--quiet", "--jobs", "1"]) == 1
    text = capsys.readouterr().out
    assert (
        "failed checks:" in text
        and f"mujoco: raises at t = 0.501 s: RuntimeError: gain table exhausted ({plugin}:20)" in text
    )
    assert f"({plugin}:20)" in (out / "report.md").read_text()
