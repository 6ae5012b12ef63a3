"""The physical parameters `wipmj identify` can fit, each written into an MjSpec by name.

A parameter's name is its WipParams field (wipmj/robot/model.py), so the value a fit starts from and
the true value of a model variant are both read by extract_params, not by this module. Each one is
written into the MJCF through mujoco.sysid's Parameter modifier: the pendulum body gets an explicit
<inertial> (mass, CoM, principal inertia) so that M, L, Iyy and Izz can move independently of its
geoms; B, armature and gear are set on both wheels alike (extract_params refuses a robot whose
wheels differ), mu on every geom of the wheel-ground contact.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from mujoco import sysid

from wipmj.robot.model import ACTUATORS, BODY, WHEELS, WipParams, extract_params, ground_and_wheel_geoms


@dataclasses.dataclass(frozen=True)
class Physical:
    name: str  # a WipParams field
    unit: str
    what: str
    floor: float  # upper bound when the base value is 0 (e.g. no armature): a physically large value


PHYSICAL = {
    p.name: p
    for p in (
        Physical("M", "kg", "body mass (the pendulum, wheels excluded)", 1.0),
        Physical("L", "m", "CoM height above the axle", 1.0),
        Physical("Iyy", "kg m^2", "pitch inertia about the CoM", 1.0),
        Physical("Izz", "kg m^2", "yaw inertia about the CoM", 1.0),
        Physical("B", "N m s/rad", "viscous friction at each wheel hinge", 1.0),
        Physical("armature", "kg m^2", "rotor inertia at each wheel hinge (reflected)", 0.1),
        Physical("mu", "-", "wheel-ground sliding friction coefficient", 2.0),
        Physical("gear", "-", "torque per unit command at each wheel (actuator gear)", 10.0),
    )
}
DEFAULT_FIT = ("M", "L", "Iyy", "B")


class ParameterError(ValueError):
    """A parameter name or value the base model cannot take."""


def check_names(names: list[str]) -> None:
    bad = [n for n in names if n not in PHYSICAL]
    if bad:
        raise ParameterError(f"unknown parameter {bad[0]!r}: expected some of {', '.join(PHYSICAL)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"--fit names a parameter twice: {','.join(names)}")


def explicit_spec(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """A copy of spec whose pendulum body carries its compiled inertia explicitly (the geoms' masses no
    longer set it), so that the body's mass, CoM and inertia can each be written on their own."""
    out = spec.copy()
    model = out.compile()
    b = model.body(BODY).id
    body = out.body(BODY)
    body.explicitinertial = True
    body.mass = float(model.body_mass[b])
    body.ipos = model.body_ipos[b].copy()
    body.iquat = model.body_iquat[b].copy()
    body.inertia = model.body_inertia[b].copy()
    return out


def unlimited(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """A copy of spec whose wheel actuators do not clip their control: the log's torques were applied
    (a wipmj log's are within the limit already), and a fitted gear below the base's would otherwise
    clip commands the robot never clipped."""
    out = spec.copy()
    for a in ACTUATORS:
        out.actuator(a).ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return out


def _contact_geom_names(model: mujoco.MjModel) -> list[str]:
    names = [model.geom(g).name for g in ground_and_wheel_geoms(model)]
    if not all(names):
        raise ParameterError("mu: every ground and wheel-collider geom needs a name to be fitted")
    return names


def _writer(name: str, model: mujoco.MjModel):
    """modifier(spec, param) that writes param.value[0] into the spec (mujoco.sysid's form)."""
    if name in ("M", "L", "Iyy", "Izz"):
        if not np.allclose(model.body(BODY).iquat, [1, 0, 0, 0]):
            raise ParameterError(f"{name}: the body's principal axes must be its frame's (extract_params checks this)")

        def write(spec, p):
            body = spec.body(BODY)
            if name == "M":
                body.mass = p.value[0]
            elif name == "L":
                body.ipos[2] = p.value[0]
            else:
                body.inertia["xyz".index(name[-1])] = p.value[0]

    elif name in ("B", "armature"):

        def write(spec, p):
            for w in WHEELS:
                joint = spec.joint(w)
                if name == "B":
                    joint.damping[0] = p.value[0]  # a 3-vector in MuJoCo 4
                else:
                    joint.armature = p.value[0]

    elif name == "mu":
        geoms = _contact_geom_names(model)

        def write(spec, p):
            for g in geoms:
                spec.geom(g).friction[0] = p.value[0]

    else:  # gear

        def write(spec, p):
            for a in ACTUATORS:
                spec.actuator(a).gear[0] = p.value[0]

    return write


def _reflected_refusal(name: str, model: mujoco.MjModel) -> None:
    """B and armature are written on the hinge: refused where the actuator carries some (a DC motor's
    rotor), which extract_params adds reflected by gear^2 and a hinge value would only add to."""
    for a in ACTUATORS:
        i = model.actuator(a).id
        if name == "B" and model.actuator_damping[i] or name == "armature" and model.actuator_armature[i]:
            raise ParameterError(f"{name}: this robot's actuators carry their own (a motor's rotor); not fitted here")


def _inertia_bounds(values: dict, names: list[str]) -> dict[str, tuple[float, float]]:
    """Bounds on Iyy and Izz within which every combination keeps A + B >= C (Ixx at its value):
    one of them fitted, the range the other two allow; both, a box that shares the slack
    Iyy + Izz - Ixx between their lower bounds in proportion to their values."""
    x, y, z = values["Ixx"], values["Iyy"], values["Izz"]
    if "Iyy" in names and "Izz" in names:
        slack = max(y + z - x, 0.0)
        lo_y, lo_z = y - slack * y / (y + z), z - slack * z / (y + z)
        return {"Iyy": (lo_y, x + lo_z), "Izz": (lo_z, x + lo_y)}
    return {"Iyy": (abs(x - z), x + z), "Izz": (abs(x - y), x + y)}


def parameters(names: list[str], base: mujoco.MjModel) -> sysid.ParameterDict:
    """A ParameterDict of `names` at the base model's values, bounded to [0, 5 x base] (floor if 0)."""
    check_names(names)
    values = extract_params(base).as_dict()
    out = sysid.ParameterDict()
    for name in names:
        _reflected_refusal(name, base)
        v = float(values[name])
        lo, hi = 0.0, 5 * v if v > 0 else PHYSICAL[name].floor
        if name in ("Iyy", "Izz"):  # MuJoCo compiles only inertias with A + B >= C
            lo, hi = max(lo, _inertia_bounds(values, names)[name][0]), min(hi, _inertia_bounds(values, names)[name][1])
        out.add(sysid.Parameter(name, v, lo, hi, modifier=_writer(name, base)))
    return out


def base_values(model: mujoco.MjModel) -> WipParams:
    return extract_params(model)
