"""The claims suite: every claim on every plant, end to end, and its bad-input answers."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import variant_xml
from wipmj import catalog, scenario
from wipmj.robot import model
from wipmj.robot.plants import PLANTS
from wipmj.studies import claims

P = model.extract_params(model.load_model())


def wipmj(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "wipmj", *args], capture_output=True, text=True, cwd=cwd)


def test_claims_suite_reports_every_claim_on_every_plant(tmp_path):
    out = tmp_path / "claims"
    r = wipmj(
        "validate",
        "--suite",
        "claims",
        "--duration",
        "2",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--json",
        str(tmp_path / "r.json"),
    )
    assert r.returncode == 0, r.stderr  # the Lyapunov identities hold on the paper plant
    report = json.loads((tmp_path / "r.json").read_text())
    rows = report["claims"]
    for cid in claims.CLAIMS:
        for plant in PLANTS:
            mine = [c for c in rows if c["id"] == cid and c["plant"] == plant]
            assert mine, (cid, plant)
            for c in mine:
                assert {"id", "plant", "scenario", "holds", "figure", "detail"} <= set(c)
                assert (out / c["figure"]).is_file()
    # On the model the theorems were proved for, the identity V_dot = -sum c z^2 + neglected holds in
    # the continuous-time limit; on contact physics the model error shows (docs/claims.md).
    lyap = {(c["id"], c["plant"]): c["values"] for c in rows if c["id"].endswith("lyapunov")}
    for cid in ("theorem1-lyapunov", "theorem2-lyapunov"):
        paper = lyap[(cid, "paper")]
        assert paper["residual_limit"] <= claims.IDENTITY_TOL * paper["dissipation"]
        # Extrapolation does what it is for: the 1 kHz residual is the sampled-data error, first order in h.
        assert paper["residual_native"] > 100 * paper["residual_limit"]
        assert lyap[(cid, "mujoco")]["residual_limit"] > 100 * paper["residual_limit"]
    assert "remark-gains" in (out / "report.md").read_text()


def test_claims_draw_the_figures_asked_for(tmp_path):
    """--figures failed draws only the claims that do not hold, none draws nothing."""
    from wipmj.studies import study

    drawn = {}
    for figures in ("none", "failed"):
        out = tmp_path / figures
        report = study.claims(out, model_path=None, jobs=1, progress=None, duration_s=1.0, long_s=1.0,
                              ids=["tracking-converges", "theorem1-lyapunov"], figures=figures)  # fmt: skip
        drawn[figures] = sorted(p.name for p in (out / "figures").glob("*.png"))
        failing = {r["id"] for r in report["claims"] if r["holds"] is False}  # a figure shows a claim on every plant
        assert all((r["figure"] is not None) == (figures == "failed" and r["id"] in failing) for r in report["claims"])
    assert failing == {"theorem1-lyapunov"}  # on MuJoCo (the model error); tracking is undecided over 1 s
    assert drawn == {"none": [], "failed": ["theorem1-lyapunov.png"]}


def test_every_claim_names_its_evidence_and_a_case_runs_only_that():
    assert claims.EVIDENCE.keys() == claims.CLAIMS.keys()
    keys = {t.key for t in claims.plan(None, None, ["theorem2-lyapunov"])}
    assert keys == {f"identity/{n}" for n in claims.TIMESTEP_DIVISORS}
    tasks = claims.plan(None, None, None)
    for cid in claims.EVIDENCE:
        assert claims.plan(None, None, [cid]), cid  # every pattern matches an episode
    assert {t.divisor for t in tasks} == set(claims.TIMESTEP_DIVISORS)


# A subclass of the paper's law with one update law changed, as a user's plugin (docs/claims.md).
PLUGIN = """
from controllers import AdaptiveBackstepping
from controllers.base import Output
from wipmj import catalog


class Unchanged(AdaptiveBackstepping):
    def __init__(self, params, config):
        super().__init__(params, catalog.backstepping_config("backstepping", config), name="unchanged")


class WrongSign49(Unchanged):
    \"\"\"d theta2_hat / dt = -Lambda Psi2 z4: the sign of (49) flipped.\"\"\"

    def output(self, t, zeta, zeta_dot, ref, x):
        out = super().output(t, zeta, zeta_dot, ref, x)
        x_dot = out.x_dot.copy()
        x_dot[3:7] = -x_dot[3:7]
        return Output(out.tau, x_dot, out.lyapunov)
"""


def test_the_claims_suite_fails_a_wrong_update_law_and_passes_the_right_one(tmp_path):
    plugin = tmp_path / "laws_under_test.py"
    plugin.write_text(PLUGIN)
    results = {}
    for name in ("Unchanged", "WrongSign49"):
        out = tmp_path / name
        args = ["--case", "theorem1-lyapunov", "--case", "theorem2-lyapunov", "--quiet", "--jobs", "2"]
        r = wipmj("validate", "--suite", "claims", "--controller", f"{plugin}:{name}", "--out", str(out), *args)
        report = json.loads((out / "report.json").read_text())
        results[name] = (r.returncode, {(c["id"], c["plant"]): c["holds"] for c in report["claims"]})
        assert report["controller"] == f"{plugin}:{name}"
        drawn = sorted(p.name for p in (out / "figures").iterdir())  # the figures of the claims run, no empty others
        assert drawn == ["theorem1-lyapunov.png", "theorem2-lyapunov.png"]
    assert results["Unchanged"][0] == 0 and results["Unchanged"][1][("theorem2-lyapunov", "paper")] is True
    assert results["WrongSign49"][0] == 1
    assert results["WrongSign49"][1][("theorem2-lyapunov", "paper")] is False
    assert results["WrongSign49"][1][("theorem1-lyapunov", "paper")] is True  # the heading law is untouched


def test_a_controller_without_the_paper_structure_is_one_line_exit_2(tmp_path):
    plugin = tmp_path / "laws_under_test.py"
    plugin.write_text(PLUGIN)
    pd = Path(__file__).resolve().parent.parent / "examples" / "pd_balancer.py"
    for spec in ("lqr", f"{pd}:PdBalancer"):  # a valid controller without the paper law's states
        r = wipmj("validate", "--suite", "claims", "--controller", spec, "--out", str(tmp_path / "o"))
        assert r.returncode == 2, r.stderr
        assert "the claims need the paper law's structure" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_a_claim_that_cannot_be_evaluated_is_reported_not_dropped():
    p = model.extract_params(model.load_model())
    rows = claims.evaluate({}, lambda plant, overrides: catalog.make_controller("backstepping", p), {})
    assert {(r["id"], r["plant"]) for r in rows} == {(c, p) for c in claims.CLAIMS for p in PLANTS}
    assert all(r["holds"] is None and r["detail"] for r in rows)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--case", "theorem9"], "unknown claim 'theorem9'"),
        (["--duration", "-1"], "--duration -1.0"),
    ],
)
def test_claims_bad_input_is_one_line_exit_2(tmp_path, args, message):
    r = wipmj("validate", "--suite", "claims", "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_a_model_that_makes_varpi_undefined_is_refused(tmp_path):
    xml = tmp_path / "flat.xml"
    xml.write_text(variant_xml(L=0.0))  # CoM on the axle: M L = 0, varpi undefined
    r = wipmj("validate", "--suite", "claims", "--model", str(xml), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert "M L = 0" in r.stderr and "Traceback" not in r.stderr


def test_a_duration_override_is_in_the_logged_scenario_text():
    sc = scenario.replace_duration(scenario.load("paper"), 60.0)
    assert scenario.parse(sc.source_text).duration_s == 60.0
    assert scenario.parse(scenario.load("paper").source_text).duration_s == 20.0


MUTANT_PLUGIN = """

from controllers import AdaptiveBackstepping as _Base
from wipmj import catalog as _catalog


class Mutant(_Base):
    def __init__(self, params, config):
        super().__init__(params, _catalog.backstepping_config("backstepping", config), name="mutant")
        self._law = paper_law  # this module's, mutated
"""


@pytest.mark.slow
def test_every_sign_mutant_of_the_papers_laws_fails_a_must_hold_claim(tmp_path):
    """Each sign mutant of (26)-(30), (46)-(50) as a plugin, judged as the suite judges the must-hold
    claims: its identity episodes on the paper plant (the CLI end to end: the (49) test above)."""
    import ast

    import numpy as np

    from tests.test_controllers import sign_mutant_modules
    from wipmj.loop.runner import run_episode
    from wipmj.robot import plants

    sc = scenario.replace_duration(scenario.load("paper"), claims.IDENTITY_S)
    correct = run_episode(plants.make_plant("paper", None, sc), catalog.make_controller("backstepping", P), sc)
    equivalent, failed, passed = [], [], []
    for i, (label, tree) in enumerate(sign_mutant_modules()):
        path = tmp_path / f"mutant{i}.py"
        path.write_text(ast.unparse(tree) + MUTANT_PLUGIN)
        spec = f"{path}:Mutant"
        ctrl = catalog.make_controller(spec, P, {})
        ep = run_episode(plants.make_plant("paper", None, sc), ctrl, sc, engine="python")
        if ep.n == correct.n and np.array_equal(ep.tau_generalized, correct.tau_generalized):
            equivalent.append(label)  # the same torques, so the same everything: no check can see it
            continue
        tasks = [t for t in claims.plan(None, None, list(claims.MUST_HOLD)) if t.plant == "paper"]
        runs = {t.divisor: claims.run_task(t, None, "python", spec)[1] for t in tasks}
        rows = claims._lyapunov("paper", runs, claims.identity(catalog.make_controller(spec, P, {}), runs), {})
        (passed if all(r["holds"] for r in rows) else failed).append(label)
    # The sign of the reference's acceleration in (27) and (47): zero for the paper's ramp and alpha_d = 0.
    assert len(equivalent) == 2 and {label[:4] for label in equivalent} == {"(27)", "(47)"}, equivalent
    assert passed == [] and len(failed) >= 20, (passed, failed)
