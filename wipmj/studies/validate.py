"""``wipmj validate``: scenario x controller cases, each on MuJoCo and both analytic plants,
checked against the criteria of docs/validation.md, with a report people can read."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import math
import re
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

import wipmj
from wipmj import scenario
from wipmj.logs.mcaplog import git_commit
from wipmj.loop import metrics
from wipmj.output import file_safe, to_json, write_text
from wipmj.progress import bar
from wipmj.robot.model import DEFAULT_MODEL
from wipmj.robot.plants import PLANTS
from wipmj.scenario import BUILTIN_DIR, SLIP_FRICTION
from wipmj.studies import FIGURES, compare, provenance, workers


def split_case(key: str) -> tuple[str, str | None]:
    """A suite's scenario key, SCENARIO or SCENARIO@ROBOT (a published robot's preset): (scenario, robot)."""
    name, _, robot = key.partition("@")
    return name, robot or None


def case_model(key: str, model: str | None) -> str | None:
    """The MJCF file a case runs on: its robot preset's, or the suite's model (--model)."""
    from wipmj.robot import robots

    robot = split_case(key)[1]
    return str(robots.path(robot)) if robot else model


def case_plants(sc) -> tuple[str, ...]:
    """The plants a scenario runs on: all three, or MuJoCo alone on an inclined floor (the analytic
    models' floor is flat: docs/model.md)."""
    return ("mujoco",) if sc.shaped_floor else PLANTS


def builtin_path(name: str) -> Path | None:
    """The TOML file of a built-in scenario (None for a user's file path)."""
    name = split_case(name)[0]
    path = BUILTIN_DIR / f"{name}.toml"
    return path if path.exists() else (Path(name) if Path(name).exists() else None)


def load_scenario(name: str):
    """The Scenario of a case (built-in name or TOML path)."""
    from wipmj import scenario

    return scenario.load(split_case(name)[0])


def scenario_seed(name: str) -> int:
    """The scenario's [run] seed."""
    return load_scenario(name).run["seed"]


CONTROLLERS_DEFAULT = ("backstepping", "backstepping-weighted", "backstepping-fixed", "lqr")
REALISM_LAWS = ("backstepping", "backstepping-speed", "lqr")
SUITES = {
    "default": {s: CONTROLLERS_DEFAULT for s in ("paper", "payload", "push", "noisy-sensors", "low-friction")},
    "ci": {"paper": ("backstepping", "lqr"), "payload": ("backstepping", "lqr")},
    "paper": {"paper": ("backstepping", "backstepping-weighted")},  # the paper's law and ours
    # A real robot's physics, feature by feature (README, "Which claims survive a real robot"): the
    # baseline, sensor and actuator latency, a slope, rough ground, and the published robots with
    # their motors (SCENARIO@ROBOT: models/robots/ROBOT.xml).
    "realism": {
        s: REALISM_LAWS
        for s in (
            "paper",
            "backlash",
            "sensor-latency",
            "actuator-delay",
            "slope",
            "ramp",
            "rough",
            "paper@nxtway-gs",
            "nudge@nxtway-gs",
            "paper@upkie",
            "paper@segway-rmp220",
        )
    },  # fmt: skip
}

# Criteria (docs/validation.md gives the reasoning for each number).
FULL_GAP_LIMITS = {
    "rms_alpha_deg": 0.01,
    "rms_theta_rad": 2e-4,
    "rms_v_m_s": 0.02,
    "rms_tau_l_nm": 0.02,
    "rms_tau_r_nm": 0.02,
}
SETTLE_WINDOW_S = 2.0
MAX_RETRIES = 3  # fresh pools after a worker died, before validate gives up (finished episodes are saved)


class ValidateError(ValueError):
    """A suite that could not be completed (workers kept dying)."""


@dataclasses.dataclass
class Check:
    name: str
    passed: bool
    detail: str
    row: str  # the plant row of the table this check belongs to


def settled_at_end(ep, window_s: float = SETTLE_WINDOW_S) -> bool:
    """|alpha| < 0.5 deg and |theta - theta_d| < 0.01 rad over the final window."""
    if ep.status != "ok":
        return False
    return bool(np.all(metrics.within_tolerance(ep)[ep.t >= ep.t_end_s - window_s]))


def closed_loop_checks(checks, plant: str, ep, m: dict) -> list[Check]:
    """What the scenario asks of the controller on one plant (scenario.Checks)."""
    out = [
        Check(
            f"{plant}: balances",
            m["status"] == "ok",
            m["status"] + (f" at {m['t_end_s']:.2f} s" if m["status"] != "ok" else ""),
            plant,
        )
    ]
    if checks.converge:
        t_c = m["t_converge_s"]
        out.append(
            Check(
                f"{plant}: converged by {metrics.CONVERGE_BY_S:.0f} s",
                m["converged"],
                f"t_converge {t_c:.2f} s" if t_c is not None else "never",
                plant,
            )
        )
        out.append(
            Check(
                f"{plant}: within motor limit",
                m["saturation_fraction"] == 0.0,
                f"saturated {100 * m['saturation_fraction']:.1f} % of steps",
                plant,
            )
        )
    if checks.settle:
        out.append(
            Check(
                f"{plant}: settled in the last {SETTLE_WINDOW_S:.0f} s",
                settled_at_end(ep),
                f"final |alpha| {abs(math.degrees(ep.truth[-1, 2])) if ep.n else float('nan'):.3f} deg",
                plant,
            )
        )
    if checks.rms_tilt_deg is not None:
        last = ep.t >= ep.t_end_s - 5.0
        rms = float(np.sqrt(np.mean(np.degrees(ep.truth[last, 2]) ** 2))) if ep.n else float("nan")
        out.append(
            Check(
                f"{plant}: RMS tilt over the last 5 s <= {checks.rms_tilt_deg:g} deg",
                m["status"] == "ok" and rms <= checks.rms_tilt_deg,
                f"{rms:.3f} deg",
                plant,
            )
        )
    return out


def gap_checks(checks, gap_full: dict, gap_paper: dict) -> list[Check]:
    """Is the full model faithful to physics, and does the paper model miss more?"""
    if checks.rolling:
        bad = [
            f"{k} {gap_full.get(k, float('nan')):.3g} > {v:g}"
            for k, v in FULL_GAP_LIMITS.items()
            if not gap_full.get(k, math.inf) <= v
        ]
        div = gap_full.get("divergence_time_s")
        out = [
            Check(
                "full model follows physics",
                not bad and div is None,
                "; ".join(bad)
                or (
                    f"diverged at {div:.2f} s"
                    if div is not None
                    else f"RMS alpha {gap_full['rms_alpha_deg']:.4f} deg, "
                    f"theta {gap_full['rms_theta_rad']:.1e} rad, v {gap_full['rms_v_m_s']:.4f} m/s"
                ),
                "full",
            )
        ]
        # Which model is closer only means something where both assume what physics does (rolling).
        out.append(
            Check(
                "paper model departs more than the full model",
                gap_paper.get("rms_alpha_deg", 0) > gap_full.get("rms_alpha_deg", math.inf),
                f"RMS alpha gap paper {gap_paper.get('rms_alpha_deg', float('nan')):.3f} deg vs full "
                f"{gap_full.get('rms_alpha_deg', float('nan')):.4f} deg",
                "paper",
            )
        )
    else:  # the wheels slip: the no-slip model must be seen to break
        div = gap_full.get("divergence_time_s")
        out = [
            Check(
                "physics departs from the no-slip model (wheels slip)",
                div is not None,
                f"diverged at {div:.2f} s" if div is not None else "no divergence",
                "full",
            )
        ]
    return out


def run_case(task: dict) -> dict:
    """Worker: one case, its episodes on each plant one after the other; then its checks and gaps,
    its figure (task["figures"]), and the case saved for --resume. Only the case's entry (summaries,
    checks, gaps: no arrays) goes back to the parent, so the parent's memory does not grow with the suite."""
    from wipmj import assembly, scenario
    from wipmj.loop.runner import run_episode

    sc = load_scenario(task["scenario"])
    if task.get("duration_s"):
        sc = scenario.replace_duration(sc, task["duration_s"])
    runs, figure_context = {}, {}
    for p, mcap in task["mcap"].items():
        try:
            plant, ctrl = assembly.build(p, task["model"], task["controller"], sc)
            if p == "mujoco":  # the limit and true values as built (a payload scales the plant's params later)
                figure_context = assembly.figure_context(plant, ctrl)
            sinks = assembly.episode_sinks(task["model"], plant, ctrl, sc, mcap_path=mcap, log_rate=task["log_rate"])
            ep = run_episode(plant, ctrl, sc, sinks=sinks, engine=task.get("engine", "auto"))
            summary = metrics.summarize(ep)
            for sink in sinks:
                sink.close(summary)
            runs[p] = {"episode": ep, "summary": summary, "error": None}
        except Exception as exc:  # a crashing plant is reported, the case's others and the suite still run
            runs[p] = {"episode": None, "summary": None, "error": f"{type(exc).__name__}: {exc}"}
        runs[p]["mcap"] = Path(mcap).name
    entry = case_entry(task["scenario"], task["controller"], runs)
    if task["figures"] == "all" or (task["figures"] == "failed" and not entry["passed"]):
        from wipmj.studies import plots  # matplotlib: imported by a worker only when it draws (~0.8 s)

        episodes = [(p, r["episode"]) for p, r in runs.items() if r["episode"] is not None]
        if episodes:
            path = Path(task["figure"])
            plots.plot_episodes([e for _, e in episodes], [p for p, _ in episodes], path,
                                title=f"{entry['name']}: MuJoCo vs analytic plants", **figure_context)  # fmt: skip
            entry["figure"] = f"figures/{path.name}"
    if all(r["episode"] is None or r["episode"].status != "interrupted" for r in runs.values()):
        # an interrupted episode is not finished: --resume runs its case again
        # plain JSON keeps a NaN as NaN: a resumed case is the case as it was computed
        write_text(Path(task["saved"]), to_json({"identity": task["identity"], "case": entry}))
    return {"task": task, "case": entry}


def load_case(path: Path) -> tuple[dict, dict | None] | None:
    """(case entry, identity) saved by run_case, or None if the file is missing or damaged."""
    try:
        saved = json.loads(path.read_text())
        return saved["case"], saved["identity"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def controller_label(spec: str) -> str:
    """How a controller appears in case names and reports: a built-in's name, or a plugin's file
    name (or module) and NAME, e.g. pd_balancer.py:PDBalancer."""
    target, sep, name = spec.rpartition(":")
    return f"{Path(target).name}:{name}" if sep else spec


def plan(suite: str, cases: list[str] | None, controllers: list[str] | None = None) -> list[tuple[str, str]]:
    """The (scenario, controller spec) cases of a suite, each scenario with the suite's controllers
    or the given ones, optionally filtered by 'scenario/controller' names (controller_label)."""
    all_cases = [(s, c) for s, ctrls in SUITES[suite].items() for c in (controllers or ctrls)]
    if not cases:
        return all_cases
    names = {f"{s}/{controller_label(c)}": (s, c) for s, c in all_cases}
    return [names[c] for c in cases]


def case_names(suite: str, controllers: list[str] | None = None) -> list[str]:
    """Names 'scenario/controller' in a suite."""
    return [f"{s}/{controller_label(c)}" for s, c in plan(suite, None, controllers)]


def _stem(scenario_name: str, controller: str, plant: str) -> str:
    """File name stem of an episode's log (a plugin spec holds / and :)."""
    label = re.sub(r"[^A-Za-z0-9_.-]", "_", controller_label(controller))
    return f"{scenario_name}__{label}__{plant}"


def _case_stem(scenario_name: str, controller: str) -> str:
    """File name stem of a case's saved result and figure (a plugin spec holds / and :)."""
    return file_safe(f"{scenario_name}__{controller_label(controller)}")


def run_suite(
    suite: str,
    out_dir: Path,
    model: str | None,
    jobs: int,
    cases: list[str] | None = None,
    log_rate: float | None = 100.0,
    duration_s: float | None = None,
    progress=sys.stderr,
    resume: bool = False,
    engine: str = "auto",
    controllers: list[str] | None = None,
    figures: str = "failed",
) -> dict:
    """Run every case of the suite (in parallel, a case's plants in one worker), then build the report.

    Each finished case is saved to out_dir/cases/ as it completes; with resume=True the saved ones
    are loaded instead of run again. figures: which cases get a figure in out_dir/figures (FIGURES).
    """
    if figures not in FIGURES:
        raise ValueError(f"figures {figures!r}: expected one of {', '.join(FIGURES)}")
    logs, saved, drawn = out_dir / "logs", out_dir / "cases", out_dir / "figures"
    for d in (logs, saved, drawn):
        d.mkdir(parents=True, exist_ok=True)
    tasks = []
    for scenario_name, controller in plan(suite, cases, controllers):
        sc = load_scenario(scenario_name)
        text = (scenario.replace_duration(sc, duration_s) if duration_s else sc).source_text
        its_model = case_model(scenario_name, model)
        stem = _case_stem(scenario_name, controller)
        tasks.append(
            {
                "scenario": scenario_name,
                "controller": controller,
                "model": its_model,
                "mcap": {p: str(logs / f"{_stem(scenario_name, controller, p)}.mcap") for p in case_plants(sc)},
                "saved": str(saved / f"{stem}.json"),
                "figure": str(drawn / f"{stem}.png"),
                "figures": figures,
                "log_rate": log_rate,
                "duration_s": duration_s,
                "engine": engine,
                "identity": provenance.run_identity(
                    text, its_model, controller, plants=list(case_plants(sc)), log_rate_hz=log_rate
                ),  # fmt: skip
            }
        )
    results, todo = {}, []
    for t in tasks:
        old = load_case(Path(t["saved"])) if resume else None
        if old is not None and (differ := provenance.differences(old[1], t["identity"])):
            raise ValidateError(
                f"--resume: {Path(t['saved']).name} was run with another {', '.join(differ)} than this command; "
                "rerun the same command, or pass --force to start again"
            )
        if old is None:
            todo.append(t)
        else:
            results[(t["scenario"], t["controller"])] = old[0]
    start = time.time()
    shown = bar(len(todo), f"validate {suite} (cases)", enabled=progress is not None and progress is not False)
    pending, attempt = list(todo), 0
    with shown:
        while pending:
            lost = []
            with workers.pool(workers.cap(jobs, len(pending))) as pool:
                futures = {pool.submit(run_case, t): t for t in pending}
                if figures != "none":  # gaps.png's matplotlib (~0.8 s): imported while the workers run, forked
                    import wipmj.studies.plots  # noqa: F401
                for fut in workers.completed(futures):
                    try:
                        r = fut.result()
                    except concurrent.futures.process.BrokenProcessPool:
                        lost.append(futures[fut])  # its worker died: run the case again
                        continue
                    t, entry = r["task"], r["case"]
                    results[(t["scenario"], t["controller"])] = entry
                    verdict = "ERROR" if entry["error"] else ("pass" if entry["passed"] else "FAIL")
                    shown.set_postfix_str(f"{entry['name']}: {verdict}")
                    shown.update(1)
            pending = lost
            if pending:
                attempt += 1
                if attempt > MAX_RETRIES:
                    raise ValidateError(f"a worker died {attempt} times; {len(pending)} cases unfinished (--resume)")
                print(
                    f"wipmj validate: a worker process died; running {len(pending)} unfinished cases again on a "
                    f"fresh pool (retry {attempt}/{MAX_RETRIES})",
                    file=sys.stderr,
                )
    ordered = [results[c] for c in plan(suite, cases, controllers)]
    report = build_report(suite, ordered, model, time.time() - start)
    report["resumed_cases"] = len(tasks) - len(todo)
    report["figures"] = figures
    return report


def case_entry(scenario_name: str, controller: str, runs: dict) -> dict:
    """A case's part of the report from its episodes on each plant, runs[plant] = {"episode",
    "summary", "error", "mcap"}: every plant's summary, the checks, the gaps to physics; 'passed'
    when every check passed."""
    entry = {
        "name": f"{scenario_name}/{controller_label(controller)}",
        "scenario": scenario_name,
        "controller": controller,
        "plants": {p: {**(r["summary"] or {}), "mcap": r["mcap"]} for p, r in runs.items()},
        "checks": [],
        "gaps": {},
        "error": None,
    }
    if errors := [f"{p}: {r['error']}" for p, r in runs.items() if r["error"]]:
        entry["error"] = "; ".join(errors)
        entry["checks"].append(dataclasses.asdict(Check("runs without error", False, entry["error"], "mujoco")))
    else:
        implied = load_scenario(scenario_name).checks
        checks = []
        for p, r in runs.items():
            checks += closed_loop_checks(implied, p, r["episode"], r["summary"])
        if "full" in runs:  # the analytic plants ran (not on an inclined floor)
            physics = runs["mujoco"]["episode"]
            entry["gaps"] = {v: compare.gap(physics, runs[v]["episode"]) for v in ("full", "paper")}
            checks += gap_checks(implied, entry["gaps"]["full"], entry["gaps"]["paper"])
        entry["checks"] = [{**dataclasses.asdict(c), "passed": bool(c.passed)} for c in checks]
    entry["passed"] = all(c["passed"] for c in entry["checks"])
    return entry


def build_report(suite, entries, model, elapsed_s) -> dict:
    """The report of the suite's cases (case_entry each, in the suite's order), with how to rerun each;
    'passed' when every case passed."""
    report_cases = [dict(e) for e in entries]
    model_path = Path(model) if model else DEFAULT_MODEL
    model_sha = hashlib.sha256(model_path.read_bytes()).hexdigest()
    for case in report_cases:
        sc_path = builtin_path(case["scenario"])
        name, robot = split_case(case["scenario"])
        where = f" --robot {robot}" if robot else (f" --model {model}" if model else "")
        its_model = case_model(case["scenario"], model)
        case["rerun"] = {
            "commands": [
                f"wipmj run {name} --plant {p} --controller {case['controller']}{where}" for p in case["plants"]
            ],
            "scenario_sha256": hashlib.sha256(sc_path.read_bytes()).hexdigest() if sc_path else None,
            "model_sha256": hashlib.sha256(Path(its_model).read_bytes()).hexdigest() if its_model else model_sha,
            "seed": scenario_seed(case["scenario"]),
        }
    return {
        "schema": "wipmj.validate/1",
        "suite": suite,
        "model": model or "models/wip.xml",
        "model_sha256": model_sha,
        "passed": all(c["passed"] for c in report_cases),
        "n_cases": len(report_cases),
        "n_failed": sum(not c["passed"] for c in report_cases),
        "elapsed_s": elapsed_s,
        "versions": {"wipmj": wipmj.__version__, "mujoco": mujoco.__version__, "git_commit": git_commit()},
        "criteria": {
            "full_gap_limits": FULL_GAP_LIMITS,
            "divergence_bounds": compare.DIVERGENCE_BOUNDS,
            "tilt_tol_deg": metrics.TILT_TOL_DEG,
            "heading_tol_rad": metrics.HEADING_TOL_RAD,
            "converge_by_s": metrics.CONVERGE_BY_S,
            "settle_window_s": SETTLE_WINDOW_S,
            "slip_friction": SLIP_FRICTION,
        },
        "cases": report_cases,
    }


def _fmt(v, spec=".2f", none="-"):
    return none if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


# What each column of table() holds, with its unit: under the table in the terminal and in report.md.
COLUMNS = (
    ("case", "", "scenario/controller"),
    ("plant", "", "mujoco (contact physics), full (our rigid-body model) or paper (the paper's model)"),
    ("status", "", "how the episode ended: ok, fell, diverged, error or interrupted"),
    ("conv", "", f"converged: within |alpha| < {metrics.TILT_TOL_DEG:g} deg and |theta - theta_d| < "
     f"{metrics.HEADING_TOL_RAD:g} rad from t_conv <= {metrics.CONVERGE_BY_S:g} s to the end"),
    ("t_conv", "s", "time from which it stays within the tolerances"),
    ("max_a", "deg", "largest |tilt alpha|"),
    ("rms_a10", "deg", "RMS tilt alpha after t = 10 s"),
    ("rms_h10", "rad", "RMS heading error theta - theta_d after t = 10 s"),
    ("peak_tau", "N m", "largest |wheel torque|"),
    ("sat%", "%", "steps with a wheel at its torque limit (or held below the command by its motor)"),
    ("gap_a_rms", "deg", "RMS tilt gap, MuJoCo minus this plant, over the episode"),
    ("gap_v_rms", "m/s", "RMS forward-speed gap, MuJoCo minus this plant"),
    ("diverge", "s", "first time a gap exceeds its bound ({alpha_deg:g} deg in alpha, {theta_rad:g} rad in theta, "
     "{v_m_s:g} m/s in v; '-': never)".format(**compare.DIVERGENCE_BOUNDS)),
    ("result", "", "pass / FAIL of this row's checks (ERROR: an episode raised)"),
)  # fmt: skip


def legend(markdown: bool = False) -> str:
    """The columns of table() with their units, as text lines or a Markdown list."""
    rows = [(name, f" [{unit}]" if unit else "", meaning) for name, unit, meaning in COLUMNS]
    if markdown:
        return "\n".join(f"- `{name}`{unit}: {meaning}" for name, unit, meaning in rows)
    width = max(len(name) + len(unit) for name, unit, _ in rows)
    return "\n".join(f"  {name + unit:{width}s}  {meaning}" for name, unit, meaning in rows)


def table(report: dict, with_legend: bool = True) -> str:
    """One row per case and plant: the figures and the analytic-vs-physics gap, with pass/fail, then
    (with_legend) what each column holds and its unit; the verdict's line last."""
    head = (
        f"{'case':40s} {'plant':7s} {'status':9s} {'conv':4s} {'t_conv':>6s} {'max_a':>6s} {'rms_a10':>7s} "
        f"{'rms_h10':>8s} {'peak_tau':>8s} {'sat%':>5s} {'gap_a_rms':>9s} {'gap_v_rms':>9s} {'diverge':>7s}  result"
    )
    lines = [head, "-" * len(head)]
    for case in report["cases"]:
        for p in case["plants"]:
            m = case["plants"].get(p) or {}
            g = case["gaps"].get(p, {}) if p != "mujoco" else {}
            own = [c for c in case["checks"] if c["row"] == p]
            result = "ERROR" if case["error"] else ("pass" if all(c["passed"] for c in own) else "FAIL")
            lines.append(
                f"{case['name']:40s} {p:7s} {m.get('status', '-'):9s} {('yes' if m.get('converged') else 'no'):4s} "
                f"{_fmt(m.get('t_converge_s')):>6s} {_fmt(m.get('max_abs_tilt_deg')):>6s} "
                f"{_fmt(m.get('rms_tilt_deg_after_10s'), '.3f'):>7s} "
                f"{_fmt(m.get('rms_heading_err_rad_after_10s'), '.1e'):>8s} "
                f"{_fmt(m.get('peak_wheel_torque_nm')):>8s} "
                f"{_fmt(100 * m.get('saturation_fraction', float('nan')), '.1f'):>5s} "
                f"{_fmt(g.get('rms_alpha_deg'), '.4f'):>9s} {_fmt(g.get('rms_v_m_s'), '.4f'):>9s} "
                f"{_fmt(g.get('divergence_time_s')):>7s}  {result}"
            )
    if with_legend:
        lines += ["-" * len(head), "columns:", legend()]
    lines.append(
        f"{report['n_cases'] - report['n_failed']}/{report['n_cases']} cases passed "
        f"({report['elapsed_s']:.0f} s); gap = MuJoCo minus analytic plant, RMS over the episode"
    )
    return "\n".join(lines)


def by_controller(report: dict) -> str:
    """The controllers side by side, one column each: per scenario and plant, the result of its
    checks, the convergence time [s] and the peak wheel torque [N m]; "" for a single controller."""
    controllers = list(dict.fromkeys(controller_label(c["controller"]) for c in report["cases"]))
    if len(controllers) < 2:
        return ""
    cells: dict[tuple[str, str], dict[str, str]] = {}
    for case in report["cases"]:
        label = controller_label(case["controller"])
        for p in case["plants"]:
            m = case["plants"].get(p) or {}
            own = [c for c in case["checks"] if c["row"] == p]
            result = "ERROR" if case["error"] else ("pass" if all(c["passed"] for c in own) else "FAIL")
            cell = f"{result} {_fmt(m.get('t_converge_s'))} {_fmt(m.get('peak_wheel_torque_nm'), '.1f')}"
            cells.setdefault((case["scenario"], p), {})[label] = cell
    width = max(20, *(len(c) + 2 for c in controllers))
    head = f"{'scenario':20s} {'plant':7s} " + "".join(f"{c:{width}s}" for c in controllers).rstrip()
    lines = ["controllers side by side: result, t_conv [s], peak |tau| [N m]", head, "-" * len(head)]
    for (scenario_name, p), row in cells.items():
        lines.append(
            (f"{scenario_name:20s} {p:7s} " + "".join(f"{row.get(c, '-'):{width}s}" for c in controllers)).rstrip()
        )
    return "\n".join(lines)


def failed_checks(report: dict) -> list[tuple[str, str]]:
    """(case, "check: detail") of every failed check, and the reason of every episode that ended in an
    error (the controller's exception, with its file and line)."""
    out = [(c["name"], f"{k['name']}: {k['detail']}") for c in report["cases"] for k in c["checks"] if not k["passed"]]
    for c in report["cases"]:
        out += [(c["name"], f"{plant}: {p['error']}") for plant, p in c["plants"].items() if p.get("error")]
    return out


def markdown(report: dict) -> str:
    """report.md: the table and every failed check with its reason."""
    out = [
        f"# wipmj validate — suite `{report['suite']}`",
        "",
        f"Model: `{report['model']}`; {report['n_cases'] - report['n_failed']}/{report['n_cases']} cases passed; "
        f"wipmj {report['versions']['wipmj']}, mujoco {report['versions']['mujoco']}, "
        f"commit {report['versions']['git_commit'] or 'unknown'}.",
        "",
        "Criteria and their reasoning: docs/validation.md.",
        "",
        *(["![gaps](gaps.png)", ""] if report.get("figures") != "none" else []),
        "```",
        table(report, with_legend=False),
        "```",
        "",
        "Columns:",
        "",
        legend(markdown=True),
        "",
    ]
    side_by_side = by_controller(report)
    if side_by_side:
        out += ["```", side_by_side, "```", ""]
    failed = failed_checks(report)
    out.append("## Failed checks" if failed else "## Failed checks\n\nNone.")
    out += [f"- **{name}** — {what}" for name, what in failed]
    out += ["", "## Figures", "", FIGURES_SHOWN[report.get("figures", "failed")], ""]
    out += [f"- {c['name']}: ![{c['name']}]({c['figure']})" for c in report["cases"] if c.get("figure")]
    return "\n".join(out) + "\n"


FIGURES_SHOWN = {
    "none": "None drawn (--figures none).",
    "failed": "The failed cases' (--figures all draws every case's).",
    "all": "Every case's.",
}
