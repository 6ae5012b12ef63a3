"""How fast the paper's law keeps rolling: v and s of the paper scenario at 20 s ... 20 min, per plant.

Nothing in the paper's law controls v (docs/controller.md, "Outer speed loop"); README and
docs/controller.md quote these numbers.

    python scripts/rolling_speed.py     # ~15 s
"""

import numpy as np

from wipmj import assembly, scenario
from wipmj.loop.runner import run_episode

TIMES_S = (20, 60, 120, 240, 600, 1200)

for plant_name in ("mujoco", "full", "paper"):
    sc = scenario.replace_duration(scenario.load("paper"), float(TIMES_S[-1]))
    plant, ctrl = assembly.build(plant_name, None, "backstepping", sc)
    ep = run_episode(plant, ctrl, sc, keep=100 * TIMES_S[-1] + 1)
    cells = []
    for t in TIMES_S:
        i = min(int(np.searchsorted(ep.t, t - 1e-9)), ep.n - 1)
        cells.append(f"{t} s: v {ep.truth[i, 4]:.2f} m/s, s {ep.truth[i, 1]:.0f} m")
    print(f"{plant_name:7s} " + "; ".join(cells))
