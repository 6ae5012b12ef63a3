"""The paper's law against ours on each plant: convergence, peak torque, min varpi_hat, final estimates,
and the c3 c4 threshold (the smallest tilt stiffness at which the paper scenario still converges by 5 s).

    python scripts/laws_table.py [--json FILE] [--jobs N]

The threshold is found by bisection on c4 with c3 = 10 fixed (c3 c4 in N/rad for ours, 1/s^2 for the
paper's law), over 10 s episodes; it assumes convergence is monotone in c4 (checked at both ends).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math

import numpy as np

from wipmj import catalog, scenario
from wipmj.loop import metrics
from wipmj.loop.runner import run_episode
from wipmj.robot import plants

LAWS = ("backstepping", "backstepping-weighted")


def episode(controller: str, plant: str, overrides: dict, duration: float = 20.0) -> dict:
    sc = scenario.replace_duration(scenario.load("paper"), duration)
    pl = plants.make_plant(plant, None, sc)
    ctrl = catalog.make_controller(controller, pl.params, overrides)
    ep = run_episode(pl, ctrl, sc)
    m = metrics.summarize(ep)
    names = list(ep.estimate_names)
    # The recorded estimates are those after each step's update: the initial ones are not among them.
    x0 = dict(zip(names, ctrl.initial_state().tolist()))
    for name in ("varpi", "m11"):
        m[f"min_{name}_hat"] = min(x0[name], float(ep.estimates[:, names.index(name)].min())) if ep.n else math.nan
    m["true"] = dict(zip(names, ctrl.true_state.tolist()))
    return m


def converges(controller: str, plant: str, c4: float) -> bool:
    return episode(controller, plant, {"c4": c4}, duration=10.0)["converged"]


def threshold(controller: str, plant: str) -> dict:
    lo, hi = 0.1, catalog.backstepping_config(controller).c4
    if not converges(controller, plant, hi):
        return {"c3c4": None, "note": "does not converge at the default gains"}
    if converges(controller, plant, lo):
        return {"c3c4": None, "note": f"converges down to c4 = {lo}"}
    for _ in range(9):  # lo fails, hi converges
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if converges(controller, plant, mid) else (mid, hi)
    c3 = catalog.backstepping_config(controller).c3
    return {"c3c4": c3 * hi, "bracket": [c3 * lo, c3 * hi]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    keys = [(c, p) for c in LAWS for p in plants.PLANTS]
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        runs = dict(zip(keys, pool.map(episode, *zip(*keys), [{}] * len(keys))))
        limits = dict(zip(keys, pool.map(threshold, *zip(*keys))))
    out = {}
    print(
        f"{'law':24s} {'plant':7s} {'t_conv':>6s} {'peak_tau':>8s} {'min_varpi':>9s} {'c3c4_min':>9s}  final estimates"
    )
    for c, p in keys:
        m, lim = runs[(c, p)], limits[(c, p)]
        est = ", ".join(f"{k} {v:.3g} ({v / m['true'][k]:.2f}x)" for k, v in m["final_estimates"].items())
        t_c = m["t_converge_s"]
        print(
            f"{c:24s} {p:7s} {t_c if t_c is not None else float('nan'):6.2f} {m['peak_wheel_torque_nm']:8.2f} "
            f"{m['min_varpi_hat']:9.3f} {lim['c3c4'] if lim['c3c4'] else float('nan'):9.1f}  {est}"
        )
        out[f"{c}/{p}"] = {"summary": m, "threshold": lim}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))


if __name__ == "__main__":
    main()
