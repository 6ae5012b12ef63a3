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


class _EveryStep:
    """A sink that asks the loop for the MuJoCo coordinates of every step."""

    log_every = 1

    def block(self, rec, start, stop):
        pass


def contact_slip(plant: plants.MujocoPlant, ep) -> np.ndarray:
    """(n, 4): each wheel's contact-point velocity, forward and lateral in the heading frame [m/s],
    from the episode's recorded MuJoCo coordinates (set back into MjData, mj_forward, mj_objectVelocity)."""
    m, d, idx = plant.model, mujoco.MjData(plant.model), plant.idx
    wheels = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, w) for w in model.WHEELS]
    out, res = np.empty((ep.n, 4)), np.zeros(6)
    for k in range(ep.n):
        d.qpos[idx.root_qpos : idx.root_qpos + 7], d.qpos[idx.wheel_qpos] = ep.qpos[k, :7], ep.qpos[k, 7:]
        d.qvel[idx.root_dof : idx.root_dof + 6], d.qvel[idx.wheel_dof] = ep.qvel[k, :6], ep.qvel[k, 6:]
        mujoco.mj_forward(m, d)
        c, s = np.cos(ep.truth[k, 0]), np.sin(ep.truth[k, 0])
        for i, b in enumerate(wheels):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            vc = res[3:] + np.cross(res[:3], [0.0, 0.0, -plant.params.R])
            out[k, 2 * i : 2 * i + 2] = c * vc[0] + s * vc[1], -s * vc[0] + c * vc[1]
    return out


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

    def episode(plant, sinks=()):
        return run_episode(
            plant, catalog.make_controller(args.controller, plant.params, sc.controller), sc, sinks=sinks
        )

    full = episode(plants.make_plant("full", args.model, sc))
    mj_plant = plants.MujocoPlant(model.load_model(args.model))
    physics = episode(mj_plant, [_EveryStep()])
    s = contact_slip(mj_plant, physics)
    explained = np.cumsum((s[:, 2] - s[:, 0]) / mj_plant.params.D) * mj_plant.dt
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
