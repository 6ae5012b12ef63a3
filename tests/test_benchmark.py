"""wipmj benchmark: the robustness draws as the controller does not see them, the integrals by hand,
and the command end to end."""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from wipmj import catalog
from wipmj.robot.model import extract_params, load_model
from wipmj.studies import benchmark


def test_integrals_by_hand():
    t = np.arange(0, 2.0, 0.001)
    n = len(t)
    truth = np.zeros((n, 6))
    truth[:, 2] = 0.1  # tilt 0.1 rad for 2 s: 0.02 rad^2 s
    truth[:, 0] = 0.3  # heading 0.3 rad above a reference at 0: 0.18 rad^2 s
    ep = SimpleNamespace(t=t, n=n, truth=truth, reference=np.zeros((n, 6)), tau_wheels=np.full((n, 2), 3.0))
    got = benchmark._integrals(ep)
    assert got == pytest.approx({"ise_tilt": 0.02, "ise_heading": 0.18, "energy": 2 * 9.0 * 2.0})


def test_draws_are_the_same_for_everyone_and_within_their_stated_bounds():
    draws = [benchmark.draw(0, i) for i in range(400)]
    assert draws[7] == benchmark.draw(0, 7) and draws[7] != benchmark.draw(1, 7)
    for key, lo, hi in [("mass_factor", 0.7, 1.3), ("com_factor", 0.7, 1.3), ("push_n", -100, 100),
                        ("push_t_s", 2.0, 6.0)]:  # fmt: skip
        values = np.array([d[key] for d in draws])
        assert lo <= values.min() and values.max() <= hi
        assert values.min() < lo + 0.05 * (hi - lo) and values.max() > hi - 0.05 * (hi - lo)  # the range is used
    sc = benchmark.robust_scenario(draws[0])
    assert sc.push["force_n"] == draws[0]["push_n"] and sc.duration_s == benchmark.ROBUST_DURATION_S


def test_the_controller_is_built_from_the_nominal_model_and_the_plant_from_the_draw(monkeypatch):
    """Parameter error means the controller does not know it: its parameters are the MJCF's, the
    plant's are the draw's."""
    seen = []
    make = catalog.make_controller

    def spy(name, p, overrides=None):
        seen.append(p)
        return make(name, p, overrides)

    from wipmj.robot import plants

    built = []

    class PlantSpy(plants.AnalyticPlant):
        def __init__(self, params, variant):
            built.append(params)
            super().__init__(params, variant)

    monkeypatch.setattr(catalog, "make_controller", spy)
    monkeypatch.setattr(plants, "AnalyticPlant", PlantSpy)
    out = benchmark.robust_task({"controller": "lqr", "plant": "full", "model": None, "seed": 0, "draws": [0, 1]})
    assert out["error"] is None and len(out["recovered"]) == 2
    nominal = extract_params(load_model(None))
    assert all(p.M == nominal.M and p.L == nominal.L for p in seen)
    for i, p in enumerate(built):
        d = benchmark.draw(0, i)
        assert p.M == pytest.approx(nominal.M * d["mass_factor"]) and p.L == pytest.approx(nominal.L * d["com_factor"])


def test_benchmark_command_end_to_end(tmp_path):
    out = tmp_path / "bm"
    cmd = [sys.executable, "-m", "wipmj", "benchmark", "--controller", "lqr", "--controller", "pid-cascade",
           "--plant", "full", "--episodes", "3", "--rays", "4", "--steps", "1", "--out", str(out),
           "--json", str(tmp_path / "b.json")]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "b.json").read_text())
    assert [(r["controller"], r["plant"]) for r in report["rows"]] == [("lqr", "full"), ("pid-cascade", "full")]
    assert all(r["robust_n"] == 3 and not r["error"] for r in report["rows"])
    csv = (out / "benchmark.csv").read_text().splitlines()
    assert csv[0].startswith("controller,plant,") and len(csv) == 3
    assert (out / "benchmark.md").is_file() and (out / "figures" / "benchmark.png").is_file()
    assert "| lqr |" in done.stdout and "| pid-cascade |" in done.stdout
    # each row's performance is its own controller's: a fresh run of the paper scenario, built the usual way
    from wipmj import assembly
    from wipmj.loop import metrics
    from wipmj.loop.runner import run_episode
    from wipmj.studies.validate import load_scenario

    for row in report["rows"]:
        plant, ctrl = assembly.build("full", None, row["controller"], load_scenario("paper"))
        m = metrics.summarize(run_episode(plant, ctrl, load_scenario("paper"), keep=0))
        assert row["peak_torque_nm"] == pytest.approx(m["peak_wheel_torque_nm"], rel=1e-9)
        assert f"| {row['peak_torque_nm']:.1f} |" in done.stdout
    md = (out / "benchmark.md").read_text()
    assert md.count("![summary](figures/benchmark.png)") == 1 and "![lqr](figures/roa_lqr.png)" in md
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 2 and "--force" in again.stderr
    bad = subprocess.run([*cmd[:4], "--episodes", "0", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and "--episodes 0" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def _refuses_paper(task):  # module level: the pool pickles it by name
    if task["plant"] == "paper":
        return {**task, "error": "ModelError: no linearisation for this plant"}
    return benchmark.performance_task(task)


def test_a_controller_that_cannot_run_on_a_plant_is_said_in_its_row(tmp_path, monkeypatch):
    """The row of a plant the controller cannot run on carries the error, the others their figures,
    and the table says so instead of printing numbers (the workers are forked: they see the patch)."""
    monkeypatch.setitem(benchmark.KINDS, "performance", _refuses_paper)
    report = benchmark.run(["lqr"], ["full", "paper"], tmp_path, episodes=1, rays=4, steps=1, jobs=1, progress=False)
    rows = {r["plant"]: r for r in report["rows"]}
    assert rows["paper"]["error"] == "ModelError: no linearisation for this plant" and rows["full"]["error"] is None
    assert "cannot run: ModelError" in benchmark.table(report, "paper")
    assert rows["full"]["robust_n"] == 1 and (tmp_path / "figures" / "benchmark.png").is_file()


def test_the_table_says_the_share_and_its_interval_in_percent():
    row = {"controller": "c", "plant": "p", "error": None, "converged": True, "status": "ok", "t_converge_s": 1.5,
           "ise_tilt": 0.01, "ise_heading": 0.02, "energy": 3.0, "peak_torque_nm": 4.0, "roa_largest_tilt_deg": 30.0,
           "roa_area_share": 0.25, "roa_empty": False, "robust_share": 0.5, "robust_ci": [0.3, 0.7], "us_per_step": 2.0,
           "qp_us": None}  # fmt: skip
    line = benchmark.table({"rows": [row]}, "p").splitlines()[-1]
    assert line == "| c | 1.50 | 0.01 | 0.02 | 3 | 4.0 | 30.0 | 25 % | 50 % [30, 70] | 2.0 |"
