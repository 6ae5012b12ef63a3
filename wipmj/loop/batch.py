"""Many MuJoCo episodes at once: the compiled episode (wipmj.loop.engine) on threads, one MjData each.

There is no second copy of any law: every episode is runner.run_episode with the compiled
engine, whose loop releases the GIL, so nthread episodes step in parallel. Everything a single
episode supports works here (every controller, noise, pushes, faults). Only per-episode
summaries are returned.  Per-episode deviations (Variant): initial tilt, rider mass, CoM
height, ground friction, tilt-gain scale, initial-estimate fraction.
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import math
import time

import mujoco

from wipmj import catalog, plugins, randomise
from wipmj.loop import metrics
from wipmj.loop.runner import run_episode
from wipmj.robot import model, plants
from wipmj.scenario import Scenario

VARIABLES = {
    "rider_mass_factor": "pendulum mass and inertia scale [-]",
    "com_height_factor": "pendulum CoM height scale [-] (inertia about the CoM unchanged)",
    "alpha0_deg": "initial tilt [deg]",
    "friction": "wheel-ground friction coefficient [-]",
    "gain_scale": "scale on the tilt gains c3, c4 [-] (c3 c4 scales by its square)",
    "initial_fraction": "initial estimates as a fraction of their true values [-]",
}


class BatchError(ValueError):
    """A scenario or controller the batched runner does not support."""


@dataclasses.dataclass(frozen=True)
class Variant:
    """One episode's deviations from the scenario and the MJCF."""

    rider_mass_factor: float = 1.0
    com_height_factor: float = 1.0
    alpha0_deg: float | None = None  # None: the scenario's
    friction: float | None = None  # None: the scenario's / the MJCF's
    gain_scale: float = 1.0
    initial_fraction: float | None = None  # None: the scenario's / the controller's


def variant_model(base: mujoco.MjModel, v: Variant, scenario_friction: float | None) -> mujoco.MjModel:
    """A copy of the model with this variant's physical parameters."""
    m = _copy(base)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.BODY)
    m.body_mass[body] *= v.rider_mass_factor
    m.body_inertia[body] *= v.rider_mass_factor
    m.body_ipos[body, 2] *= v.com_height_factor
    mu = v.friction if v.friction is not None else scenario_friction
    if mu is not None:  # as MujocoPlant.set_friction
        m.geom_friction[model.ground_and_wheel_geoms(m), 0] = mu
    return m


def _copy(m: mujoco.MjModel) -> mujoco.MjModel:
    return copy.deepcopy(m)


def make_variant_controller(name: str, p, scenario: Scenario, v: Variant):
    """The controller an episode of this variant uses (tilt gains scaled by gain_scale)."""
    overrides = dict(scenario.controller)
    own = not isinstance(name, str) or plugins.is_plugin(name)  # the user's: no backstepping gains we know of
    if (name == "lqr" or own) and (v.gain_scale != 1.0 or v.initial_fraction is not None):
        raise BatchError(
            f"gain_scale and initial_fraction act on the backstepping tilt gains and estimates; {name} has neither"
        )
    if v.gain_scale != 1.0:
        base = catalog.backstepping_config(name, overrides)
        overrides["c3"] = base.c3 * v.gain_scale
        overrides["c4"] = base.c4 * v.gain_scale
    if v.initial_fraction is not None:
        overrides["initial_fraction"] = v.initial_fraction
    return catalog.make_controller(name, p, overrides)


def variant_scenario(scenario: Scenario, v: Variant) -> Scenario:
    """The scenario with this variant's initial tilt and ground friction."""
    zeta0 = scenario.zeta0.copy()
    if v.alpha0_deg is not None:
        zeta0[2] = math.radians(v.alpha0_deg)
    friction = v.friction if v.friction is not None else scenario.friction
    return dataclasses.replace(scenario, zeta0=zeta0, friction=friction)


def check_supported(scenario: Scenario, controller: str) -> None:
    """Raise BatchError for a controller the batch cannot build (every scenario is supported)."""
    if problem := catalog.per_episode_problem(controller, "the batch"):
        raise BatchError(problem)


def variant_episode(base: mujoco.MjModel, scenario: Scenario, controller: str, v: Variant, episode: int = 0):
    """(plant, controller, scenario) of one variant: its own model copy, gains and initial state, and
    the scenario's [randomise] values of this episode number (wipmj/randomise.py), the variant's over them."""
    scenario = randomise.resolve(scenario, episode)
    m = variant_model(base, v, scenario.friction)
    try:
        randomise.apply_model(m, scenario.drawn)
    except ValueError as exc:
        raise BatchError(str(exc)) from None
    plant = plants.MujocoPlant(m)
    return plant, make_variant_controller(controller, plant.params, scenario, v), variant_scenario(scenario, v)


def _one(scenario: Scenario, controller: str, base: mujoco.MjModel, v: Variant, episode: int) -> dict:
    plant, ctrl, sc = variant_episode(base, scenario, controller, v, episode)
    # The summary alone; the compiled loop (a plugin without a compiled law is asked as Python at each tick).
    return metrics.summarize(run_episode(plant, ctrl, sc, engine="auto", keep=0))


def run_batch(
    scenario: Scenario,
    controller: str,
    variants: list[Variant],
    model_path=None,
    nthread: int = 1,
    timings: dict | None = None,
    episodes: list[int] | None = None,
) -> list[dict]:
    """Run len(variants) episodes, nthread at a time; one summary dict per episode (metrics.summarize).

    episodes: each variant's episode number, which seeds its [randomise] draw (default 0, 1, ...).
    timings, if given, receives the wall seconds and the number of simulated steps.
    """
    numbers = list(range(len(variants))) if episodes is None else list(episodes)
    check_supported(scenario, controller)
    base = plants.plant_model("mujoco", model_path, scenario)
    t0 = time.perf_counter()
    if nthread == 1:
        out = [_one(scenario, controller, base, v, e) for v, e in zip(variants, numbers)]
    else:
        with concurrent.futures.ThreadPoolExecutor(nthread) as pool:
            out = list(pool.map(lambda v, e: _one(scenario, controller, base, v, e), variants, numbers))
    if timings is not None:
        steps = sum(int(round(s["t_end_s"] / base.opt.timestep)) for s in out)
        timings.update(loop_s=time.perf_counter() - t0, sim_steps=steps)
    return out
