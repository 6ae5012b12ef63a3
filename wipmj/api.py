"""The public Python API of wipmj (docs/api.md).  Everything outside this module is internal and may change.

    from wipmj import api
    result = api.run("paper", controller="backstepping", plant="mujoco")
    result.summary["t_converge_s"], result.t, result.tilt_deg

Units are SI unless a name says otherwise (``_deg``, ``_nm``); arrays are numpy, one row per physics step.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import LawController, Output
from controllers.reference import Reference
from wipmj import assembly, catalog, scenario
from wipmj.loop import batch, metrics, timeline
from wipmj.loop.episode import Episode
from wipmj.loop.runner import ENGINES, MAX_KEPT_SAMPLES, run_episode
from wipmj.robot import model, plants

__all__ = [
    "CONTROLLERS",
    "ENGINES",
    "LawController",
    "Output",
    "PLANTS",
    "Reference",
    "Result",
    "Robot",
    "batch_run",
    "load_robot",
    "robots",
    "load_scenario",
    "Linearization",
    "linearize",
    "make_controller",
    "run",
    "scenarios",
    "validate",
]

CONTROLLERS: tuple[str, ...] = catalog.CONTROLLERS


def __dir__() -> list[str]:
    """The public names only (not the modules this one imports)."""
    return sorted(__all__)


PLANTS: tuple[str, ...] = plants.PLANTS


def scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return scenario.builtin_names()


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot model: the MJCF file and the physical parameters read from it by name.

    Attributes
    ----------
    path : Path
        The MJCF file.
    params : WipParams
        Masses [kg], lengths [m], inertias [kg m^2], friction [N m s/rad], motor limit [N m], timestep [s].
    """

    path: Path
    params: Any


def load_robot(path: str | Path | None = None) -> Robot:
    """The robot of an MJCF file (default: the built-in models/wip.xml), or of a published robot's
    preset by name ("nxtway-gs", "upkie", "segway-rmp220": robots()).

    Raises
    ------
    ValueError
        The file is missing, not valid MJCF, or lacks a name wipmj reads (the message lists them).
    """
    if path is not None and not isinstance(path, str | Path):
        raise TypeError(f"path: expected a str or Path, got {type(path).__name__}")
    from wipmj.robot import robots as presets

    if isinstance(path, str) and not Path(path).exists() and path in presets.names():
        path = presets.path(path)
    file = Path(path) if path is not None else model.DEFAULT_MODEL
    return Robot(path=file, params=model.extract_params(model.load_model(file)))


def robots() -> dict[str, str]:
    """The published robots' presets: name -> what it is and the source of its numbers."""
    from wipmj.robot import robots as presets

    return presets.catalogue()


def load_scenario(source: str | Path) -> scenario.Scenario:
    """A scenario: a built-in name ("paper"), a .toml path, or TOML text (anything with a newline).

    Raises
    ------
    ValueError
        Unknown name, missing file, or a key or value the scenario schema does not accept.
    """
    return scenario.from_source(source)


def make_controller(controller: str | Any, robot: Robot | None = None, scenario_: scenario.Scenario | None = None):
    """A controller, named any of the ways the command line and every function here take one: a
    built-in name (CONTROLLERS), "FILE.py:NAME" or "package.module:NAME" (a class or factory in
    your code), the class or factory itself (called with the robot's WipParams and the scenario's
    [controller] table), or a controller object (used as it is). It must have the attributes of
    controllers.base.Controller (docs/controllers.md).

    Raises
    ------
    ValueError
        An unknown name, a plugin that cannot be loaded or built, or an object that is no controller
        (the message says what would be accepted).
    """
    robot = robot or load_robot()
    return catalog.make_controller(controller, robot.params, scenario_.controller if scenario_ else None)


def _buildable(controller, what: str) -> str | Any:
    """The controller, if `what` can build it for every episode (catalog.per_episode_problem); else ValueError."""
    if problem := catalog.per_episode_problem(controller, what):
        raise ValueError(problem)
    return controller


@dataclasses.dataclass(frozen=True)
class Linearization:
    """The full model about upright rest, as two decoupled linear subsystems (docs/api.md).

    Attributes
    ----------
    A_forward, B_forward : x = [alpha rad, alpha_dot rad/s, v m/s], u = tau2 [N], dx/dt = A x + B u
    A_heading, B_heading : x = [theta rad, omega rad/s], u = tau1 [N m]
    rate_hz : the control rate of the discrete pairs (None: none)
    Ad_forward, Bd_forward, Ad_heading, Bd_heading : x[k+1] = Ad x[k] + Bd u[k], the torque held over
        a control period (zero-order hold); None without a rate
    The wheel torques of (tau1, tau2) are tau_l, tau_r = R tau2 / 2 -/+ R tau1 / D (robot.params).
    """

    A_forward: np.ndarray
    B_forward: np.ndarray
    A_heading: np.ndarray
    B_heading: np.ndarray
    rate_hz: float | None = None
    Ad_forward: np.ndarray | None = None
    Bd_forward: np.ndarray | None = None
    Ad_heading: np.ndarray | None = None
    Bd_heading: np.ndarray | None = None


def linearize(robot: Robot | Any = None, rate_hz: float | None = None) -> Linearization:
    """The robot's full model (hinge friction and wheel armature included) linearised about upright
    rest, continuous and, with a control rate [Hz], discrete: the model the built-in lqr, mpc, mrac
    and pid-cascade are designed on (wipmj/robot/linear.py; checked against MuJoCo's own
    finite-difference linearisation in tests/test_linear.py). robot: a Robot (load_robot), or the
    WipParams a controller's factory is given; default the built-in robot."""
    from wipmj.robot import linear

    if rate_hz is not None and not (isinstance(rate_hz, int | float) and 0 < rate_hz < float("inf")):
        raise ValueError(f"rate_hz {rate_hz!r}: expected a control rate in Hz > 0, or None")
    p = robot.params if isinstance(robot, Robot) else robot if robot is not None else load_robot().params
    if not hasattr(p, "m11_upright"):
        raise TypeError(f"robot: expected a Robot (api.load_robot) or WipParams, got {type(robot).__name__}")
    (Af, Bf), (Ah, Bh) = linear.forward_tilt(p), linear.heading(p)
    if rate_hz is None:
        return Linearization(Af, Bf, Ah, Bh)
    dt = 1.0 / rate_hz
    return Linearization(Af, Bf, Ah, Bh, float(rate_hz), *linear.zero_order_hold(Af, Bf, dt),
                         *linear.zero_order_hold(Ah, Bh, dt))  # fmt: skip


@dataclasses.dataclass
class Result:
    """One episode: its recorded arrays and its summary.

    Attributes
    ----------
    episode : Episode
        Every recorded array, one row per physics step (docs/api.md lists them with shapes).
    summary : dict
        The headline metrics of ``wipmj run --json`` (status, converged, t_converge_s, ...).
    """

    episode: Episode
    summary: dict

    def __repr__(self) -> str:
        s, ep = self.summary, self.episode
        return (f"Result({s['scenario']!r} on {s['plant']} with {s['controller']}: {s['status']}, "
                f"{ep.n} samples over {s['t_end_s']:g} s, t_converge_s={s['t_converge_s']})")  # fmt: skip

    @property
    def t(self) -> np.ndarray:
        """Time [s], shape (n,)."""
        return self.episode.t

    @property
    def zeta(self) -> np.ndarray:
        """True [theta rad, s m, alpha rad], shape (n, 3)."""
        return self.episode.truth[:, :3]

    @property
    def zeta_dot(self) -> np.ndarray:
        """True [omega rad/s, v m/s, alpha_dot rad/s], shape (n, 3)."""
        return self.episode.truth[:, 3:]

    @property
    def tilt_deg(self) -> np.ndarray:
        """True tilt alpha [deg], shape (n,)."""
        return np.degrees(self.episode.truth[:, 2])

    @property
    def tau_wheels_nm(self) -> np.ndarray:
        """Wheel torques applied [N m], (tau_l, tau_r), shape (n, 2)."""
        return self.episode.tau_wheels

    @property
    def estimates(self) -> dict[str, np.ndarray]:
        """The controller's adaptive estimates by name, each of shape (n,)."""
        return {name: self.episode.estimates[:, i] for i, name in enumerate(self.episode.estimate_names)}


def run(
    scenario_: str | Path | scenario.Scenario = "paper",
    controller: str | Any = "backstepping",
    plant: str = "mujoco",
    robot: Robot | None = None,
    duration_s: float | None = None,
    engine: str = "auto",
    mcap: str | Path | None = None,
    rrd: str | Path | None = None,
    log_rate_hz: float | None = None,
    keep_samples: int = MAX_KEPT_SAMPLES,
    traceback: bool = False,
) -> Result:
    """Run one closed-loop episode.

    Parameters
    ----------
    scenario_ : name, path, TOML text or Scenario
    controller : a name of CONTROLLERS, or your own controller object (called as Python at each control
        tick, or a LawController whose law is compiled into the loop)
    plant : "mujoco" (contact physics), "full" or "paper" (analytic models)
    robot : from load_robot (default: the built-in robot)
    duration_s : overrides the scenario's duration [s]
    engine : "auto", "compiled" or "python"
    mcap, rrd : write the episode to an MCAP log / a Rerun recording
    log_rate_hz : MCAP sample rate (default: every physics step)
    keep_samples : the most samples Result.episode's arrays hold (default 2 000 000, ~0.5 GB: every
        step of a run up to 2000 s at 1 kHz, every m-th step of a longer one); 0 keeps none (the
        summary is computed as the run goes either way, so memory stays flat at any duration)
    traceback : print your controller's traceback (file and line) to stderr if it raised; the episode
        ends there either way, with status "error" and the one-line reason in summary["error"]
    """
    sc = scenario_ if isinstance(scenario_, scenario.Scenario) else load_scenario(scenario_)
    if duration_s is not None:
        if not isinstance(duration_s, int | float) or not duration_s > 0:
            raise ValueError(f"duration_s {duration_s!r}: expected a number of seconds > 0")
        sc = scenario.replace_duration(sc, float(duration_s))
    if plant not in PLANTS:
        raise ValueError(f"plant {plant!r}: expected one of {', '.join(PLANTS)}")
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r}: expected one of {', '.join(ENGINES)}")
    robot = robot or load_robot()
    from wipmj.loop.engine import announce_compilation

    announce_compilation()  # a cold cache: said before anything compiles (the plant's settle does)
    the_plant = plants.make_plant(plant, robot.path, sc)
    timeline.check(sc, the_plant.dt, log_rate_hz)
    ctrl = make_controller(controller, Robot(robot.path, the_plant.params), sc)
    sinks = assembly.episode_sinks(robot.path, the_plant, ctrl, sc, mcap, log_rate_hz, rrd)
    if not isinstance(keep_samples, int) or keep_samples < 0:
        raise ValueError(f"keep_samples {keep_samples!r}: expected an integer >= 0")
    ep = run_episode(the_plant, ctrl, sc, sinks=sinks, engine=engine, keep=keep_samples)
    if traceback and ep.error_traceback:
        import sys

        sys.stderr.write(ep.error_traceback)
    summary = metrics.summarize(ep)
    for sink in sinks:
        sink.close(summary)
    return Result(ep, summary)


def batch_run(
    scenario_: str | Path | scenario.Scenario,
    controller: str | Any,
    variants: list[dict],
    robot: Robot | None = None,
    threads: int = 2,
) -> list[dict]:
    """Many MuJoCo episodes on `threads` threads; one summary per variant.

    controller : a name, "FILE.py:NAME", "package.module:NAME", or a class or factory (built for each
        variant's robot; a controller object is refused, it would be shared by every episode)
    variants : dicts of rider_mass_factor, com_height_factor, alpha0_deg, friction, gain_scale,
        initial_fraction (any subset; see ``wipmj sweep --help``).
    """
    sc = scenario_ if isinstance(scenario_, scenario.Scenario) else load_scenario(scenario_)
    controller = _buildable(controller, "batch_run")
    unknown = sorted({k for v in variants for k in v} - set(batch.VARIABLES))
    if unknown:
        raise ValueError(f"variants: unknown keys {', '.join(unknown)}; accepted: {', '.join(batch.VARIABLES)}")
    path = robot.path if robot else None
    return batch.run_batch(sc, controller, [batch.Variant(**v) for v in variants], path, nthread=threads)


def validate(
    suite: str = "paper",
    out: str | Path = "validate-out",
    robot: Robot | None = None,
    jobs: int = 2,
    controllers: list | None = None,
    figures: str | None = None,
) -> dict:
    """Run a validation suite (as ``wipmj validate --suite SUITE --out OUT --force [--controller C ...]
    [--figures F]``) and return its report.

    controllers : each a name, "FILE.py:NAME", "package.module:NAME", or a class or factory defined at
        the top level of a module (worker processes import it from there); default: the suite's own.
        The claims suite takes one, a controller of the paper's law.
    figures : "none", "failed" or "all": whose figures are drawn (default: the failed cases', all the
        claims' for the claims suite).

    Writes report.json, report.md, figures and logs to `out` like the command line; ValueError for
    an unknown suite or a model, scenario or controller it refuses.
    """
    from wipmj import output, plugins
    from wipmj.studies import FIGURES, study
    from wipmj.studies import claims as claim_checks
    from wipmj.studies import validate as suites

    if suite != "claims" and suite not in suites.SUITES:
        raise ValueError(f"suite {suite!r}: expected one of {', '.join(suites.SUITES)}, claims")
    if figures not in (None, *FIGURES):
        raise ValueError(f"figures {figures!r}: expected one of {', '.join(FIGURES)}")
    specs = None
    if controllers is not None:
        if isinstance(controllers, str) or not isinstance(controllers, list | tuple) or not controllers:
            raise ValueError(f"controllers {controllers!r}: expected a non-empty list of controllers")
        specs = [
            c if isinstance(c, str) else plugins.spec_of(c) for c in (_buildable(c, "validate") for c in controllers)
        ]
        for spec in specs:
            if plugins.is_plugin(spec) and (problem := plugins.problem(spec)):
                raise ValueError(problem)
        if suite == "claims" and len(specs) != 1:
            raise ValueError(f"controllers: the claims suite takes one, got {len(specs)}")
    model_path = str(robot.path) if robot is not None else None
    model.load_model(model_path)  # a model it cannot load fails before any work
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with output.exclusive(out, "out"):
        if suite == "claims":
            controller = specs[0] if specs else claim_checks.CONTROLLER
            claim_checks.check_controller(controller, model_path)
            study.claims(out, model_path=model_path, jobs=jobs, progress=None, controller=controller,
                         figures=figures or "all")  # fmt: skip
        else:
            study.forget_cases(out)
            study.validate(suite, out, model=model_path, jobs=jobs, progress=None, controllers=specs,
                           figures=figures or "failed")  # fmt: skip
    return json.loads((out / "report.json").read_text())  # as the file has it (JSON types, NaN as null)
