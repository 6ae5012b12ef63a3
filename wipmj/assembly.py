"""Assembly below the CLI: the plant, controller and sinks of one episode, built from names and a scenario.

cli.py, validate.py, claims.py, bench.py and the tests build episodes here, so the pipeline is put
together in one place (docs/architecture.md).
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path

from wipmj import catalog
from wipmj.loop import timeline
from wipmj.robot import motor, plants


def true_estimates(ctrl) -> list[float | None]:
    """What each declared state of the controller estimates (upright), None where nothing is (a filter)."""
    inner = getattr(ctrl, "inner", ctrl)
    truth = [float(v) for v in getattr(inner, "true_state", [])]
    return truth + [None] * (len(ctrl.state_names) - len(truth))


def figure_context(plant, ctrl) -> dict:
    """plots.plot_episodes' keyword arguments for episodes of this plant and controller: the wheel torque
    limit of the robot's MJCF (the mixer's tau_max) and what each controller state estimates."""
    return {"tau_max": float(plant.params.tau_max), "true_values": dict(zip(ctrl.state_names, true_estimates(ctrl)))}


def weak_motor_warning(p, scenario) -> str:
    """A line when the motors at stall cannot hold the body at the initial tilt ('' if they can): both
    wheels' torque at rest, min(limit, the motor's curve at 0 rad/s), under the gravity torque about
    the axle, M g L sin(alpha0) (docs/model.md, "Motors"). Physics, not bad input: the run goes on."""
    stall = min(p.tau_max, motor.envelope(0.0, *p.motor)[1])
    need = p.M * p.g * p.L * abs(math.sin(float(scenario.zeta0[2])))
    if 2 * stall >= need:
        return ""
    return (
        f"the motors give 2 x {stall:.3g} N m at stall, below the gravity torque {need:.3g} N m at the initial "
        f"tilt {math.degrees(float(scenario.zeta0[2])):.1f} deg: they cannot hold the body still there; only driving "
        "the wheels under it can bring it up (wipmj roa: from where a controller does)"
    )


def build(
    plant_name: str, model_path, controller_name: str, scenario, overrides: dict | None = None, timestep_divisor=1
):
    """(plant, controller) for one episode: the plant from the MJCF (with the scenario's obstacle),
    the controller from the robot's parameters and the scenario's [controller] table (+ overrides).
    A cold compile cache is said here, before the plant's own compiled parts load (docs/performance.md)."""
    from wipmj.loop.engine import announce_compilation

    announce_compilation()
    plant = plants.make_plant(plant_name, model_path, scenario, timestep_divisor)
    timeline.check(scenario, plant.dt)
    if warning := weak_motor_warning(plant.params, scenario):
        sys.stderr.write(f"wipmj: warning: {warning}\n")
    ctrl = catalog.make_controller(controller_name, plant.params, {**scenario.controller, **(overrides or {})})
    return plant, ctrl


@functools.lru_cache(maxsize=8)
def _robot_geometry(xml_path: str, mtime_ns: int, size: int):
    """(shapes, wheel offsets) of the robot in an MJCF file, per file as it is on disk (a study's
    worker logs hundreds of episodes of the same few files)."""
    from wipmj.robot import geometry, model

    mj = model.load_model(xml_path)
    return geometry.robot_shapes(mj), geometry.wheel_offsets(mj)


def episode_sinks(
    model_path, plant, ctrl, sc, mcap_path=None, log_rate=None, rrd_path=None, spawn=False, connect=None, foxglove=None,
    start_ns=0,
) -> list:  # fmt: skip
    """The MCAP log and/or live Foxglove server (foxglove=(host, port)) of one episode, and/or its
    Rerun stream (each optional); start_ns: the logs' time of the episode's start (0, or wall-clock)."""
    from wipmj.loop.events import EventDetector
    from wipmj.robot import model

    sinks = []
    if not (mcap_path or foxglove or rrd_path or spawn or connect):
        return sinks
    xml_path = Path(model_path) if model_path else model.DEFAULT_MODEL
    stat = xml_path.stat()
    shapes, offsets = _robot_geometry(str(xml_path), stat.st_mtime_ns, stat.st_size)
    tl = timeline.build(sc, plant.dt)  # the events' steps, for each sink's detector
    if mcap_path or foxglove:
        from wipmj.logs.mcaplog import FoxgloveSink

        every = max(1, int(round(1.0 / (log_rate * plant.dt)))) if log_rate else 1
        meta = {
            "plant": plant.name,
            "controller": ctrl.name,
            "scenario": sc.name,
            "seed": sc.run["seed"],
            "model_path": str(xml_path),
            **({"randomised": json.dumps(sc.drawn)} if sc.drawn else {}),  # [randomise]'s values of this episode
        }
        sinks.append(
            FoxgloveSink(
                mcap_path,
                dt=plant.dt,
                scenario_text=sc.source_text,
                model_xml=xml_path.read_text(encoding="utf-8"),
                shapes=shapes,
                wheel_offsets=offsets,
                estimate_names=ctrl.state_names,
                true_estimates=true_estimates(ctrl),
                meta=meta,
                log_every=every,
                serve=foxglove,
                events=EventDetector(tl, plant.dt),
                start_ns=start_ns,
            )
        )
    if rrd_path or spawn or connect:
        from wipmj.logs import rerun_view

        rec = rerun_view.open_stream(
            f"wipmj/{sc.name}", rrd=str(rrd_path) if rrd_path else None, spawn=spawn, connect=connect
        )
        events = EventDetector(tl, plant.dt)  # its own detector: one hands each event out once
        sinks.append(
            rerun_view.RerunSink(rec, shapes, offsets, ctrl.state_names, plant.dt, true_estimates(ctrl), events=events)
        )
    return sinks
