"""Scenarios as TOML files: built-ins in wipmj/scenarios/, or a user's file.

Every key is checked (unknown keys, types, signs, NaN) and a bad one raises
ScenarioError naming the key, the value and what is accepted.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from wipmj import randomise
from wipmj.robot.sensors import SensorNoise

BUILTIN_DIR = Path(__file__).resolve().parent / "scenarios"


class ScenarioError(ValueError):
    """A scenario name or file that cannot be used."""


# section -> key -> (kind, default); kinds: "real" any finite number, "pos" > 0, "nonneg" >= 0,
# "int_nonneg", "bool", "str".
SCHEMA: dict[str, dict[str, tuple[str, object]]] = {
    "": {"name": ("str", ""), "description": ("str", ""), "duration_s": ("pos", 20.0)},
    "initial": {
        "theta_rad": ("real", 0.0),
        "s_m": ("real", 0.0),
        "alpha_deg": ("real", 0.0),
        "omega_rad_s": ("real", 0.0),
        "v_m_s": ("real", 0.0),
        "alpha_dot_rad_s": ("real", 0.0),
    },
    "reference": {
        "theta0_rad": ("real", 0.0),
        "theta_rate_rad_s": ("real", 0.0),
        "alpha_deg": ("real", 0.0),
        "v_d_m_s": ("real", 0.0),
    },
    "run": {"control_rate_hz": ("nonneg", 0.0), "fall_limit_deg": ("pos", 45.0), "seed": ("int_nonneg", 0)},
    "sensors": {
        "gyro_noise_rad_s": ("nonneg", 0.0),
        "gyro_bias_rad_s": ("real", 0.0),
        "pitch_noise_deg": ("nonneg", 0.0),
        "pitch_bias_deg": ("real", 0.0),
        "encoder_counts_per_rev": ("int_nonneg", 0),
        "encoder_rate_noise_rad_s": ("nonneg", 0.0),
    },
    # Each sensor's own latency and sampling (the IMU: gyro, orientation, accelerometer; the encoders):
    # a reading delay_s old, held between samples every interval_s (0: every step). Whole physics steps.
    "sensor_timing": {
        "imu_delay_s": ("nonneg", 0.0),
        "encoder_delay_s": ("nonneg", 0.0),
        "imu_interval_s": ("nonneg", 0.0),
        "encoder_interval_s": ("nonneg", 0.0),
    },
    # slope_deg: the floor inclined, rising along the initial heading (MuJoCo only; docs/model.md);
    # with ramp_from_m, flat up to that distance ahead and inclined from there on (a change of slope).
    # roughness_m: rough ground, a seeded heightfield of that RMS height whose bumps are about
    # roughness_length_m across, flat within 0.5 m of the start (MuJoCo only).
    "ground": {
        "friction": ("pos", None),
        "slope_deg": ("real", 0.0),
        "ramp_from_m": ("pos", None),
        "roughness_m": ("nonneg", 0.0),
        "roughness_length_m": ("pos", 0.3),
        "roughness_seed": ("int_nonneg", 0),
    },
    # The gearbox between each motor and its wheel (MuJoCo only for backlash and friction: docs/model.md):
    # free play of backlash_rad at the wheel (MuJoCo's two coincident hinges, the second limited to
    # +-backlash_rad / 2), dry gear friction friction_nm at the wheel (the motor hinge's frictionloss),
    # and the rotor's inertia as the wheel feels it, N^2 J_m (the hinge's armature; default: the model's).
    "drivetrain": {
        "backlash_rad": ("nonneg", 0.0),
        "friction_nm": ("nonneg", 0.0),
        "rotor_inertia_kg_m2": ("nonneg", None),
    },
    "payload": {"t_s": ("nonneg", 0.0), "mass_factor": ("pos", 1.0)},
    # period_s > 0 repeats the push every period_s from t_s on (a soak run's disturbances); 0: once.
    "push": {"t_s": ("nonneg", 0.0), "duration_s": ("pos", 0.1), "force_n": ("real", 0.0), "period_s": ("nonneg", 0.0)},
    # Faults (docs/faults.md): sensor dropout/freeze, IMU bias step, a weak or dead motor, actuator delay,
    # control-rate drop, a kick (optionally lateral, while turning), a step in the ground.
    "sensor_fault": {"t_s": ("nonneg", 0.0), "duration_s": ("pos", 0.5), "mode": ("sensor_mode", "freeze")},
    "imu_bias_step": {"t_s": ("nonneg", 0.0), "pitch_deg": ("real", 0.0), "gyro_rad_s": ("real", 0.0)},
    "motor_fault": {"t_s": ("nonneg", 0.0), "wheel": ("wheel", "left"), "torque_factor": ("nonneg", 0.0)},
    "actuator_delay": {"periods": ("int_nonneg", 0)},
    "rate_drop": {"t_s": ("nonneg", 0.0), "control_rate_hz": ("pos", 100.0)},
    "kick": {"t_s": ("nonneg", 0.0), "duration_s": ("pos", 0.1), "force_n": ("real", 0.0), "lateral": ("bool", True)},
    # A wheel's encoder slips on its shaft for duration_s: it reads no motion, and then lags by what it missed.
    "encoder_slip": {"t_s": ("nonneg", 0.0), "duration_s": ("pos", 0.5), "wheel": ("wheel", "left")},
    # The gyro's measurement range (a MEMS gyro's full scale: 250 deg/s = 4.36 rad/s): from t_s each axis
    # reads at most limit_rad_s in magnitude.
    "gyro_saturation": {"t_s": ("nonneg", 0.0), "limit_rad_s": ("pos", 4.36)},
    "obstacle": {"distance_m": ("pos", 1.0), "height_m": ("pos", 0.02), "length_m": ("pos", 0.3)},
    # A known torque added to the controller's wheel commands from t_s on, for system identification
    # (docs/identify.md): square waves, common_of_limit x the motor limit on both wheels (tilt and
    # forward) with period_s, differential_of_limit x it opposite on the two (yaw) with period
    # sqrt(2) period_s; a share of the limit, so that one scenario suits every robot. In /control.
    "excitation": {
        "t_s": ("nonneg", 0.0),
        "common_of_limit": ("fraction", 0.0),
        "differential_of_limit": ("fraction", 0.0),
        "period_s": ("pos", 0.5),
    },  # fmt: skip
    # What validate checks (docs/validation.md); each key overrides what the scenario's content implies.
    "checks": {
        "converge": ("bool", None),
        "settle": ("bool", None),
        "rms_tilt_deg": ("pos", None),
        "rolling": ("bool", None),
    },
    "controller": {
        "c1": ("pos", None),
        "c2": ("pos", None),
        "c3": ("pos", None),
        "c4": ("pos", None),
        "gamma_heading": ("nonneg", None),
        "gamma_tilt": ("nonneg", None),
        "initial_fraction": ("nonneg", None),
        "normalised_gains": ("bool", None),
        "bounds": ("bool", None),
        "leakage": ("nonneg", None),
        "freeze_on_saturation": ("bool", None),
    },
}

FAULT_SECTIONS = ("sensor_fault", "imu_bias_step", "encoder_slip", "gyro_saturation", "motor_fault", "actuator_delay",
                  "rate_drop", "kick", "obstacle", "excitation")  # fmt: skip

# Magnitudes beyond these are no physical setting (1e9 s is 30 years) and would overflow or allocate
# without bound downstream; a positive setting below MIN_POSITIVE is a typo for 0, or an overflow.
MAX_MAGNITUDE = 1e9
MIN_POSITIVE = 1e-9
MAX_INT = {"actuator_delay.periods": 10_000}  # a queue of that many commands is allocated
ACCEPTED = {
    "real": f"a finite number of magnitude <= {MAX_MAGNITUDE:g}",
    "pos": f"a number from {MIN_POSITIVE:g} to {MAX_MAGNITUDE:g}",
    "nonneg": f"0, or a number from {MIN_POSITIVE:g} to {MAX_MAGNITUDE:g}",
    "int_nonneg": f"an integer from 0 to {MAX_MAGNITUDE:.0f}",
    "fraction": "a number from 0 to 1",
    "bool": "true or false",
    "str": "a string",
    "sensor_mode": "'freeze' (hold the last reading) or 'zero' (readings drop to 0)",
    "wheel": "'left' or 'right'",
}
CHOICES = {"sensor_mode": ("freeze", "zero"), "wheel": ("left", "right")}


MAX_SLOPE_DEG = 45.0  # a floor, not a wall: the robot stands on it
MAX_BACKLASH_RAD = 0.5  # 29 deg of free play at the wheel
MAX_ROUGHNESS_M = 0.5  # RMS height of rough ground: beyond it, terrain for a climber, not a floor


def defaults(section: str) -> dict:
    """Every key of a SCHEMA section with its default (None where it has none)."""
    return {k: d for k, (_, d) in SCHEMA[section].items()}


SLIP_FRICTION = 0.2  # below this ground friction the wheels are expected to slip (docs/validation.md)


@dataclasses.dataclass(frozen=True)
class Checks:
    """What validate asks of a controller in a scenario, decided by the scenario's content (or [checks])."""

    converge: bool  # converged by metrics.CONVERGE_BY_S and within the motor limit: the paper's claim
    settle: bool  # settled over the last validate.SETTLE_WINDOW_S: a disturbance or fault is rejected
    rms_tilt_deg: float | None  # RMS tilt over the last 5 s at most this: balancing usefully on noisy sensors
    rolling: bool  # the wheels roll: the full model must follow physics; False: physics must depart (slip)


def implied_checks(
    friction, payload, push, faults, sensors: SensorNoise, table: dict | None, shaped_floor: bool = False
) -> Checks:
    """Checks from the content: slip on a slippery floor, settling after events and faults, an RMS bound
    on noisy sensors, convergence in the nominal case (not on a slope or rough ground: on a slope alpha = 0
    is no equilibrium, docs/model.md); a [checks] table overrides any of them."""
    slip = friction is not None and friction < SLIP_FRICTION
    disturbed = bool(payload or push or faults)
    noisy = not sensors.ideal
    derived = {
        "converge": not (slip or disturbed or noisy or shaped_floor),
        "settle": disturbed and not slip,
        "rms_tilt_deg": 1.0 if noisy else None,
        "rolling": not slip,
    }
    return Checks(**{**derived, **(table or {})})


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario; optional sections are None when absent."""

    name: str
    description: str
    duration_s: float
    zeta0: np.ndarray
    zeta_dot0: np.ndarray
    reference: dict
    run: dict
    sensors: SensorNoise
    friction: float | None
    slope_deg: float  # the floor's incline, rising along the initial heading [deg]; 0: flat
    ground: dict  # [ground]'s ramp_from_m (None: the whole floor inclined), roughness_m, _length_m, _seed
    payload: dict | None
    push: dict | None
    controller: dict
    faults: dict  # section name -> validated table, for the fault sections present
    sensor_timing: dict | None  # [sensor_timing]: the IMU's and encoders' latency and sampling
    drivetrain: dict | None  # [drivetrain]: backlash, gear friction, rotor inertia
    checks: Checks
    source_text: str
    source: str
    randomise: dict | None = None  # [randomise]: parameter -> distribution (wipmj/randomise.py)
    drawn: dict = dataclasses.field(default_factory=dict)  # this episode's drawn values (randomise.resolve)

    @property
    def shaped_floor(self) -> bool:
        """The floor is not flat (a slope, a ramp, rough ground): MuJoCo alone runs it."""
        return bool(self.slope_deg or self.ground.get("roughness_m"))


def _check_value(where: str, kind: str, value: object) -> object:
    ok = False
    if kind == "str":
        ok = isinstance(value, str)
    elif kind in CHOICES:
        ok = value in CHOICES[kind]
    elif kind == "bool":
        ok = isinstance(value, bool)
    elif kind == "int_nonneg":
        limit = next((n for key, n in MAX_INT.items() if where.endswith(f"'{key}'")), MAX_MAGNITUDE)
        ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= limit
        if not ok and isinstance(value, int) and limit != MAX_MAGNITUDE and value > limit:
            raise ScenarioError(f"{where} = {_short(value)}: expected an integer from 0 to {limit}")
    elif isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) <= MAX_MAGNITUDE:
        tiny = 0 < abs(value) < MIN_POSITIVE
        ok = not math.isnan(value) and (
            kind == "real"
            or (kind == "pos" and value > 0 and not tiny)
            or (kind == "nonneg" and value >= 0 and not tiny)
            or (kind == "fraction" and 0 <= value <= 1)
        )
    if not ok:
        raise ScenarioError(f"{where} = {_short(value)}: expected {ACCEPTED[kind]}")
    return float(value) if kind in ("real", "pos", "nonneg", "fraction") else value


def _short(value: object) -> str:
    """repr, cut to one readable line (a 400-digit integer is shown by its length)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}... ({len(text)} characters)"


def _section(doc: dict, section: str, source: str) -> dict | None:
    spec = SCHEMA[section]
    raw = {k: v for k, v in doc.items() if not isinstance(v, dict)} if section == "" else doc.get(section)
    if raw is None:
        return None
    prefix = f"{section}." if section else ""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: '{section}' = {raw!r}: expected a table [{section}]")
    out = {}
    for key, value in raw.items():
        if key not in spec and section == "controller":  # a plugin's own setting: checked when it is built
            if not isinstance(value, (bool, int, float, str)):
                raise ScenarioError(
                    f"{source}: 'controller.{key}' = {value!r}: expected a number, true/false or a string"
                )
            out[key] = value
            continue
        if key not in spec:
            raise ScenarioError(
                f"{source}: unknown key '{prefix}{key}' (accepted in [{section or 'top level'}]: {', '.join(spec)})"
            )
        out[key] = _check_value(f"{source}: '{prefix}{key}'", spec[key][0], value)
    known = {k: out.get(k, default) for k, (_, default) in spec.items() if k in out or default is not None}
    return {**known, **{k: v for k, v in out.items() if k not in spec}}


def parse(text: str, source: str = "<scenario>") -> Scenario:
    """Validate TOML text into a Scenario."""
    if not text.strip():
        raise ScenarioError(f"{source}: empty scenario file (expected TOML with at least duration_s)")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML for a scenario: arrays or tables nested too deep") from None
    unknown = [k for k, v in doc.items() if isinstance(v, dict) and k not in SCHEMA and k != "randomise"]
    if unknown:
        names = ", ".join([*(f"[{s}]" for s in SCHEMA if s), "[randomise]"])
        raise ScenarioError(f"{source}: unknown section [{unknown[0]}] (accepted: {names})")
    top = _section(doc, "", source)
    init = _section(doc, "initial", source) or _section({"initial": {}}, "initial", source)
    ref = _section(doc, "reference", source) or _section({"reference": {}}, "reference", source)
    run = _section(doc, "run", source) or _section({"run": {}}, "run", source)
    noise = _section(doc, "sensors", source) or {}
    ground = _section(doc, "ground", source)
    if ground is not None:
        ground = {**defaults("ground"), **ground}  # every key, None where it has no default
    sensors = SensorNoise(**noise, seed=run["seed"])
    payload, push = _section(doc, "payload", source), _section(doc, "push", source)
    if push and 0 < push["period_s"] <= push["duration_s"]:
        raise ScenarioError(
            f"{source}: [push] period_s = {push['period_s']:g}: expected 0 (once) or more than duration_s = "
            f"{push['duration_s']:g}"
        )
    faults = {k: v for k in FAULT_SECTIONS if (v := _section(doc, k, source)) is not None}
    friction = ground.get("friction") if ground else None
    slope_deg = ground["slope_deg"] if ground else 0.0
    if abs(slope_deg) >= MAX_SLOPE_DEG:
        raise ScenarioError(
            f"{source}: [ground] slope_deg = {slope_deg:g}: expected a slope of magnitude below {MAX_SLOPE_DEG:g} deg"
        )
    if friction is not None and math.tan(math.radians(abs(slope_deg))) > friction:
        raise ScenarioError(
            f"{source}: [ground] slope_deg = {slope_deg:g}: steeper than friction = {friction:g} holds (tan(slope) > "
            f"friction); expected at most {math.degrees(math.atan(friction)):.1f} deg"
        )
    drivetrain = _section(doc, "drivetrain", source)
    if drivetrain is not None:
        drivetrain = {**defaults("drivetrain"), **drivetrain}
    if drivetrain and drivetrain["backlash_rad"] > MAX_BACKLASH_RAD:
        raise ScenarioError(
            f"{source}: [drivetrain] backlash_rad = {drivetrain['backlash_rad']:g}: expected at most "
            f"{MAX_BACKLASH_RAD:g} rad (free play of a gearbox, not a loose wheel)"
        )
    if ground and ground["ramp_from_m"] is not None and not slope_deg:
        raise ScenarioError(
            f"{source}: [ground] ramp_from_m = {ground['ramp_from_m']:g} without a slope_deg to ramp to"
        )
    if ground and ground["roughness_m"] and (slope_deg or faults.get("obstacle")):
        raise ScenarioError(f"{source}: [ground] roughness_m with a slope_deg or an [obstacle]: use one floor shape")
    if ground and ground["roughness_m"] > MAX_ROUGHNESS_M:
        raise ScenarioError(
            f"{source}: [ground] roughness_m = {ground['roughness_m']:g}: expected at most {MAX_ROUGHNESS_M:g} m"
        )
    spread = None
    if "randomise" in doc:
        try:
            spread = randomise.parse(doc["randomise"], source)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    sc = Scenario(
        name=top["name"] or Path(source).stem,
        description=top["description"],
        duration_s=top["duration_s"],
        zeta0=np.array([init["theta_rad"], init["s_m"], math.radians(init["alpha_deg"])]),
        zeta_dot0=np.array([init["omega_rad_s"], init["v_m_s"], init["alpha_dot_rad_s"]]),
        reference=ref,
        run=run,
        sensors=sensors,
        friction=friction,
        slope_deg=slope_deg,
        ground={k: v for k, v in (ground or defaults("ground")).items() if k not in ("friction", "slope_deg")},
        payload=payload,
        push=push,
        controller=_section(doc, "controller", source) or {},
        faults=faults,
        sensor_timing=_section(doc, "sensor_timing", source),
        drivetrain=drivetrain,
        checks=implied_checks(
            friction,
            payload,
            push,
            faults,
            sensors,
            _section(doc, "checks", source),
            bool(slope_deg or (ground or {}).get("roughness_m")),
        ),
        source_text=text,
        source=source,
        randomise=spread,
    )
    return randomise.resolve(sc, 0)  # episode 0's draw (run, validate); sweep and Gymnasium draw their own


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with wipmj."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def load(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    path = Path(name_or_path)
    if name_or_path in builtin_names():
        path = BUILTIN_DIR / f"{name_or_path}.toml"
    elif not (path.suffix == ".toml" or path.exists()):
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}; built-ins: {', '.join(builtin_names())} (or a .toml path)"
        )
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc}") from None
    return parse(text, str(path))


def reference_trajectory(sc: Scenario):
    """The scenario's desired trajectory (controllers.reference.RampHeading)."""
    from controllers.reference import RampHeading

    r = sc.reference
    return RampHeading(
        theta0_rad=r["theta0_rad"],
        rate_rad_s=r["theta_rate_rad_s"],
        alpha_rad=math.radians(r["alpha_deg"]),
        v_d_m_s=r["v_d_m_s"],
    )


def replace_duration(sc: Scenario, duration_s: float) -> Scenario:
    """The same scenario with another duration [s]; its source text (logged with the run) says so too."""
    lines = sc.source_text.splitlines()
    setting = f"duration_s = {duration_s!r}  # overridden for this run"
    in_string = None  # the delimiter of the multi-line string a line is inside, if any
    for i, line in enumerate(lines):
        if in_string is None and line.lstrip().startswith("["):
            lines.insert(0, setting)  # no top-level duration_s before the first table
            break
        if in_string is None and re.match(r"\s*duration_s\s*=", line):
            lines[i] = setting
            break
        for delimiter in ('"""', "'''"):
            if line.count(delimiter) % 2 and in_string in (None, delimiter):
                in_string = None if in_string else delimiter
    else:
        lines.insert(0, setting)
    text = "\n".join(lines) + "\n"
    if parse(text, sc.source).duration_s != duration_s:  # the logged text must be the scenario as run
        raise ScenarioError(f"{sc.source}: cannot set duration_s in its text; write duration_s = ... at the top")
    return dataclasses.replace(sc, duration_s=duration_s, source_text=text)


def from_source(source) -> Scenario:
    """A scenario from a built-in name ("paper"), a .toml path (str or Path), or TOML text (anything
    with a newline): api.load_scenario, and the Gymnasium env's scenario argument."""
    if isinstance(source, Path):
        return load(str(source))
    if not isinstance(source, str):
        raise TypeError(f"source: expected a scenario name, a path or TOML text, got {type(source).__name__}")
    if "\n" in source:
        return parse(source, "<text>")
    return load(source)
