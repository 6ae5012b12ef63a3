"""A scenario's timeline in physics steps: the one place where its seconds become steps.

Both ways of running the loop read the same Timeline: an event happens, a fault window opens and
closes, the control period changes, on the same step in each. Events (payload, push, kick) fall on
the nearest step; a fault window [t_s, t_s + duration_s) holds on the steps whose time t = k dt
lies in it, and a fault from t_s on from the first such step (so t = k dt against the scenario's
seconds decides, as it reads). `check` holds the duration and rates a scenario implies to what a
loop can run.
"""

from __future__ import annotations

import dataclasses
import math

from numba.extending import register_jitable

NONE = -1  # the step of an event or fault window the scenario does not have


@dataclasses.dataclass(frozen=True)
class Timeline:
    """The scenario's events and fault windows in steps, with their magnitudes: each field is the
    loop's setting of the same name (wipmj/loop/records.py, SETTINGS), copied there as it is."""

    steps: int  # physics steps in the episode
    control_every: int  # the control period in steps (control_rate_hz; 1: every step)
    payload_at: int = NONE  # the step the payload scales the body's mass and inertia ...
    payload_factor: float = 1.0  # ... by this factor
    push_on: int = NONE  # the step a push starts (its force in the body's heading) ...
    push_off: int = NONE  # ... and ends, at least one step later
    push_period: int = 0  # steps between repeated pushes (0: once)
    push_n: float = 0.0  # [N]
    kick_on: int = NONE  # the kick fault's start and end
    kick_off: int = NONE
    kick_n: float = 0.0  # [N]
    kick_lateral: int = 0  # 1: to the body's left, 0: along its heading
    bias_on: int = NONE  # the IMU bias step, from this step on
    bias_gyro: float = 0.0  # [rad/s] on each gyro axis
    bias_pitch_rad: float = 0.0  # the AHRS pitch error
    slip_on: int = NONE  # the encoder slip's window [slip_on, slip_off)
    slip_off: int = NONE
    slip_wheel: int = 0  # 0 left, 1 right
    gyro_limit_on: int = NONE  # the gyro's saturation, from this step on ...
    gyro_limit: float = 0.0  # ... at this magnitude [rad/s] on each axis
    sensor_on: int = NONE  # the sensor fault's window ...
    sensor_off: int = NONE
    sensor_zero: int = 0  # ... 1: dropout (readings 0), 0: freeze (the reading at its start)
    motor_on: int = NONE  # the weak or dead motor, from this step on
    motor_left: int = 0  # 1: the left wheel's, 0: the right's
    motor_factor: float = 1.0  # the torque it delivers, as a fraction
    rate_on: int = NONE  # the rate drop, from this step on ...
    rate_every: int = 1  # ... to this control period in steps
    delay: int = 0  # actuator delay in control periods
    excite_on: int = NONE  # the excitation's square waves, from this step on (scenario [excitation]) ...
    excite_period: int = 0  # ... the common wave's period in steps (the differential's: sqrt(2) times)
    excite_common: float = 0.0  # on both wheels, as a share of the motor limit
    excite_differential: float = 0.0  # + on the right wheel, - on the left, as a share of the limit
    imu_delay: int = 0  # the IMU's readings this many steps old ...
    enc_delay: int = 0  # ... and the encoders'
    imu_every: int = 1  # the IMU sampled every this many steps, held between ...
    enc_every: int = 1  # ... and the encoders


MAX_SENSOR_DELAY_STEPS = 10_000  # a history of that many sensor vectors is kept
MIN_LOG_RATE_HZ = 1e-3  # one message in 1000 s: slower would say nothing of a run


def check(scenario, dt: float, log_rate_hz: float | None = None) -> None:
    """ScenarioError for a duration shorter than one physics step, or a control or log rate above the
    physics rate (the loop cannot run faster than the physics it steps)."""
    from wipmj.scenario import ScenarioError

    if scenario.duration_s < dt:
        duration = scenario.duration_s
        raise ScenarioError(f"duration {duration:g} s is shorter than one physics step; expected >= {dt:g} s")
    rate = scenario.run["control_rate_hz"]
    if rate and rate > (1.0 / dt) * (1 + 1e-9):
        raise ScenarioError(f"control_rate_hz = {rate:g}: above the physics rate; expected <= {1.0 / dt:g} Hz")
    for key, value in (scenario.sensor_timing or {}).items():
        steps = value / dt
        whole = key in scenario.drawn or abs(steps - round(steps)) <= 1e-6 * max(1.0, steps)  # a draw is rounded
        if not whole or steps > MAX_SENSOR_DELAY_STEPS:
            raise ScenarioError(
                f"[sensor_timing] {key} = {value:g}: expected a whole number of physics steps of {dt:g} s, "
                f"at most {MAX_SENSOR_DELAY_STEPS * dt:g} s"
            )
    if log_rate_hz is not None and (problem := log_rate_problem(log_rate_hz, dt)):
        raise ScenarioError(problem)


def log_rate_problem(log_rate_hz: float, dt: float) -> str:
    """What is wrong with a log rate at physics step dt ("" if nothing)."""
    if not MIN_LOG_RATE_HZ <= log_rate_hz <= (1.0 / dt) * (1 + 1e-9):
        return f"--log-rate {log_rate_hz:g}: expected {MIN_LOG_RATE_HZ:g} ... {1.0 / dt:g} Hz"
    return ""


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
    """The Timeline of a scenario at physics step dt [s] (ScenarioError for rates it cannot run: check)."""
    check(scenario, dt)
    f = scenario.faults
    every = control_period(scenario.run["control_rate_hz"], dt)
    t = {"steps": _steps(scenario.duration_s, dt), "control_every": every, "rate_every": every}
    if payload := scenario.payload:
        t.update(payload_at=_steps(payload["t_s"], dt), payload_factor=payload["mass_factor"])
    if push := scenario.push:
        on = _steps(push["t_s"], dt)
        t.update(push_on=on, push_off=on + max(1, _steps(push["duration_s"], dt)),
                 push_period=_steps(push["period_s"], dt), push_n=push["force_n"])  # fmt: skip
    if kick := f.get("kick"):
        on = _steps(kick["t_s"], dt)
        t.update(kick_on=on, kick_off=on + max(1, _steps(kick["duration_s"], dt)), kick_n=kick["force_n"],
                 kick_lateral=int(kick["lateral"]))  # fmt: skip
    if bias := f.get("imu_bias_step"):
        t.update(bias_on=first_step_at(bias["t_s"], dt), bias_gyro=bias["gyro_rad_s"],
                 bias_pitch_rad=math.radians(bias["pitch_deg"]))  # fmt: skip
    if slip := f.get("encoder_slip"):
        t.update(zip(("slip_on", "slip_off"), _window(slip, dt)), slip_wheel=int(slip["wheel"] == "right"))
    if gyro := f.get("gyro_saturation"):
        t.update(gyro_limit_on=first_step_at(gyro["t_s"], dt), gyro_limit=gyro["limit_rad_s"])
    if sensor := f.get("sensor_fault"):
        t.update(zip(("sensor_on", "sensor_off"), _window(sensor, dt)), sensor_zero=int(sensor["mode"] == "zero"))
    if motor := f.get("motor_fault"):
        t.update(motor_on=first_step_at(motor["t_s"], dt), motor_left=int(motor["wheel"] == "left"),
                 motor_factor=motor["torque_factor"])  # fmt: skip
    if rate := f.get("rate_drop"):
        t.update(
            rate_on=first_step_at(rate["t_s"], dt), rate_every=max(every, control_period(rate["control_rate_hz"], dt))
        )
    if ex := f.get("excitation"):
        t.update(excite_on=first_step_at(ex["t_s"], dt), excite_period=max(2, _steps(ex["period_s"], dt)),
                 excite_common=ex["common_of_limit"], excite_differential=ex["differential_of_limit"])  # fmt: skip
    if delay := f.get("actuator_delay"):
        t.update(delay=delay["periods"])
    if timing := scenario.sensor_timing:
        t.update(imu_delay=_steps(timing["imu_delay_s"], dt), enc_delay=_steps(timing["encoder_delay_s"], dt),
                 imu_every=max(1, _steps(timing["imu_interval_s"], dt)),
                 enc_every=max(1, _steps(timing["encoder_interval_s"], dt)))  # fmt: skip
    return Timeline(**t)


def _window(fault: dict, dt: float) -> tuple[int, int]:
    """The steps [on, off) of a fault window t_s <= k dt < t_s + duration_s."""
    return first_step_at(fault["t_s"], dt), first_step_at(fault["t_s"] + fault["duration_s"], dt)


def settings(tl: Timeline) -> dict:
    """The loop's settings of the timeline (wipmj/loop/records.py: the same names)."""
    out = dataclasses.asdict(tl)
    del out["steps"]
    return out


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
def square(k: int, period: int) -> float:
    """+1 for the first half of each period of steps from k = 0, -1 for the second."""
    return 1.0 if (2 * (k % period)) < period else -1.0


@register_jitable
def within(k: int, on: int, off: int) -> bool:
    """True on the steps of a window [on, off) (never for an absent one, on = NONE)."""
    return 0 <= on <= k < off


@register_jitable
def since(k: int, on: int) -> bool:
    """True from step `on` on (never for an absent one)."""
    return 0 <= on <= k
