"""A scenario's timeline in physics steps: the one place where its seconds become steps.

Both ways of running the loop read the same Timeline: an event happens, a fault window opens and
closes, the control period changes, on the same step in each. Events (payload, push, kick) fall on
the nearest step; a fault window [t_s, t_s + duration_s) holds on the steps whose time t = k dt
lies in it, and a fault from t_s on from the first such step (so t = k dt against the scenario's
seconds decides, as it reads). `check` holds the rates a scenario implies to what a loop can run.
"""

from __future__ import annotations

import dataclasses
import math

from numba.extending import register_jitable

NONE = -1  # the step of an event or fault window the scenario does not have


@dataclasses.dataclass(frozen=True)
class Timeline:
    steps: int  # physics steps in the episode
    control_every: int  # the control period in steps (control_rate_hz; 1: every step)
    payload: int  # the step the payload changes the body's mass
    push_on: int  # the step a push starts (its force in the body's heading) ...
    push_off: int  # ... and ends, at least one step later
    push_period: int  # steps between repeated pushes (0: once)
    kick_on: int  # the kick fault's start and end (lateral or forward)
    kick_off: int
    bias_on: int  # the IMU bias step, from this step on
    slip_on: int  # the encoder slip's window [slip_on, slip_off)
    slip_off: int
    sensor_on: int  # the sensor fault's window (dropout or freeze)
    sensor_off: int
    motor_on: int  # the weak or dead motor, from this step on
    rate_on: int  # the rate drop, from this step on ...
    rate_every: int  # ... to this control period in steps


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def first_step_at(t_s: float, dt: float) -> int:
    """The first step k whose time k dt is at or after t_s [s]."""
    k = max(0, math.ceil(t_s / dt))
    while k > 0 and (k - 1) * dt >= t_s:
        k -= 1
    while k * dt < t_s:
        k += 1
    return k


def control_period(rate_hz: float, dt: float) -> int:
    """Physics steps per control update at rate_hz (0: every step)."""
    return max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1


def build(scenario, dt: float) -> Timeline:
    """The Timeline of a scenario at physics step dt [s]."""
    f = scenario.faults
    payload, push, kick = scenario.payload, scenario.push, f.get("kick")
    bias, slip, sensor, motor, rate = (
        f.get(name) for name in ("imu_bias_step", "encoder_slip", "sensor_fault", "motor_fault", "rate_drop")
    )
    push_on = _steps(push["t_s"], dt) if push else NONE
    kick_on = _steps(kick["t_s"], dt) if kick else NONE
    every = control_period(scenario.run["control_rate_hz"], dt)

    def window(fault):
        if not fault:
            return NONE, NONE
        return first_step_at(fault["t_s"], dt), first_step_at(fault["t_s"] + fault["duration_s"], dt)

    return Timeline(
        steps=_steps(scenario.duration_s, dt),
        control_every=every,
        payload=_steps(payload["t_s"], dt) if payload else NONE,
        push_on=push_on,
        push_off=push_on + max(1, _steps(push["duration_s"], dt)) if push else NONE,
        push_period=_steps(push["period_s"], dt) if push else 0,
        kick_on=kick_on,
        kick_off=kick_on + max(1, _steps(kick["duration_s"], dt)) if kick else NONE,
        bias_on=first_step_at(bias["t_s"], dt) if bias else NONE,
        slip_on=window(slip)[0],
        slip_off=window(slip)[1],
        sensor_on=window(sensor)[0],
        sensor_off=window(sensor)[1],
        motor_on=first_step_at(motor["t_s"], dt) if motor else NONE,
        rate_on=first_step_at(rate["t_s"], dt) if rate else NONE,
        rate_every=max(every, control_period(rate["control_rate_hz"], dt)) if rate else every,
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


@register_jitable
def within(k: int, on: int, off: int) -> bool:
    """True on the steps of a window [on, off) (never for an absent one, on = NONE)."""
    return 0 <= on <= k < off


@register_jitable
def since(k: int, on: int) -> bool:
    """True from step `on` on (never for an absent one)."""
    return 0 <= on <= k
