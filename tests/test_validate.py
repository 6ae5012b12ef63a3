"""wipmj validate: exit codes, report schema, a wrong model is caught, a crashing case is contained."""

import dataclasses
import hashlib
import json
import math
import re
import sys

import pytest

from tests import hand
from wipmj import catalog, progress
from wipmj.cli import main
from wipmj.logs.mcaplog import read_log
from wipmj.robot import plants
from wipmj.robot.model import DEFAULT_MODEL
from wipmj.robot.plants import PLANTS
from wipmj.studies import validate

QUICK = ["--suite", "paper", "--jobs", "2", "--log-rate", "50"]  # full 20 s: the RMS criteria are defined over it


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("v") / "report"
    code = main(["validate", *QUICK, "--out", str(out)])
    return code, out


def test_quick_suite_passes_and_writes_the_report(quick_report):
    code, out = quick_report
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["schema"] == "wipmj.validate/1" and report["passed"] is True
    assert 0 < report["elapsed_s"] < 600  # wall time of the episodes, not a clock reading
    for key in ["suite", "model", "n_cases", "n_failed", "versions", "criteria", "cases"]:
        assert key in report
    case = report["cases"][0]
    assert set(case["plants"]) == {"mujoco", "full", "paper"}
    assert {
        "rms_alpha_deg",
        "max_alpha_deg",
        "rms_theta_rad",
        "rms_v_m_s",
        "rms_s_m",
        "rms_tau_l_nm",
        "divergence_time_s",
    } <= set(case["gaps"]["full"])
    assert all({"name", "passed", "detail", "row"} == set(c) for c in case["checks"])
    assert (out / "report.md").read_text().startswith("# wipmj validate")
    rerun = case["rerun"]  # what reproduces the case: the scenario file's and the model's hashes, the seed
    assert rerun["scenario_sha256"] == hashlib.sha256((validate.BUILTIN_DIR / "paper.toml").read_bytes()).hexdigest()
    assert report["model_sha256"] == hashlib.sha256(DEFAULT_MODEL.read_bytes()).hexdigest() == rerun["model_sha256"]
    assert (out / "gaps.png").stat().st_size > 5000
    # By default only a failed case gets its figure (--figures failed): every case here passed.
    assert report["figures"] == "failed" and not any("figure" in c for c in report["cases"])
    assert not list((out / "figures").iterdir()) and "The failed cases'" in (out / "report.md").read_text()
    logs = sorted((out / "logs").glob("*.mcap"))
    assert len(logs) == 3 * len(validate.SUITES["paper"]["paper"])  # per plant
    for log in logs:  # each closed with its episode's summary, as the report has it
        plant = log.stem.split("__")[-1]
        controller = log.stem.split("__")[1]
        case = next(c for c in report["cases"] if c["controller"] == controller)
        summary = read_log(log).summary
        assert summary["status"] == "ok" and summary["t_converge_s"] == case["plants"][plant]["t_converge_s"]


def test_the_table_and_report_md_give_each_column_with_its_unit(quick_report):
    _, out = quick_report
    report, md = json.loads((out / "report.json").read_text()), (out / "report.md").read_text()
    terminal = validate.table(report)  # as `wipmj validate` prints it
    columns = terminal.splitlines()[0].split()
    # By hand, from the summary keys each column shows (max_abs_tilt_deg, rms_heading_err_rad_after_10s, ...).
    units = {"t_conv": "s", "max_a": "deg", "rms_a10": "deg", "rms_h10": "rad", "peak_tau": "N m", "sat%": "%",
             "gap_a_rms": "deg", "gap_v_rms": "m/s", "diverge": "s"}  # fmt: skip
    assert set(units) < set(columns) and len(columns) == 14
    for column in columns:
        unit = f" [{units[column]}]" if column in units else ""
        assert f"\n- `{column}`{unit}: " in md, column
        assert re.search(rf"^  {re.escape(column + unit)}  +\S", terminal, re.M), column
    assert md.index("- `max_a` [deg]") > md.index(columns[0])  # under the table
    assert terminal.splitlines()[-1].startswith(f"{report['n_cases']}/{report['n_cases']} cases passed")


def test_existing_report_is_not_overwritten(quick_report, capsys):
    _, out = quick_report
    before = (out / "report.json").read_text()
    assert main(["validate", *QUICK, "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "report.json").read_text() == before


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--suite", "nightly"], "available: default, ci, paper"),
        (["--suite", "ci", "--case", "paper/pid"], "available: paper/backstepping"),
        (["--jobs", "0"], "--jobs 0"),
        (["--model", "/nonexistent.xml"], "model file not found"),
    ],
)
def test_bad_usage_exit_2(args, fragment, tmp_path, capsys):
    assert main(["validate", *args, "--out", str(tmp_path / "o")]) == 2
    assert fragment in capsys.readouterr().err


def test_a_wrong_analytic_model_fails_the_comparison(tmp_path, monkeypatch):
    real = plants.make_plant

    def wrong_mass(name, model_path=None, sc=None, timestep_divisor=1):
        plant = real(name, model_path, sc, timestep_divisor)
        if name == "full":  # test-only fixture: the analytic model believes the body is 30 % heavier
            plant.params = dataclasses.replace(plant.params, M=1.3 * plant.params.M)
        return plant

    monkeypatch.setattr(plants, "make_plant", wrong_mass)
    report = validate.run_suite("paper", tmp_path, None, jobs=1, duration_s=3.0, progress=None)
    checks = {c["name"]: c for c in report["cases"][0]["checks"]}
    assert not checks["full model follows physics"]["passed"]
    assert not report["passed"]


def test_a_crashing_case_is_reported_while_the_others_run(tmp_path, monkeypatch):
    real = catalog.make_controller

    def crash_lqr(name, p, overrides=None):
        if name == "lqr":
            raise RuntimeError("boom")
        return real(name, p, overrides)

    monkeypatch.setattr(catalog, "make_controller", crash_lqr)
    shown = []

    class Bar:  # the progress bar: one update per finished case, crashed ones included
        def __init__(self, total, desc, enabled):
            shown.append([total, 0, enabled])

        def update(self, n):
            shown[-1][1] += n

        def set_postfix_str(self, text):
            pass

        __enter__ = lambda self: self  # noqa: E731
        __exit__ = lambda self, *exc: None  # noqa: E731

    monkeypatch.setattr(validate, "bar", Bar)
    report = validate.run_suite(
        "ci", tmp_path, None, jobs=2, cases=["paper/backstepping", "paper/lqr"], duration_s=2.0, progress=sys.stderr
    )
    assert shown == [[2, 2, True]]
    by_name = {c["name"]: c for c in report["cases"]}
    assert "boom" in by_name["paper/lqr"]["error"] and not by_name["paper/lqr"]["passed"]
    assert by_name["paper/backstepping"]["error"] is None
    assert "ERROR" in validate.table(report)


@pytest.mark.parametrize("figures", ["none", "all"])
def test_figures_none_or_all(tmp_path, figures):
    out = tmp_path / "v"
    assert (
        main(
            [
                "validate",
                "--suite",
                "ci",
                "--case",
                "paper/lqr",
                "--duration",
                "1",
                "--figures",
                figures,
                "--jobs",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 1
    )  # fmt: skip (1 s: too short to converge)
    report = json.loads((out / "report.json").read_text())
    drawn = sorted(p.name for p in (out / "figures").iterdir())
    assert drawn == ([] if figures == "none" else ["paper__lqr.png"])
    assert (out / "gaps.png").exists() == (figures == "all")
    assert ("figure" in report["cases"][0]) == (figures == "all")


def test_a_case_is_its_episodes_run_here_to_the_last_digit(tmp_path, monkeypatch):
    """The report's numbers for a case equal its three episodes run in this process and compared
    directly (metrics.summarize, compare.gap): the worker, its JSON and the report change no digit."""
    from wipmj import assembly, scenario
    from wipmj.loop import metrics
    from wipmj.loop.runner import run_episode
    from wipmj.studies import compare

    out = tmp_path / "v"
    asked = []
    monkeypatch.setattr(validate, "bar", lambda *a, enabled: asked.append(enabled) or progress.bar(*a, enabled=enabled))
    report = validate.run_suite("ci", out, None, jobs=1, cases=["payload/backstepping"], duration_s=3.0, progress=None)
    assert asked == [False]  # progress=None: no progress bar
    (case,) = report["cases"]
    sc = scenario.replace_duration(scenario.load("payload"), 3.0)
    eps = {p: run_episode(*assembly.build(p, None, "backstepping", sc), sc) for p in PLANTS}
    text = lambda d: json.dumps(d, sort_keys=True, default=float)  # noqa: E731 (NaN, "after 10 s", as text)
    for p, ep in eps.items():
        assert text({k: v for k, v in case["plants"][p].items() if k != "mcap"}) == text(metrics.summarize(ep)), p
    for p in ("full", "paper"):
        assert text(case["gaps"][p]) == text(compare.gap(eps["mujoco"], eps[p])), p
    again = json.loads((out / "cases" / "payload__backstepping.json").read_text())["case"]
    assert text(again) == text({k: v for k, v in case.items() if k != "rerun"})  # rerun: added by the report


def test_resume_reuses_finished_cases(tmp_path):
    out = tmp_path / "v"
    args = ["validate", "--suite", "paper", "--duration", "2", "--jobs", "2", "--log-rate", "50", "--out", str(out)]
    # Over 2 s the transient dominates the RMS gaps: our weighted law's full-model gap exceeds its
    # 20 s limit (docs/validation.md, "--duration shortens the episode"), so a check fails: exit 1.
    assert main(args) == 1
    first = json.loads((out / "report.json").read_text())
    saved = sorted((out / "cases").glob("*.json"))
    assert len(saved) == 2  # two cases: the paper's law and ours, each on three plants
    (out / "report.json").unlink()  # as if killed before the report was written ...
    saved[0].unlink()  # ... with one case unfinished
    assert main([*args, "--resume"]) == 1  # the same verdict from the resumed case
    again = json.loads((out / "report.json").read_text())
    assert again["resumed_cases"] == 1
    assert again["cases"] == first["cases"]  # every summary, check, gap and rerun command
    assert again["model_sha256"] == first["model_sha256"] and len(again["cases"][0]["rerun"]["commands"]) == 3


def test_validate_a_variant_robot_end_to_end(variant_path, tmp_path):
    # 60 kg rider, CoM at 0.8 m: the same command works with the robot's own parameters.
    out = tmp_path / "heavy"
    code = main(["validate", "--suite", "paper", "--model", str(variant_path), "--jobs", "2", "--out", str(out)])
    report = json.loads((out / "report.json").read_text())
    # The CLI's contract: exit 1 exactly when a check of some case failed (docs/validation.md).
    assert report["passed"] == all(k["passed"] for c in report["cases"] for k in c["checks"])
    assert code == (0 if report["passed"] else 1)
    assert report["model"] == str(variant_path)
    case = report["cases"][0]
    # The analytic model is built from this MJCF: it still follows the tilt of the physics closely ...
    assert case["gaps"]["full"]["rms_alpha_deg"] <= 0.01
    # ... and the controller's initial estimates are this robot's (m22 g = (60 + 6 + 2 Ja/R^2) 9.81 / 2).
    assert case["plants"]["full"]["final_estimates"]["theta2_m22g"] > 300


def fixed_law_wheel_torque_at_start():
    """The paper's law (26)-(27), (46)-(47) with exact parameters at the paper scenario's start,
    by hand from the robot's numbers (models/wip.xml): per-wheel torque R tau2/2 + R tau1/D [N m]."""
    R, D, B, g, m22, ML, m33 = hand.R, hand.D, hand.B, hand.G, hand.M22, hand.ML, hand.M33
    a, v0, theta_rate = math.radians(10.0), 0.05, 0.4  # alpha(0), v(0); z1(0) = 0, omega(0) = 0
    c1, c2, c3, c4 = 3.0, 3.0, 10.0, 20.0  # docs/controller.md
    varpi0 = m22 * m33 / ML - ML  # the estimate's value, upright
    z3, z4 = a, c3 * a
    tau2 = varpi0 * (c4 * z4 + z3) + m22 * g * math.tan(a) + 2 * B / R**2 * v0  # (46)-(47)
    z2 = -theta_rate  # omega(0) = 0 against theta_d_dot = 0.4: both regressors Psi1 vanish
    tau1 = hand.M11_UPRIGHT * (-c2 * z2 + c1 * theta_rate)  # (26)-(27)
    return R * tau2 / 2 + R * abs(tau1) / D


@pytest.mark.slow
def test_default_suite_findings(tmp_path):
    """The full default suite (60 episodes, ~1 min on 2 cores): run with `pytest -m slow`."""
    out = tmp_path / "default"
    assert main(["validate", "--jobs", "2", "--out", str(out)]) == 1
    report = json.loads((out / "report.json").read_text())
    cases = {c["name"]: c for c in report["cases"]}
    failed = {name: [k["name"] for k in c["checks"] if not k["passed"]] for name, c in cases.items() if not c["passed"]}
    # Predicted by hand: with exact parameters the paper's law asks 26.7 N m of one wheel at t = 0
    # (258 N of forward force), above the 20 N m limit on any plant; half-estimates ask half of it.
    predicted = fixed_law_wheel_torque_at_start()
    assert predicted == pytest.approx(26.7, abs=0.05) and predicted > 20.0
    assert failed["paper/backstepping-fixed"] == [f"{p}: within motor limit" for p in PLANTS]
    # Predicted: on mu = 0.05 the wheels can push at most mu (M + 2m) g = 11.8 N, far less than any
    # law asks at t = 0 (over 100 N), so every controller slips and physics leaves the no-slip model.
    for name, c in cases.items():
        if name.startswith("low-friction/"):
            slip = next(k for k in c["checks"] if k["name"] == "physics departs from the no-slip model (wheels slip)")
            assert slip["passed"], name
    # Measured, not predicted (README, "Findings"): LQR, tuned on the no-slip model, saturates and
    # falls on that floor; the backstepping laws keep it up. Every other case passes.
    assert cases["low-friction/lqr"]["plants"]["mujoco"]["status"] == "fell"
    assert set(failed) == {"low-friction/lqr", "paper/backstepping-fixed"}


def _run_case_dies_once(task):
    """validate.run_case, but the worker running the case dies the first time."""
    import os
    from pathlib import Path

    marker = Path(os.environ["WIPMJ_TEST_MARKER"])
    if not marker.exists():
        marker.write_text("died")
        os._exit(9)
    return _real_run_case(task)


_real_run_case = validate.run_case


def test_validate_survives_a_lost_worker(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WIPMJ_TEST_MARKER", str(tmp_path / "died"))
    monkeypatch.setattr(validate, "run_case", _run_case_dies_once)  # the pool forks: workers see it
    report = validate.run_suite(
        "paper", tmp_path / "v", None, jobs=2, cases=["paper/backstepping"], duration_s=2.0, progress=None
    )
    err = capsys.readouterr().err
    assert (tmp_path / "died").exists() and "a worker process died" in err and "(retry 1/3)" in err
    case = report["cases"][0]
    assert case["error"] is None and set(case["plants"]) == {"mujoco", "full", "paper"}
    assert case["plants"]["paper"]["status"] == "ok"


def test_the_realism_suite_runs_a_case_on_its_robot_and_a_slope_on_mujoco_alone(tmp_path):
    from wipmj.cli import main

    out = tmp_path / "r"
    args = ["validate", "--suite", "realism", "--case", "slope/lqr", "--case", "paper@segway-rmp220/lqr"]
    assert main([*args, "--duration", "1", "--out", str(out), "--quiet"]) in (0, 1)
    report = json.loads((out / "report.json").read_text())
    cases = {c["name"]: c for c in report["cases"]}
    assert set(cases["slope/lqr"]["plants"]) == {"mujoco"}  # the analytic floor is flat
    segway = cases["paper@segway-rmp220/lqr"]
    assert set(segway["plants"]) == {"mujoco", "full", "paper"}
    assert all("--robot segway-rmp220" in cmd for cmd in segway["rerun"]["commands"])
    # the segway's 66.8 N m limit, not models/wip.xml's 20 N m, bounds its torques
    assert 20.0 < segway["plants"]["mujoco"]["peak_wheel_torque_nm"] <= 66.8 + 1e-9
