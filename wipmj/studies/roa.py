"""``wipmj roa``: each controller's region of attraction on each plant, by bisection along rays.

Two slices of the initial state through upright at rest: (alpha0, alpha_dot0) and (alpha0, v0).
The slice is scaled to its search box (Box), and each of `rays` rays from the origin of the scaled
slice is bisected for the farthest start the controller recovers from (recovered()). The region is
taken as star-shaped about upright: where a ray crosses its boundary more than once, the point
found is a boundary point, not the farthest. A ray's result is the bracket [inside, outside]: the
farthest start tested that recovered and the nearest that did not (the box's edge if all did).

Area: the polygon through the rays' inside points (so a lower bound, to the bisection's
resolution), in deg x (rad/s) or deg x (m/s), and as a share of the search box. The largest
recoverable tilt: the inside points of the two rays along the tilt axis (alpha_dot0 = v0 = 0).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from wipmj import scenario as scenarios

DURATION_S = 10.0
HOLD_S = 3.0  # recovered: converged (metrics.py tolerances) by DURATION_S - HOLD_S, and stays so to the end
FALL_LIMIT_DEG = 85.0  # above any search box's tilt (the CLI checks), so a start is judged by where it goes
# The episode every start is varied from: balance at rest with the heading held at 0.
BASE = f"""\
name = "roa"
description = "Balance from a start state, heading held at 0: the episode wipmj roa varies."
duration_s = {DURATION_S}

[initial]
alpha_deg = 0.0

[run]
fall_limit_deg = {FALL_LIMIT_DEG}
"""
SLICES = {
    "rate": ("alpha_dot_rad_s", "initial tilt rate alpha_dot0 [rad/s]", "rad/s"),
    "speed": ("v_m_s", "initial forward speed v0 [m/s]", "m/s"),
}


@dataclasses.dataclass(frozen=True)
class Box:
    """The search box: |alpha0| <= tilt_deg, |alpha_dot0| <= rate_rad_s, |v0| <= speed_m_s."""

    tilt_deg: float = 80.0
    rate_rad_s: float = 6.0
    speed_m_s: float = 4.0

    def second(self, slice_: str) -> float:
        return self.rate_rad_s if slice_ == "rate" else self.speed_m_s


def directions(rays: int) -> np.ndarray:
    """Ray angles [rad] in the scaled slice, counter-clockwise from +alpha0 (rays % 4 == 0: both axes)."""
    return 2 * math.pi * np.arange(rays) / rays


def reach(phi: float) -> float:
    """The ray's length to the edge of the scaled box [-1, 1]^2."""
    return 1.0 / max(abs(math.cos(phi)), abs(math.sin(phi)))


def start(box: Box, slice_: str, phi: float, r: float) -> tuple[float, float]:
    """(alpha0 [deg], the slice's second coordinate in its unit) at distance r along ray phi."""
    return r * math.cos(phi) * box.tilt_deg, r * math.sin(phi) * box.second(slice_)


def slice_axes(box: Box, names=tuple(SLICES)) -> dict:
    """{slice: [state key, axis label, unit, the box's half-width]}, what roa_plots draws."""
    return {name: [*SLICES[name], box.second(name)] for name in names}


def base_scenario() -> scenarios.Scenario:
    return scenarios.parse(BASE, "roa")


def scenario_at(base: scenarios.Scenario, slice_: str, alpha_deg: float, second: float) -> scenarios.Scenario:
    """The base episode started from alpha0 [deg] and the slice's second coordinate (the rest at 0)."""
    zeta0 = base.zeta0.copy()
    zeta_dot0 = base.zeta_dot0.copy()
    zeta0[2] = math.radians(alpha_deg)
    zeta_dot0[2 if slice_ == "rate" else 1] = second
    return dataclasses.replace(base, zeta0=zeta0, zeta_dot0=zeta_dot0)


def recovered(summary: dict, t: np.ndarray, saturated: np.ndarray) -> bool:
    """Upright and on heading (metrics' tolerances) from at most HOLD_S before the end on, without
    falling, and within the motor limit there: no wheel saturated in the last HOLD_S (an upright body
    held by wheels at their limit, slipping, is not a recovery; the paper's law gets there from 50 deg).
    t, saturated: the episode's samples, every step."""
    t_c = summary["t_converge_s"]
    if summary["status"] != "ok" or t_c is None or t_c > summary["t_end_s"] - HOLD_S:
        return False
    return not saturated[t >= summary["t_end_s"] - HOLD_S].any()


def bisect(recovers, r_max: float, steps: int) -> tuple[float, float | None]:
    """(inside, outside) along one ray: the farthest r tested that recovers (0: none did) and the
    nearest that does not (None: r_max recovers). Assumes what recovers at r recovers below it."""
    if recovers(r_max):
        return r_max, None
    inside, outside = 0.0, r_max
    for _ in range(steps):
        mid = 0.5 * (inside + outside)
        if recovers(mid):
            inside = mid
        else:
            outside = mid
    return inside, outside


def run_ray(task: dict) -> dict:
    """Worker: one ray of one (controller, plant, slice); the plant is built once and reset per episode."""
    from wipmj import assembly, catalog
    from wipmj.loop import metrics
    from wipmj.loop.runner import run_episode

    base = base_scenario()
    box = Box(**task["box"])
    slice_, phi = task["slice"], task["phi"]
    try:
        plant, _ = assembly.build(task["plant"], task["model"], task["controller"], base)
        episodes = []

        def recovers(r: float) -> bool:
            sc = scenario_at(base, slice_, *start(box, slice_, phi, r))
            ctrl = catalog.make_controller(task["controller"], plant.params, sc.controller)
            ep = run_episode(plant, ctrl, sc, engine="auto")
            episodes.append(ep.t[-1])
            return recovered(metrics.summarize(ep), ep.t, ep.saturated)

        inside, outside = bisect(recovers, reach(phi), task["steps"])
        return {**task, "inside": inside, "outside": outside, "episodes": len(episodes), "error": None}
    except Exception as exc:  # a controller that cannot run on this plant: said in the table, the rest go on
        return {**task, "inside": None, "outside": None, "episodes": 0, "error": f"{type(exc).__name__}: {exc}"}


def tasks(controllers, plants, box: Box, rays: int, steps: int, model: str | None) -> list[dict]:
    return [
        {"controller": c, "plant": p, "slice": s, "ray": k, "phi": float(phi), "box": dataclasses.asdict(box),
         "steps": steps, "model": model}
        for c in controllers for p in plants for s in SLICES for k, phi in enumerate(directions(rays))
    ]  # fmt: skip


def region(rays: list[dict], box: Box) -> dict:
    """One (controller, plant, slice)'s region from its rays (sorted by angle)."""
    rays = sorted(rays, key=lambda r: r["ray"])
    first = rays[0]
    errors = sorted({r["error"] for r in rays if r["error"]})
    out = {"controller": first["controller"], "plant": first["plant"], "slice": first["slice"], "error": None}
    if errors:
        return {**out, "error": errors[0], "empty": None, "boundary": [], "area": None, "area_share": None}
    boundary = [start(box, r["slice"], r["phi"], r["inside"]) for r in rays]
    x, y = np.array(boundary).T
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))  # shoelace
    tilt_rays = {0.0: None, math.pi: None}
    for r in rays:
        for phi in tilt_rays:
            if math.isclose(r["phi"], phi, abs_tol=1e-9):
                tilt_rays[phi] = r
    largest = {
        sign: (ray["inside"] * box.tilt_deg if ray else None)
        for sign, ray in zip(("positive", "negative"), tilt_rays.values())
    }
    widths = [(r["outside"] - r["inside"]) * box.tilt_deg for r in rays if r["outside"] is not None]
    return {
        **out,
        "empty": all(r["inside"] == 0.0 for r in rays),
        "boundary": [[float(a), float(b)] for a, b in boundary],
        "outside": [
            None if r["outside"] is None else list(start(box, r["slice"], r["phi"], r["outside"])) for r in rays
        ],
        "area": area,
        "area_share": area / (4 * box.tilt_deg * box.second(first["slice"])),
        "largest_tilt_deg": largest,
        "largest_tilt_from_rest_deg": min((v for v in largest.values() if v is not None), default=None),
        "resolution_deg": max(widths, default=0.0),  # along the tilt axis' scale, the widest bracket
        "episodes": sum(r["episodes"] for r in rays),
    }


def regions(results: list[dict], box: Box) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["controller"], r["plant"], r["slice"]), []).append(r)
    return [region(rays, box) for rays in groups.values()]


def table(report: dict) -> str:
    """A markdown table: one row per controller and plant."""
    lines = [
        "| controller | plant | largest tilt from rest [deg] | area (alpha0, alpha_dot0) [deg rad/s] | share of box "
        "| area (alpha0, v0) [deg m/s] | share of box |",
        "|---|---|---|---|---|---|---|",
    ]
    by = {(r["controller"], r["plant"], r["slice"]): r for r in report["regions"]}
    for controller in report["controllers"]:
        for plant in report["plants"]:
            rate, speed = by[(controller, plant, "rate")], by[(controller, plant, "speed")]
            if rate["error"] or speed["error"]:
                lines.append(f"| {controller} | {plant} | cannot run: {rate['error'] or speed['error']} | | | | |")
                continue
            cells = []
            for r in (rate, speed):
                cells += ["empty", "0 %"] if r["empty"] else [f"{r['area']:.1f}", f"{100 * r['area_share']:.0f} %"]
            tilt = rate["largest_tilt_from_rest_deg"]
            lines.append(
                f"| {controller} | {plant} | {'-' if tilt is None else f'{tilt:.1f}'} | " + " | ".join(cells) + " |"
            )
    return "\n".join(lines)


def run(controllers, plants, out, *, box: Box = Box(), rays: int = 16, steps: int = 7, model=None, jobs: int = 1,
        progress: bool = True) -> dict:  # fmt: skip
    """Every ray of every (controller, plant, slice) on `jobs` workers; roa.json, roa.md and one figure
    per controller in out/. Arguments are checked by the caller (the CLI)."""
    import time
    from pathlib import Path

    from wipmj.output import write_json, write_text
    from wipmj.progress import bar
    from wipmj.studies import roa_plots, workers

    out = Path(out)
    todo = tasks(controllers, plants, box, rays, steps, model)
    t0 = time.perf_counter()
    results = []
    with (
        bar(len(todo), "roa", unit="ray", enabled=progress) as shown,
        workers.pool(workers.cap(jobs, len(todo))) as pool,
    ):
        for future in workers.completed([pool.submit(run_ray, t) for t in todo]):
            results.append(future.result())
            shown.update(1)
    report = {
        "controllers": list(controllers),
        "plants": list(plants),
        "box": dataclasses.asdict(box),
        "slices": slice_axes(box),
        "rays": rays,
        "steps": steps,
        "duration_s": DURATION_S,
        "hold_s": HOLD_S,
        "model": model,
        "wall_s": time.perf_counter() - t0,
        "regions": regions(results, box),
    }
    report["figures"] = roa_plots.plot_each(report, controllers, out)
    write_json(out / "roa.json", report)
    write_text(out / "roa.md", markdown(report))
    return report


def markdown(report: dict) -> str:
    box = Box(**report["box"])
    return (
        "# Regions of attraction (`wipmj roa`)\n\n"
        f"Search box |alpha0| <= {box.tilt_deg:g} deg, |alpha_dot0| <= {box.rate_rad_s:g} rad/s, "
        f"|v0| <= {box.speed_m_s:g} m/s; {report['rays']} rays per slice, {report['steps']} bisection steps; "
        f"recovered: converged (|alpha| < 0.5 deg, heading within 0.01 rad) by "
        f"{report['duration_s'] - report['hold_s']:g} s "
        f"of a {report['duration_s']:g} s episode and staying there, with no wheel at its torque limit in the last "
        f"{report['hold_s']:g} s (the motors are clipped at their limit throughout). "
        "Areas are of the polygon through the farthest recovered starts (a lower bound).\n\n"
        + table(report)
        + "\n\n"
        + "\n".join(f"![{c}]({f})" for c, f in report["figures"].items())
        + "\n"
    )
