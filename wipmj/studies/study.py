"""The validation studies as `wipmj validate` and api.validate run them: the episodes, then their
figures and report files in the output directory. Arguments are checked by the callers."""

from __future__ import annotations

import sys
from pathlib import Path

from wipmj.output import file_safe, write_json, write_text


def forget_episodes(out: Path) -> None:
    """Remove the episodes an earlier run saved for --resume (what --force means)."""
    for old in (Path(out) / "episodes").glob("*.npz"):
        old.unlink()


def validate(suite: str, out: Path, *, progress=sys.stderr, **options) -> dict:
    """validate.run_suite(suite, out, **options), a figure per case, gaps.png, report.json and report.md."""
    from wipmj.robot.plants import PLANTS
    from wipmj.studies import validate as suites
    from wipmj.studies.plots import plot_episodes, plot_gaps

    report = suites.run_suite(suite, out, progress=progress, **options)
    episodes = report.pop("_episodes")
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    for case in report["cases"]:
        eps = [(p, episodes.get(f"{case['name']}/{p}")) for p in PLANTS]
        eps = [(p, e) for p, e in eps if e is not None]
        if eps:
            name = file_safe(case["name"].replace("/", "__")) + ".png"  # a plugin's FILE.py:NAME holds ':'
            plot_episodes([e for _, e in eps], [p for p, _ in eps], figures / name,
                          title=f"{case['name']}: MuJoCo vs analytic plants",
                          **_figure_context(case, options.get("model")))  # fmt: skip
            case["figure"] = f"figures/{name}"
    plot_gaps(report, out / "gaps.png")
    _write(out, report, suites.markdown(report))
    return report


def _figure_context(case: dict, model) -> dict:
    """plots.context of a case: its torque limit and true values, from the MuJoCo plant and the
    controller the case's episodes were built from (as assembly.build makes them)."""
    from wipmj import catalog
    from wipmj.robot import plants
    from wipmj.studies import plots
    from wipmj.studies import validate as suites

    sc = suites.load_scenario(case["scenario"])
    plant = plants.make_plant("mujoco", suites.case_model(case["scenario"], model), sc)
    return plots.context(plant, catalog.make_controller(case["controller"], plant.params, sc.controller))


def claims(out: Path, *, progress=sys.stderr, **options) -> dict:
    """claims.run(out, **options) with its figures, report.json and report.md."""
    from wipmj.studies import claim_plots
    from wipmj.studies import claims as paper_claims

    report = paper_claims.run(out, progress=progress, draw=claim_plots.plot_all, **options)
    _write(out, report, paper_claims.markdown(report))
    return report


def _write(out: Path, report: dict, markdown: str) -> None:
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown)
