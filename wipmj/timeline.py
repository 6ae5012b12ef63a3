"""A scenario's events in physics steps: the one place where their seconds become steps.

Both engines read the same Timeline and ask `pulse` when a push or a kick starts and ends, so an
event happens on the same step in each. (The faults that hold from a time on, or within a window
— sensor faults, the IMU bias step, a motor fault, a rate drop — compare the step's time
t = k dt with their seconds, in both engines alike.)
"""

from __future__ import annotations

import dataclasses

from numba.extending import register_jitable

NONE = -1  # the step of an event the scenario does not have


@dataclasses.dataclass(frozen=True)
class Timeline:
    steps: int  # physics steps in the episode
    payload: int  # the step the payload changes the body's mass
    push_on: int  # the step a push starts (its force in the body's heading) ...
    push_off: int  # ... and ends, at least one step later
    push_period: int  # steps between repeated pushes (0: once)
    kick_on: int  # the kick fault's start and end (lateral or forward)
    kick_off: int


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def build(scenario, dt: float) -> Timeline:
    """The Timeline of a scenario at physics step dt [s]."""
    payload, push, kick = scenario.payload, scenario.push, scenario.faults.get("kick")
    push_on = _steps(push["t_s"], dt) if push else NONE
    kick_on = _steps(kick["t_s"], dt) if kick else NONE
    return Timeline(
        steps=_steps(scenario.duration_s, dt),
        payload=_steps(payload["t_s"], dt) if payload else NONE,
        push_on=push_on,
        push_off=push_on + max(1, _steps(push["duration_s"], dt)) if push else NONE,
        push_period=_steps(push["period_s"], dt) if push else 0,
        kick_on=kick_on,
        kick_off=kick_on + max(1, _steps(kick["duration_s"], dt)) if kick else NONE,
    )


@register_jitable
def pulse(k: int, on: int, off: int, period: int) -> int:
    """1 on the step a pulse (a push, a kick) starts, -1 on the step it ends, else 0; with period > 0
    the pulse repeats every period steps from `on`."""
    if period > 0 and k >= on >= 0:
        k = on + (k - on) % period
    if k == on:
        return 1
    if k == off:
        return -1
    return 0
