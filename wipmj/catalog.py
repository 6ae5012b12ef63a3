"""Controllers by name, built from the robot's parameters and a scenario's overrides."""

from __future__ import annotations

import dataclasses

from controllers import AdaptiveBackstepping, BacksteppingConfig, Lqr
from controllers.mpc import Mpc
from controllers.mrac import Mrac
from controllers.pid_cascade import PidCascade
from controllers.sliding_mode import SlidingMode
from controllers.speed_loop import SpeedLoop
from wipmj.robot import linear
from wipmj.robot.model import WipParams

DESCRIPTIONS = {
    "backstepping": "the paper's adaptive backstepping, eqs. (19)-(30), (39)-(50) as printed (typos fixed)",
    "backstepping-weighted": "ours: paper regressors, Lyapunov function weighted by m11 and varpi",
    "backstepping-safe": "the paper's law + estimate bounds, leakage and adaptation frozen under saturation",
    "backstepping-full": "ours: the weighted law with regressors exact for the full model",
    "backstepping-fixed": "the paper's law, adaptation off, exact (paper-model) parameters",
    "backstepping-speed": "the paper's law + an outer speed loop setting alpha_d (not in the paper)",
    "backstepping-normalised": "the paper's law with per-parameter adaptation gains scaled to each parameter",
    "lqr": "LQR on the linearised full model for tilt and speed, PD on heading",
    "sliding-mode": "sliding surfaces on tilt and heading, tanh boundary layer, the full model's equivalent control",
    "pid-cascade": "PI on speed setting the tilt, PID on tilt, PD on heading (the hobby robot's cascade)",
    "mrac": "model-reference adaptive: LQR's loop as the reference model, adaptive tilt and speed gains, PD on heading",
    "mpc": "linear MPC: the LQR cost over 0.5 s with the wheels' torque limit as a constraint (DAQP), PD on heading",
}
# What each backstepping controller sets on top of BacksteppingConfig() (the paper's law).
VARIANTS = {
    "backstepping": {},
    "backstepping-weighted": {"law": "weighted", "c4": 30.0, "gamma_tilt": 5.0},
    "backstepping-safe": {"bounds": True, "leakage": 0.05, "freeze_on_saturation": True},
    "backstepping-full": {"law": "full", "c4": 30.0, "gamma_heading": 0.05, "gamma_tilt": 0.002},
    "backstepping-fixed": {"adapt": False, "initial_fraction": 1.0},
    "backstepping-normalised": {"normalised_gains": True, "gamma_heading": 0.5, "gamma_tilt": 0.1},
}
CONTROLLERS = tuple(DESCRIPTIONS)


# (A, B) of x = [alpha, alpha_dot, v], u = tau2 [N] for the full model at upright rest (the LQR's,
# PID cascade's, MRAC's and MPC's design model; api.linearize gives it, and the heading's, to users).
linearise_forward_tilt = linear.forward_tilt


def name_problem(name: str) -> str | None:
    """What is wrong with a controller's name (None: a built-in or a plugin spec), in one line."""
    if name in DESCRIPTIONS or (":" in name and name.rpartition(":")[0] and name.rpartition(":")[2]):
        return None
    if name.endswith(".py"):
        return f"controller {name!r}: a plugin file needs the name of its class or factory: {name}:NAME"
    return (f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}, or your own as FILE.py:NAME or "
            "package.module:NAME")  # fmt: skip


def per_episode_problem(controller, what: str) -> str | None:
    """What stops `what` (batch_run, validate, a sweep) from building the controller anew for every
    episode, in one line (None: a name, a plugin spec, a class or a factory). A controller object is
    one episode's state; anything else that is no controller gets plugins.build's own line."""
    from wipmj import plugins

    if isinstance(controller, str):
        return name_problem(controller)
    if plugins.is_controller(controller):
        return (f"controller {getattr(controller, 'name', controller)!r}: {what} builds a controller for every "
                "episode; give its class or factory (or a name, FILE.py:NAME, package.module:NAME), "
                "not an object")  # fmt: skip
    if not callable(controller):
        try:
            plugins.build(controller, None)
        except plugins.PluginError as exc:
            return str(exc)
    return None


def make_controller(name, p: WipParams, overrides: dict | None = None):
    """A controller from any way to name one: a built-in name, a plugin spec (FILE.py:NAME,
    package.module:NAME), a class or factory called (params, config), or a controller object
    (returned as it is). Scenario [controller] overrides apply to the backstepping family, and are
    handed to a plugin."""
    from wipmj import plugins

    if not isinstance(name, str):
        return plugins.build(name, p, overrides)
    if plugins.is_plugin(name):
        return plugins.load(name, p, overrides)
    if problem := name_problem(name):
        raise ValueError(problem)
    from wipmj.scenario import SCHEMA, ScenarioError

    unknown = sorted(set(overrides or {}) - set(SCHEMA["controller"]))
    if unknown:
        raise ScenarioError(
            f"[controller] {', '.join(unknown)}: not a setting of {name} (accepted: {', '.join(SCHEMA['controller'])}; "
            "other keys are for a plugin controller)"
        )
    if name == "lqr":
        A, B = linearise_forward_tilt(p)
        return Lqr(A, B, p.m11_upright, name=name)
    if name == "pid-cascade":
        A, B = linearise_forward_tilt(p)
        return PidCascade(A, B, p.m11_upright, name=name)
    if name == "mrac":
        A, B = linearise_forward_tilt(p)
        return Mrac(A, B, Lqr(A, B, p.m11_upright).K, p.m11_upright, name=name)
    if name == "mpc":
        A, B = linearise_forward_tilt(p)
        return Mpc(A, B, p.m11_upright, p.R, p.D, p.tau_max, name=name)
    if name == "sliding-mode":
        return SlidingMode(p, name=name)
    if name == "backstepping-speed":
        inner = make_controller("backstepping", p, overrides)
        return SpeedLoop(inner, name=name)
    return AdaptiveBackstepping(p, backstepping_config(name, overrides), name=name)


def backstepping_config(name: str, overrides: dict | None = None) -> BacksteppingConfig:
    """The configuration of a backstepping controller by name, with a scenario's overrides."""
    base = VARIANTS["backstepping" if name == "backstepping-speed" else name]
    return dataclasses.replace(BacksteppingConfig(), **{**base, **(overrides or {})})
