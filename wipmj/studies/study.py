"""The validation studies as `wipmj validate` and api.validate run them: the episodes, then their
figures and report files in the output directory. Arguments are checked by the callers."""

from __future__ import annotations

import sys
from pathlib import Path

from wipmj.output import write_json, write_text


def forget_cases(out: Path) -> None:
    """Remove the cases an earlier run saved for --resume (what --force means)."""
    for old in (Path(out) / "cases").glob("*.json"):
        old.unlink()


def validate(suite: str, out: Path, *, progress=sys.stderr, **options) -> dict:
    """validate.run_suite(suite, out, **options) (its workers draw the cases' figures), then gaps.png,
    report.json and report.md."""
    from wipmj.studies import validate as suites
    from wipmj.studies.plots import plot_gaps

    report = suites.run_suite(suite, out, progress=progress, **options)
    if report["figures"] != "none":
        plot_gaps(report, out / "gaps.png")
    _write(out, report, suites.markdown(report))
    return report


def claims(out: Path, *, progress=sys.stderr, **options) -> dict:
    """claims.run(out, **options) with its figures, report.json and report.md."""
    from wipmj.studies import claim_plots
    from wipmj.studies import claims as paper_claims

    report = paper_claims.run(out, progress=progress, draw=claim_plots.plot_all, **options)
    _write(out, report, paper_claims.markdown(report))
    return report


def _write(out: Path, report: dict, markdown: str) -> None:
    out.mkdir(parents=True, exist_ok=True)  # drawing no figure made nothing there yet
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown)
