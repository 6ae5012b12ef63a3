"""The public API, used as a user would: only `wipmj.api` is imported (docs/api.md)."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wipmj import api

ROOT = Path(__file__).resolve().parent.parent


def test_one_episode_through_the_public_api(tmp_path):
    result = api.run("paper", plant="full", duration_s=3.0, mcap=tmp_path / "r.mcap", log_rate_hz=50.0)
    assert result.summary["status"] == "ok" and result.summary["converged"]
    assert result.t.shape == (3000,) and result.zeta.shape == (3000, 3) and result.tau_wheels_nm.shape == (3000, 2)
    assert result.tilt_deg[0] == pytest.approx(10.0)  # the paper scenario starts at 10 deg
    assert set(result.estimates) >= {"m11", "varpi"}
    assert (tmp_path / "r.mcap").stat().st_size > 1000


def test_scenario_text_and_own_controller():
    class Pd:  # written only against the documented protocol
        name, state_names, n_adaptive, freeze_on_saturation = "pd", (), 0, False

        def initial_state(self):
            return np.zeros(0)

        def project(self, x):
            return x

        def output(self, t, zeta, zeta_dot, ref, x):
            return api.Output((0.0, 400.0 * zeta[2] + 60.0 * zeta_dot[2]), np.zeros(0), 0.0)

    sc = api.load_scenario("duration_s = 2.0\n[initial]\nalpha_deg = 5.0\n")
    result = api.run(sc, controller=Pd(), plant="full")
    assert result.summary["status"] == "ok" and abs(result.tilt_deg[-1]) < 0.5


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: api.run("paper", plant="moon"), ValueError, "plant 'moon'"),
        (lambda: api.run("paper", controller="pid"), ValueError, "controller 'pid'"),
        (lambda: api.run("paper", duration_s=-1.0), ValueError, "duration_s -1.0"),
        (lambda: api.run("paper", engine="gpu"), ValueError, "engine 'gpu'"),
        (lambda: api.make_controller(object()), TypeError, "lacks name"),
        (lambda: api.load_scenario(3), TypeError, "source"),
        (lambda: api.load_scenario("nowhere"), ValueError, "unknown scenario 'nowhere'"),
        (lambda: api.load_robot(5), TypeError, "path"),
        (lambda: api.batch_run("paper", "backstepping", [{"mass": 2.0}]), ValueError, "unknown keys mass"),
    ],
)
def test_bad_input_names_the_argument(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_the_documented_example_runs(tmp_path):
    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "notebook.py"), str(tmp_path)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "paper's law on MuJoCo: ok" in r.stdout and (tmp_path / "run.mcap").exists()


def test_a_published_robot_loads_by_name():
    from wipmj import api

    assert set(api.robots()) >= {"nxtway-gs", "upkie", "segway-rmp220"}
    assert "Yamamoto" in api.robots()["nxtway-gs"]
    nxt = api.load_robot("nxtway-gs")
    assert nxt.path.name == "nxtway-gs.xml" and nxt.params.M == 0.6 and nxt.params.motor_v_max == 8.087
    with pytest.raises(ValueError, match="model file not found"):
        api.load_robot("no-such-robot")


# One way to name a controller everywhere (issue 30): the same PD balancer, named five ways.
PD_FILE = ROOT / "examples" / "pd_balancer.py"


def _pd_class():
    from wipmj import plugins

    return plugins.find(f"{PD_FILE}:PdBalancer")


def test_a_controller_named_any_way_runs_the_same_episode():
    cls = _pd_class()
    p = api.load_robot().params
    named = {
        "file spec": f"{PD_FILE}:PdBalancer",
        "class": cls,
        "factory": lambda params, config: cls(params, config),
        "object": cls(p, {}),
    }
    tilts = {how: api.run("paper", controller=c, plant="full", duration_s=1.0).tilt_deg for how, c in named.items()}
    for how, tilt in tilts.items():
        np.testing.assert_array_equal(tilt, tilts["file spec"], err_msg=how)
    assert abs(tilts["class"][-1]) < abs(tilts["class"][0])  # and it balances: the tilt falls from 10 deg


def test_batch_run_builds_a_named_or_given_class_per_variant_and_refuses_an_object():
    cls = _pd_class()
    variants = [{"rider_mass_factor": 1.0}, {"rider_mass_factor": 1.2}]
    by_spec = api.batch_run(api.load_scenario("duration_s = 0.5\n"), f"{PD_FILE}:PdBalancer", variants)
    by_class = api.batch_run(api.load_scenario("duration_s = 0.5\n"), cls, variants)
    assert [r["max_abs_tilt_deg"] for r in by_spec] == [r["max_abs_tilt_deg"] for r in by_class]
    with pytest.raises(ValueError, match="give its class or factory"):
        api.batch_run("paper", cls(api.load_robot().params, {}), variants)


@pytest.mark.parametrize(
    "controller, message",
    [
        ("examples/pd_balancer.py", r"needs the name of its class or factory: examples/pd_balancer.py:NAME"),
        ("nowhere.py:Pd", "plugin file not found: nowhere.py"),
        (f"{PD_FILE}:Nothing", "has no 'Nothing'; it has PdBalancer"),
        ("pid", "unknown controller 'pid'; available: backstepping.*FILE.py:NAME or package.module:NAME"),
        (42, "a int object is not a controller"),
    ],
)
def test_the_same_one_line_errors_from_the_api_and_the_command_line(controller, message, capsys):
    from wipmj.cli import main

    with pytest.raises(ValueError, match=message) as raised:
        api.make_controller(controller)
    assert "\n" not in str(raised.value)
    if isinstance(controller, str):
        assert main(["run", "paper", "--duration", "0.1", "--controller", controller, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and re.search(message, err)


def test_validate_takes_controllers_and_refuses_what_workers_cannot_build(tmp_path):
    cls = _pd_class()
    with pytest.raises(ValueError, match="give its class or factory"):
        api.validate("paper", tmp_path / "a", controllers=[cls(api.load_robot().params, {})])
    with pytest.raises(ValueError, match="expected a non-empty list"):
        api.validate("paper", tmp_path / "b", controllers="lqr")
    with pytest.raises(ValueError, match="figures 'some': expected one of none, failed, all"):
        api.validate("paper", tmp_path / "c", figures="some")

    def local(params, config):  # not reachable by module and name from a worker
        return cls(params, config)

    with pytest.raises(ValueError, match="top level of a module"):
        api.validate("paper", tmp_path / "c", controllers=[local])


def test_a_plugin_file_imports_its_neighbour_and_a_module_path_is_found_from_the_working_directory(tmp_path):
    (tmp_path / "gains.py").write_text("K_ALPHA_FACTOR = 2.0\n")
    (tmp_path / "mine.py").write_text(
        "import gains\n"
        f"exec(open({str(PD_FILE)!r}).read())\n"
        "def make(params, config):\n"
        "    return PdBalancer(params, {'k_alpha': gains.K_ALPHA_FACTOR * params.m22 * params.g})\n"
    )
    r = subprocess.run([sys.executable, "-m", "wipmj", "run", "paper", "--plant", "full", "--duration", "0.2",
                        "--controller", str(tmp_path / "mine.py") + ":make", "--quiet"], capture_output=True,
                       text=True, cwd=ROOT)  # fmt: skip
    assert r.returncode in (0, 1), r.stderr  # 1: too short for the paper's checks; not 2, a usage error
    wipmj_command = Path(sys.executable).with_name("wipmj")  # its sys.path starts at bin/, not the working folder
    r = subprocess.run([str(wipmj_command), "run", "paper", "--plant", "full", "--duration", "0.2", "--controller",
                        "mine:make", "--quiet"], capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert r.returncode in (0, 1), r.stderr


def test_a_class_given_to_validate_is_named_for_the_workers_by_its_file_or_module():
    from controllers.lqr import Lqr
    from wipmj import plugins

    assert plugins.spec_of(_pd_class()) == f"{PD_FILE}:PdBalancer"
    assert plugins.spec_of(Lqr) == "controllers.lqr:Lqr"


@pytest.mark.slow
def test_validate_runs_a_class_it_was_given(tmp_path):
    report = api.validate("paper", tmp_path / "v", controllers=[_pd_class()])
    assert {c["controller"] for c in report["cases"]} == {f"{PD_FILE}:PdBalancer"}
