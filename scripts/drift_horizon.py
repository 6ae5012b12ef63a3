"""Why the boundedness claims run 20 minutes: the largest drift of the paper law's estimates over the
last quarter of runs of 1 to 40 minutes, per plant, on the paper and noisy-sensors scenarios.

A run of T seconds is the first T seconds of the longest one (same seed, same steps). Drift: the
slope of a straight line fitted over [0.75 T, T], in % of the estimate's true value per minute
(claims.DRIFT_PER_MIN is the limit). docs/claims.md quotes the table.

    python scripts/drift_horizon.py     # ~1 min
"""

import numpy as np

from wipmj import assembly, scenario
from wipmj.loop.runner import run_episode
from wipmj.studies import claims

HORIZONS_S = (60, 120, 300, 600, 1200, 2400)

print(f"{'scenario':14s} {'plant':7s} " + " ".join(f"{f'T = {t} s':>22s}" for t in HORIZONS_S))
for name in ("paper", "noisy-sensors"):
    for plant_name in ("mujoco", "full", "paper"):
        sc = scenario.replace_duration(scenario.load(name), float(HORIZONS_S[-1]))
        plant, ctrl = assembly.build(plant_name, None, claims.CONTROLLER, sc)
        ep = run_episode(plant, ctrl, sc, keep=int(claims.LONG_RATE_HZ * HORIZONS_S[-1]) + 1)
        cells = []
        for horizon in HORIZONS_S:
            late = (ep.t >= 0.75 * horizon) & (ep.t <= horizon)
            if horizon > ep.t_end_s:
                cells.append(f"{ep.status} at {ep.t_end_s:.0f} s")
                continue
            slope = np.polyfit(ep.t[late], ep.estimates[late], 1)[0]
            drift = 100 * np.abs(slope) * 60 / np.abs(ctrl.true_state)
            worst = int(np.argmax(drift))
            cells.append(f"{ep.estimate_names[worst][:13]} {drift[worst]:6.2f}")
        print(f"{name:14s} {plant_name:7s} " + " ".join(f"{c:>22s}" for c in cells), flush=True)
