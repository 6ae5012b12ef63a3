"""The claims suite: every claim on every plant, end to end, and its bad-input answers."""

import json
import subprocess
import sys

import pytest

from tests.conftest import variant_xml
from wipmj import catalog, claims, model, scenario
from wipmj.plants import PLANTS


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
    # On the model the theorems were proved for, the identity V_dot = -sum c z^2 + neglected holds to
    # integration error; on contact physics the model error shows (docs/claims.md).
    lyap = {(c["id"], c["plant"]): c["values"] for c in rows if c["id"].endswith("lyapunov")}
    for cid in ("theorem1-lyapunov", "theorem2-lyapunov"):
        paper = lyap[(cid, "paper")]
        assert paper["identity_residual"] < 1e-3 * paper["V0"]
        assert lyap[(cid, "mujoco")]["identity_residual"] > paper["identity_residual"]
    assert "remark-gains" in (out / "report.md").read_text()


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
