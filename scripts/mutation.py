"""Mutation testing of the modules that carry the maths and the verdicts, with cosmic-ray
(docs/testing.md). Each module is mutated in a throw-away git worktree (the checkout is never
touched) and its mutants run against the tests that cover it; a mutant that survives those is run
once more against the README's whole default test run before it counts as a survivor.

    pip install cosmic-ray            # a development tool, not a dependency
    python scripts/mutation.py [--module NAME ...] [--jobs 2] [--out mutation.json]

Prints and writes (JSON) the score per module: killed / (mutants - equivalent), and the survivors
with their diffs. Operators: sign and operator swaps among + - * /, comparisons, unary minus and
not, number changes, and/or, True/False, break/continue, zero-iteration loops (the bitwise,
power and modulo swaps and the exception and decorator operators are left out: they mostly make
code that cannot run, or mutate what only numba reads).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
# module -> the default-run tests (in tests/) that exercise it (the README's command runs them all)
MODULES = {
    "wipmj/robot/mixer.py": ["test_mixer.py", "test_controllers.py", "test_analytic.py"],
    "wipmj/robot/motor.py": ["test_motor.py"],
    "wipmj/identify/fit.py": ["test_identify.py"],
    "wipmj/identify/mapping.py": ["test_identify.py"],
    "wipmj/identify/parameters.py": ["test_identify.py"],
    "wipmj/randomise.py": ["test_randomise.py", "test_sweep.py"],
    "wipmj/robot/modelcheck.py": ["test_analytic.py", "test_motor.py", "test_cli.py"],
    "wipmj/robot/estimator.py": ["test_estimator.py", "test_model.py", "test_closed_loop.py"],
    "wipmj/loop/metrics.py": ["test_metrics.py", "test_runner_memory.py", "test_closed_loop.py"],
    "wipmj/studies/compare.py": ["test_metrics.py", "test_validate.py"],
    "wipmj/studies/validate.py": ["test_criteria.py", "test_validate.py", "test_metrics.py"],
    "wipmj/studies/roa.py": ["test_roa.py"],
    "wipmj/studies/benchmark.py": ["test_benchmark.py"],
    "controllers/mpc.py": ["test_zoo.py"],
    "controllers/sliding_mode.py": ["test_zoo.py"],
    "controllers/pid_cascade.py": ["test_zoo.py"],
    "controllers/mrac.py": ["test_zoo.py"],
    "wipmj/studies/sweep.py": ["test_sweep.py"],
    "wipmj/logs/protowire.py": ["test_protowire.py", "test_viewer_schemas.py", "test_logging.py"],
    "wipmj/logs/mcapfile.py": ["test_mcapfile.py", "test_logging.py", "test_viewer_schemas.py"],
    "wipmj/logs/mcaplog.py": [
        "test_logging.py",
        "test_hostile_logs.py",
        "test_viewer_schemas.py",
        "test_disk_full.py",
        "test_foxglove_live.py",
    ],
    "wipmj/robot/sensors.py": ["test_sensors.py", "test_faults.py", "test_runner_memory.py"],
    "wipmj/robot/linear.py": ["test_linear.py", "test_controllers.py", "test_zoo.py"],
    "wipmj/loop/events.py": ["test_events.py", "test_logging.py"],
    "wipmj/logs/live.py": ["test_foxglove_live.py"],
    "wipmj/robot/faults.py": ["test_sensors.py", "test_rates.py", "test_faults.py", "test_runner_memory.py"],
    "wipmj/robot/analytic.py": ["test_analytic.py", "test_model.py", "test_controllers.py", "test_closed_loop.py"],
    "wipmj/robot/plants.py": ["test_closed_loop.py", "test_analytic.py", "test_faults.py", "test_engine.py"],
    "wipmj/loop/records.py": ["test_sensors.py", "test_engine.py", "test_gym.py"],
    "wipmj/loop/runner.py": ["test_rates.py", "test_runner_memory.py", "test_engine.py", "test_faults.py"],
    "wipmj/loop/engine.py": [
        "test_timeline.py",
        "test_sensors.py",
        "test_estimator.py",
        "test_rates.py",
        "test_closed_loop.py",
        "test_engine.py",
        "test_faults.py",
        "test_gym.py",
    ],
    "wipmj/loop/timeline.py": [
        "test_timeline.py",
        "test_sensors.py",
        "test_rates.py",
        "test_faults.py",
        "test_engine.py",
    ],
    "controllers/laws.py": ["test_controllers.py", "test_claims.py", "test_closed_loop.py"],
    "controllers/backstepping.py": ["test_controllers.py", "test_rates.py", "test_closed_loop.py", "test_batch.py"],
    "controllers/lqr.py": ["test_controllers.py", "test_closed_loop.py", "test_gym.py"],
    "wipmj/studies/claims.py": ["test_claims.py", "test_claims_criteria.py"],
    "wipmj/__init__.py": ["test_compiled_cache.py", "test_gym.py"],
}
# Functions that only draw (their output is a figure people look at, not a number a check reads).
PRESENTATION = {"wipmj/studies/sweep.py": ("robustness_map",)}
EXCLUDED_OPERATORS = [
    r"core/ReplaceBinaryOperator_.*_(FloorDiv|Mod|Pow|RShift|LShift|BitOr|BitAnd|BitXor)$",
    r"core/ReplaceBinaryOperator_(FloorDiv|Mod|Pow|RShift|LShift|BitOr|BitAnd|BitXor)_.*",
    r"core/ReplaceComparisonOperator_.*(Is|IsNot|In|NotIn)(_|$).*",
    r"core/ExceptionReplacer",
    r"core/RemoveDecorator",
    r"core/VariableInserter",
    r"core/VariableReplacer",
]


def _config(module: str, tests: list[str], timeout: float) -> str:
    command = f"{PY} -m pytest -x -q -p no:cacheprovider -m 'not slow' {' '.join(tests)}"
    excluded = ", ".join(json.dumps(e) for e in EXCLUDED_OPERATORS)
    return (
        f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {timeout}\nexcluded-modules = []\n'
        f'test-command = {json.dumps(command)}\n\n[cosmic-ray.distributor]\nname = "local"\n\n'
        f"[cosmic-ray.filters.operators-filter]\nexclude-operators = [{excluded}]\n"
    )


def _run(cmd: list[str], cwd: Path, timeout: float | None = None) -> subprocess.CompletedProcess:
    # The worktree's packages, not the checkout's; numba's cache (one directory per version of the
    # compiled sources: one per mutant of them) next to the worktree, removed with it.
    env = {**os.environ, "PYTHONPATH": str(cwd), "XDG_CACHE_HOME": str(cwd.parent / "cache")}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def _skip_presentation(session: Path, module: str) -> None:
    """Mark the mutants inside PRESENTATION's functions skipped (before any sampling)."""
    import sqlite3

    names = PRESENTATION.get(module, ())
    with sqlite3.connect(session) as db:
        for (job_id,) in db.execute(
            f"SELECT job_id FROM mutation_specs WHERE definition_name IN ({','.join('?' * len(names))}) "
            "AND job_id NOT IN (SELECT job_id FROM work_results)",
            names,
        ).fetchall():
            db.execute(
                "INSERT INTO work_results (job_id, worker_outcome, output, test_outcome, diff) VALUES (?, ?, ?, ?, ?)",
                (job_id, "SKIPPED", "presentation", None, ""),
            )


def _sample(session: Path, cfg: Path, tree: Path, max_mutants: int | None, seed: int = 0) -> None:
    """Keep a random sample of max_mutants of the session's pending mutants (the rest are marked
    skipped), so a large module is measured in bounded time; None keeps them all."""
    if not max_mutants:
        return
    import random
    import sqlite3

    with sqlite3.connect(session) as db:
        pending = [
            r[0]
            for r in db.execute("SELECT job_id FROM work_items WHERE job_id NOT IN (SELECT job_id FROM work_results)")
        ]
        drop = set(pending) - set(random.Random(seed).sample(pending, min(max_mutants, len(pending))))
        for job_id in drop:
            db.execute(
                "INSERT INTO work_results (job_id, worker_outcome, output, test_outcome, diff) VALUES (?, ?, ?, ?, ?)",
                (job_id, "SKIPPED", "sampled out", None, ""),
            )


@contextlib.contextmanager
def _worktree(rev: str, prefix: str):
    """(work directory, a throw-away git worktree of rev inside it); both removed afterwards."""
    work = Path(tempfile.mkdtemp(prefix=prefix))
    tree = work / "tree"
    subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT, check=True, capture_output=True)
    try:
        yield work, tree
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
        shutil.rmtree(work, ignore_errors=True)


def _covering_tests(tree: Path, module: str) -> list[str]:
    """MODULES' tests of a module that exist in the tree (an older commit may lack a newer one)."""
    return [f"tests/{t}" for t in MODULES[module] if (tree / "tests" / t).exists()]


def mutate(module: str, rev: str, timeout: float, max_mutants: int | None = None, confirm: bool = True) -> dict:
    """Run one module's mutants in its own worktree of commit rev; the result dict for the JSON report."""
    with _worktree(rev, "wipmj-mutation-") as (work, tree):
        cfg, session = work / "config.toml", work / "session.sqlite"
        tests = _covering_tests(tree, module)
        cfg.write_text(_config(module, tests, timeout))
        t0 = time.time()
        for cmd in (["cosmic-ray", "init", str(cfg), str(session)], ["cr-filter-operators", str(session), str(cfg)]):
            r = _run([str(Path(PY).parent / cmd[0]), *cmd[1:]], tree)
            if r.returncode != 0:
                return {"module": module, "error": r.stderr.strip()[-500:]}
        _skip_presentation(session, module)
        _sample(session, cfg, tree, max_mutants)
        r = _run([str(Path(PY).parent / "cosmic-ray"), "exec", str(cfg), str(session)], tree)
        if r.returncode != 0:
            return {"module": module, "error": r.stderr.strip()[-500:]}
        dump = _run([str(Path(PY).parent / "cosmic-ray"), "dump", str(session)], tree).stdout
        jobs = [json.loads(line) for line in dump.splitlines() if line.strip()]
        survivors, killed, skipped = [], 0, 0
        for job, result in jobs:
            if result is None or result.get("worker_outcome") == "skipped":
                skipped += 1
                continue
            if result.get("test_outcome") == "killed" or result.get("worker_outcome") == "abnormal":
                killed += 1
                continue
            survivors.append({"diff": result.get("diff", ""), "job_id": job["job_id"]})
        confirmed = [s for s in survivors if not (confirm and _killed_by(tree, s, work, []))]
        killed += len(survivors) - len(confirmed)
        total = killed + len(confirmed)
        return {
            "module": module,
            "commit": rev,
            "tests": tests,
            "confirmed_by_full_run": confirm,
            "mutants": total,
            "killed": killed,
            "survived": len(confirmed),
            "score": killed / total if total else None,
            "skipped": skipped,
            "minutes": (time.time() - t0) / 60,
            "survivors": [s["diff"] for s in confirmed],
        }


def _patch(diff: str) -> str:
    """A cosmic-ray diff as git apply takes it: its last line ends with a newline (without one, git
    calls the patch corrupt, and until 2026-12-15 every confirmation silently applied nothing)."""
    return diff if diff.endswith("\n") else diff + "\n"


def _killed_by(tree: Path, survivor: dict, work: Path, tests: list[str]) -> bool:
    """Apply a surviving mutant and run the given tests on it (none: the whole default run)."""
    patch = work / "survivor.diff"
    patch.write_text(_patch(survivor["diff"]))
    if subprocess.run(["git", "apply", str(patch)], cwd=tree, capture_output=True).returncode != 0:
        raise RuntimeError(f"a survivor's patch does not apply:\n{survivor['diff']}")  # never count it silently
    try:
        r = _run([PY, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests], tree, timeout=900)
        return r.returncode != 0
    except subprocess.TimeoutExpired:
        return True
    finally:
        subprocess.run(["git", "checkout", "--", "."], cwd=tree, capture_output=True)


def recheck(results_path: Path, rev: str) -> list[dict]:
    """Apply each survivor of an earlier run (its JSON) to a worktree of rev and run the module's
    covering tests on it (a part of the default run, so a kill counts): which of them the tests
    added since then kill."""
    out = []
    with _worktree(rev, "wipmj-recheck-") as (work, tree):
        for r in json.loads(results_path.read_text()):
            tests = _covering_tests(tree, r["module"])
            for diff in r.get("survivors", []):
                applies = subprocess.run(["git", "apply", "--check", "-"], cwd=tree, input=_patch(diff), text=True,
                                         capture_output=True).returncode == 0  # fmt: skip
                killed = applies and _killed_by(tree, {"diff": diff}, work, tests)
                out.append({"module": r["module"], "diff": diff, "applies": applies, "killed_now": killed})
                print(f"{r['module']:24s} {'killed' if killed else 'survives' if applies else 'no longer applies'}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--module", action="append", choices=sorted(MODULES), help="module to mutate (repeatable)")
    parser.add_argument("--jobs", type=int, default=2, help="modules mutated in parallel")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant's test run")
    parser.add_argument(
        "--max-mutants", type=int, help="a random sample of this many mutants per module (default: all)"
    )
    parser.add_argument("--rev", default="HEAD", help="the commit to mutate (default: HEAD when the run starts)")
    parser.add_argument(
        "--no-confirm",
        action="store_true",
        help="count the covering tests' survivors as survivors without the whole default run (a lower bound)",
    )
    parser.add_argument(
        "--recheck", metavar="JSON", help="run each survivor of an earlier run's JSON against rev's tests, and stop"
    )
    parser.add_argument("--out", default="mutation.json")
    args = parser.parse_args()
    modules = args.module or sorted(MODULES)
    git = ["git", "rev-parse", args.rev]
    rev = subprocess.run(git, cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()
    if args.recheck:
        Path(args.out).write_text(json.dumps(recheck(Path(args.recheck), rev), indent=2) + "\n")
        print(f"wrote {args.out}")
        return
    results = []
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        for r in pool.map(lambda m: mutate(m, rev, args.timeout, args.max_mutants, not args.no_confirm), modules):
            results.append(r)
            Path(args.out).write_text(json.dumps(results, indent=2) + "\n")  # as each module finishes
    for r in results:
        if "error" in r:
            print(f"{r['module']:24s} error: {r['error']}")
        else:
            print(f"{r['module']:24s} {r['killed']:4d}/{r['mutants']:<4d} killed ({100 * (r['score'] or 0):.0f} %), "
                  f"{r['survived']} survived, {r['minutes']:.1f} min")  # fmt: skip
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
