"""``wipmj benchmark``: controllers side by side on one robot, per plant (docs/benchmark.md).

For each controller and plant:
- performance, on the paper scenario (the one condition the built-ins' gains were chosen on):
  t_converge, ISE of tilt and heading, control energy, peak wheel torque, and the wall time per
  physics step (compiled engine, after a warm-up; physics included);
- region of attraction (roa.py: the largest tilt recovered from rest, the area of the
  (alpha0, alpha_dot0) slice as a share of its search box);
- robustness, on conditions never used to choose any gain: `episodes` seeded draws of body mass and
  CoM height each within +-30 % of the model's, and a forward or backward push of up to 100 N for
  0.1 s at 2-6 s, on the paper scenario for 12 s; the controller is built from the nominal model (it
  does not know the error). Recovered as in roa.recovered; the share with its 95 % Wilson interval.
Every controller gets the same draws (draw i is seeded by (seed, i)).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

ROBUST_DURATION_S = 12.0
PARAMETER_ERROR = 0.3  # mass and CoM height factors in [1 - e, 1 + e]
PUSH_N = 100.0  # |force| at the body CoM up to this [N] ...
PUSH_S = 0.1  # ... for this long [s] ...
PUSH_T = (2.0, 6.0)  # ... starting in this window [s]


def draw(seed: int, i: int) -> dict:
    """Draw i of the robustness sweep (the same for every controller and plant)."""
    rng = np.random.default_rng([seed, i])
    e = PARAMETER_ERROR
    return {
        "mass_factor": float(rng.uniform(1 - e, 1 + e)),
        "com_factor": float(rng.uniform(1 - e, 1 + e)),
        "push_n": float(rng.uniform(-PUSH_N, PUSH_N)),
        "push_t_s": float(rng.uniform(*PUSH_T)),
    }


def robust_scenario(d: dict, paper_text: str | None = None):
    """The paper scenario (its TOML text, read if not given) for ROBUST_DURATION_S with draw d's push."""
    from wipmj import scenario
    from wipmj.studies.validate import builtin_path

    text = builtin_path("paper").read_text() if paper_text is None else paper_text
    text += f"\n[push]\nt_s = {d['push_t_s']!r}\nduration_s = {PUSH_S!r}\nforce_n = {d['push_n']!r}\n"
    return scenario.replace_duration(scenario.parse(text, "paper+push"), ROBUST_DURATION_S)


def _integrals(ep) -> dict:
    """ISE of tilt [rad^2 s] and heading [rad^2 s], control energy [N^2 m^2 s] (rectangle rule over the steps)."""
    dt = float(ep.t[1] - ep.t[0]) if ep.n > 1 else 0.0
    heading = ep.truth[:, 0] - ep.reference[:, 0]
    return {
        "ise_tilt": float(np.sum(ep.truth[:, 2] ** 2) * dt),
        "ise_heading": float(np.sum(heading**2) * dt),
        "energy": float(np.sum(ep.tau_wheels**2) * dt),
    }


def performance_task(task: dict) -> dict:
    """Worker: the paper scenario on one plant; a short warm-up first, so the timing is not a compile."""
    from wipmj import assembly, scenario
    from wipmj.loop import metrics
    from wipmj.loop.runner import run_episode
    from wipmj.studies.validate import load_scenario

    try:
        sc = load_scenario("paper")
        plant, ctrl = assembly.build(task["plant"], task["model"], task["controller"], sc)
        run_episode(plant, ctrl, scenario.replace_duration(sc, 0.05))
        plant, ctrl = assembly.build(task["plant"], task["model"], task["controller"], sc)
        start = time.perf_counter()
        ep = run_episode(plant, ctrl, sc)
        wall = time.perf_counter() - start
        m = metrics.summarize(ep)
        qp = getattr(ctrl, "solve_s", None)
        return {
            **task, "error": None, "status": m["status"], "converged": m["converged"],
            "t_converge_s": m["t_converge_s"], "peak_torque_nm": m["peak_wheel_torque_nm"], **_integrals(ep),
            "us_per_step": 1e6 * wall / max(1, ep.steps if ep.steps > 0 else ep.n),
            "qp_us": None if not qp else {"mean": 1e6 * float(np.mean(qp)), "p95": 1e6 * float(np.percentile(qp, 95)),
                                          "solves": len(qp)},
        }  # fmt: skip
    except Exception as exc:  # a controller that cannot run on this plant: said in the table
        return {**task, "error": f"{type(exc).__name__}: {exc}"}


def robust_task(task: dict) -> dict:
    """Worker: draws task["draws"] of the robustness sweep on one plant; the recovered flags."""
    from wipmj import catalog
    from wipmj.loop import batch, metrics
    from wipmj.loop.runner import run_episode
    from wipmj.robot import model, plants
    from wipmj.studies import roa
    from wipmj.studies.validate import builtin_path

    try:
        base = model.load_model(task["model"])
        nominal = model.extract_params(base)
        paper_text = builtin_path("paper").read_text()
        flags = []
        for i in task["draws"]:
            d = draw(task["seed"], i)
            sc = robust_scenario(d, paper_text)
            m = batch.variant_model(base, batch.Variant(d["mass_factor"], d["com_factor"]), None)
            plant = plants.MujocoPlant(m) if task["plant"] == "mujoco" else plants.AnalyticPlant(
                model.extract_params(m), task["plant"])  # fmt: skip
            ctrl = catalog.make_controller(task["controller"], nominal, sc.controller)
            ep = run_episode(plant, ctrl, sc)
            flags.append(bool(roa.recovered(metrics.summarize(ep), ep.t, ep.saturated)))
        return {**task, "error": None, "recovered": flags}
    except Exception as exc:
        return {**task, "error": f"{type(exc).__name__}: {exc}"}


def _run_roa(task: dict) -> dict:
    from wipmj.studies import roa

    return roa.run_ray(task)


KINDS = {"performance": performance_task, "robust": robust_task, "roa": _run_roa}


def plan(controllers, plants, model, episodes: int, seed: int, rays: int, steps: int, chunk: int = 10) -> list:
    from wipmj.studies import roa

    todo = []
    for c in controllers:
        for p in plants:
            todo.append(("performance", {"controller": c, "plant": p, "model": model}))
            for lo in range(0, episodes, chunk):
                draws = list(range(lo, min(episodes, lo + chunk)))
                todo.append(("robust", {"controller": c, "plant": p, "model": model, "seed": seed, "draws": draws}))
    rays_todo = [t for t in roa.tasks(controllers, plants, roa.Box(), rays, steps, model) if t["slice"] == "rate"]
    todo += [("roa", t) for t in rays_todo]
    # the slow tasks first (robustness chunks, MPC's), so the pool does not end on one long task
    todo.sort(key=lambda kt: (kt[0] != "robust", kt[1]["controller"] != "mpc"))
    return todo


def run(controllers, plants, out, *, model=None, episodes: int = 100, seed: int = 0, rays: int = 16, steps: int = 6,
        jobs: int = 1, progress: bool = True) -> dict:  # fmt: skip
    """Every task on `jobs` workers; benchmark.json, benchmark.csv, benchmark.md and figures in out/."""
    from pathlib import Path

    from wipmj.output import write_json, write_text
    from wipmj.progress import bar
    from wipmj.studies import benchmark_plots, roa, roa_plots, sweep, workers

    out = Path(out)
    todo = plan(controllers, plants, model, episodes, seed, rays, steps)
    t0 = time.perf_counter()
    done = {"performance": [], "robust": [], "roa": []}
    with (
        bar(len(todo), "benchmark", unit="task", enabled=progress) as shown,
        workers.pool(workers.cap(jobs, len(todo))) as pool,
    ):
        futures = {pool.submit(KINDS[kind], task): kind for kind, task in todo}
        for future in workers.completed(futures):
            done[futures[future]].append(future.result())
            shown.update(1)
    box = roa.Box()
    regions = {(r["controller"], r["plant"]): r for r in roa.regions(done["roa"], box)}
    rows = []
    for c in controllers:
        for p in plants:
            perf = next(r for r in done["performance"] if (r["controller"], r["plant"]) == (c, p))
            chunks = [r for r in done["robust"] if (r["controller"], r["plant"]) == (c, p)]
            region = regions[(c, p)]
            errors = [x["error"] for x in (perf, *chunks, region) if x.get("error")]
            row = {"controller": c, "plant": p, "error": errors[0] if errors else None}
            if not errors:
                flags = [f for ch in chunks for f in ch["recovered"]]
                lo, hi = sweep.wilson(sum(flags), len(flags)) if flags else (0.0, 1.0)
                row.update({k: perf[k] for k in ("status", "converged", "t_converge_s", "ise_tilt", "ise_heading",
                                                 "energy", "peak_torque_nm", "us_per_step", "qp_us")})  # fmt: skip
                row.update({
                    "roa_largest_tilt_deg": region["largest_tilt_from_rest_deg"],
                    "roa_area_share": None if region["empty"] else region["area_share"],
                    "roa_empty": region["empty"],
                    "robust_share": sum(flags) / max(1, len(flags)), "robust_ci": [lo, hi], "robust_n": len(flags),
                })  # fmt: skip
            rows.append(row)
    report = {
        "controllers": list(controllers), "plants": list(plants), "model": model, "episodes": episodes,
        "seed": seed, "rays": rays, "steps": steps, "box": dataclasses.asdict(box),
        "robustness": {"parameter_error": PARAMETER_ERROR, "push_n": PUSH_N, "push_s": PUSH_S, "push_t_s": PUSH_T,
                       "duration_s": ROBUST_DURATION_S},
        "wall_s": time.perf_counter() - t0, "rows": rows,
    }  # fmt: skip
    roa_report = {"box": report["box"], "regions": list(regions.values()), "slices": roa.slice_axes(box, ["rate"])}
    report["figures"] = {"summary": "figures/benchmark.png", **roa_plots.plot_each(roa_report, controllers, out)}
    benchmark_plots.plot_benchmark(report, out / report["figures"]["summary"])
    write_json(out / "benchmark.json", report)
    write_text(out / "benchmark.csv", csv_text(report))
    write_text(out / "benchmark.md", markdown(report))
    return report


CSV_COLUMNS = ("controller", "plant", "status", "t_converge_s", "ise_tilt", "ise_heading", "energy", "peak_torque_nm",
               "roa_largest_tilt_deg", "roa_area_share", "robust_share", "robust_ci_lo", "robust_ci_hi", "robust_n",
               "us_per_step", "qp_us_mean", "error")  # fmt: skip


def csv_text(report: dict) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for r in report["rows"]:
        lo, hi = r.get("robust_ci") or (None, None)
        flat = {**r, "robust_ci_lo": lo, "robust_ci_hi": hi, "qp_us_mean": (r.get("qp_us") or {}).get("mean")}
        w.writerow(["" if flat.get(k) is None else (f"{flat[k]:.6g}" if isinstance(flat[k], float) else flat[k])
                    for k in CSV_COLUMNS])  # fmt: skip
    return buf.getvalue()


def _cell(v, spec):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def table(report: dict, plant: str) -> str:
    lines = [
        "| controller | t_conv [s] | ISE tilt [rad² s] | ISE heading [rad² s] | energy ∫τ² [N² m² s] | peak τ [N m] "
        "| largest tilt [deg] | ROA share | robust [95 % CI] | µs/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in (r for r in report["rows"] if r["plant"] == plant):
        if r["error"]:
            lines.append(f"| {r['controller']} | cannot run: {r['error']} |" + " |" * 8)
            continue
        t_conv = _cell(r["t_converge_s"], ".2f") if r["converged"] else f"no ({r['status']})"
        roa_share = "empty" if r["roa_empty"] else f"{100 * r['roa_area_share']:.0f} %"
        lo, hi = r["robust_ci"]
        us = _cell(r["us_per_step"], ".1f") + (f" (QP {r['qp_us']['mean']:.0f})" if r.get("qp_us") else "")
        lines.append(
            f"| {r['controller']} | {t_conv} | {_cell(r['ise_tilt'], '.3g')} | {_cell(r['ise_heading'], '.3g')} "
            f"| {_cell(r['energy'], '.4g')} | {_cell(r['peak_torque_nm'], '.1f')} "
            f"| {_cell(r['roa_largest_tilt_deg'], '.1f')} "
            f"| {roa_share} | {100 * r['robust_share']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] | {us} |"
        )
    return "\n".join(lines)


def markdown(report: dict) -> str:
    rb = report["robustness"]
    parts = [
        "# Controller benchmark (`wipmj benchmark`)\n",
        f"Model: {report['model'] or 'models/wip.xml'}. Performance columns: the paper scenario (20 s). Largest tilt "
        f"and ROA share: `wipmj roa`'s (alpha0, alpha_dot0) slice, {report['rays']} rays, {report['steps']} bisection "
        f"steps. Robust: the share of {report['episodes']} seeded draws (seed {report['seed']}) recovered, with its "
        f"95 % Wilson interval: body mass and CoM height each within ±{100 * rb['parameter_error']:.0f} %, unknown to "
        f"the controller, and a push of up to {rb['push_n']:g} N for {rb['push_s']:g} s at {rb['push_t_s'][0]:g}-"
        f"{rb['push_t_s'][1]:g} s during the paper scenario's first {rb['duration_s']:g} s. µs/step: wall time per "
        "physics step of the paper episode, physics included (the MPC's QP solve, every 10 ms, in brackets). "
        f"Wall time {report['wall_s']:.0f} s.\n",
    ]
    for plant in report["plants"]:
        parts += [f"## On {plant}\n", table(report, plant), ""]
    parts += [f"![summary]({report['figures']['summary']})\n"]
    parts += [f"![{c}]({f})" for c, f in report["figures"].items() if c != "summary"]
    return "\n".join(parts) + "\n"
