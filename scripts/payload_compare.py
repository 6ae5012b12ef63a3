"""The paper's adaptive backstepping, MRAC and LQR through the `payload` scenario (the rider's mass
x 1.5 at t = 5 s) on each plant: the table of docs/benchmark.md, "A payload step".

    python scripts/payload_compare.py
"""

from __future__ import annotations

import numpy as np

from wipmj import assembly
from wipmj.loop import metrics
from wipmj.loop.runner import run_episode
from wipmj.studies.validate import load_scenario

CONTROLLERS = ("backstepping", "mrac", "lqr")


def main() -> None:
    sc = load_scenario("payload")
    t_payload = sc.payload["t_s"]
    print(f"| plant | controller | max abs(alpha) after {t_payload:g} s [deg] | RMS alpha after 10 s [deg] "
          "| RMS heading error after 10 s [rad] | converged |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for plant in ("mujoco", "full", "paper"):
        for name in CONTROLLERS:
            p, ctrl = assembly.build(plant, None, name, sc)
            ep = run_episode(p, ctrl, sc)
            m = metrics.summarize(ep)
            after = np.degrees(np.abs(ep.truth[ep.t >= t_payload, 2])).max()
            print(f"| {plant} | {name} | {after:.3f} | {m['rms_tilt_deg_after_10s']:.4f} "
                  f"| {m['rms_heading_err_rad_after_10s']:.5f} | {'yes' if m['converged'] else 'no'} |")  # fmt: skip


if __name__ == "__main__":
    main()
