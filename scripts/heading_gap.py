"""Why the full model's heading departs from contact physics: wheel slip, or contact compliance?

    python scripts/heading_gap.py [--model PATH] [--controller NAME]

1. Slip: the velocity of each wheel's contact point on MuJoCo (forward and lateral, in the heading
   frame), and the heading that forward slip would explain, int (slip_r - slip_l)/D dt.
2. Compliance: the same run with the contact time constant (solref) scaled; a gap that scales with
   it comes from MuJoCo's soft constraint, not from the rigid-body model (docs/validation.md).
"""

from __future__ import annotations

import argparse
import re

import mujoco
import numpy as np

from wipmj import catalog, scenario
from wipmj.loop.runner import run_episode
from wipmj.robot import model, plants
from wipmj.studies import compare


class _SlipPlant(plants.MujocoPlant):
    """MujocoPlant that records the contact-point velocity of each wheel after every step."""

    def __init__(self, mj_model):
        super().__init__(mj_model)
        self.slip = []
        self._wheels = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, w) for w in model.WHEELS]

    def step(self, tau_l, tau_r):
        super().step(tau_l, tau_r)
        heading = self.truth()[0][0]
        c, s = np.cos(heading), np.sin(heading)
        row, res = [], np.zeros(6)
        for b in self._wheels:
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            vc = res[3:] + np.cross(res[:3], [0.0, 0.0, -self.params.R])
            row += [c * vc[0] + s * vc[1], -s * vc[0] + c * vc[1]]
        self.slip.append(row)


def _with_timeconst(xml: str, timeconst: float) -> mujoco.MjModel:
    """The MJCF with every geom's contact time constant set (solref = timeconst, damping ratio 1)."""
    xml = re.sub(r'\s*solref="[^"]*"', "", xml)
    xml = re.sub(r"<geom ", f'<geom solref="{timeconst} 1" ', xml)
    return model.load_model_from_string(xml)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model")
    ap.add_argument("--controller", default="backstepping")
    args = ap.parse_args()
    sc = scenario.load("paper")
    path = args.model or model.DEFAULT_MODEL
    xml = open(path, encoding="utf-8").read()

    def episode(plant):
        return run_episode(plant, catalog.make_controller(args.controller, plant.params, sc.controller), sc)

    full = episode(plants.make_plant("full", args.model, sc))
    slipping = _SlipPlant(model.load_model(args.model))
    physics = episode(slipping)
    s = np.array(slipping.slip)
    explained = np.cumsum((s[:, 2] - s[:, 0]) / slipping.params.D) * slipping.dt
    n = min(physics.n, full.n)
    gap = physics.truth[:n, 0] - full.truth[:n, 0]
    k = int(np.argmax(np.abs(gap)))
    print(f"{args.controller} on {path}")
    print(
        f"  contact-point slip RMS: forward {1e3 * np.sqrt(np.mean(s[:, [0, 2]] ** 2)):.2f} mm/s, "
        f"lateral {1e3 * np.sqrt(np.mean(s[:, [1, 3]] ** 2)):.2f} mm/s"
    )
    print(
        f"  largest heading gap {gap[k]:.2e} rad at {physics.t[k]:.2f} s; forward slip explains {explained[k]:.2e} rad"
    )
    for scale in (2.0, 1.0, 0.5, 0.25):
        mj = _with_timeconst(xml, 0.02 * scale)
        g = compare.gap(episode(plants.MujocoPlant(mj)), full)
        print(
            f"  contact time constant {0.02 * scale:.3f} s: heading gap RMS {g['rms_theta_rad']:.2e} rad, "
            f"speed gap RMS {g['rms_v_m_s']:.4f} m/s, tilt gap RMS {g['rms_alpha_deg']:.4f} deg"
        )


if __name__ == "__main__":
    main()
