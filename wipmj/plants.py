"""One Plant interface, two implementations: MuJoCo contact physics and the analytic model.

Both take wheel torques, advance one physics step, and produce the same sensor
vector (sensors.py) and the same ground truth (zeta, zeta_dot), so every
controller and scenario runs on both unchanged (STYLE.md, Upkie).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from wipmj import analytic, model, rolling, sensors

DESCRIPTIONS = {
    "mujoco": "contact physics: the MJCF robot stepped by MuJoCo, wheels rolling by friction contact",
    "full": "our rigid-body rolling model (Kane), nonholonomic terms and motor reaction torque included",
    "paper": "the paper's model: no nonholonomic terms, no reaction torque on the body (docs/model.md)",
}
PLANTS = tuple(DESCRIPTIONS)


class Plant(Protocol):
    name: str
    params: model.WipParams  # current true parameters (change with a payload event)
    dt: float

    def reset(self, zeta: np.ndarray, zeta_dot: np.ndarray) -> None:
        """Start a rolling state."""

    def step(self, tau_l: float, tau_r: float) -> None:
        """Advance one physics step with these wheel torques [N m]."""

    def sensor_vector(self) -> np.ndarray:
        """Exact sensor readings (sensors.py layout)."""

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground truth (zeta, zeta_dot)."""

    def push(self, force_n: float, lateral: bool = False) -> None:
        """Hold a horizontal force at the body CoM, along the heading or to its left (0 to release)."""

    def unstable(self) -> bool:
        """True once the simulator reports a numerical instability."""

    def scale_body_mass(self, factor: float) -> None:
        """Scale the pendulum's mass and inertia (a rider getting heavier)."""

    def set_friction(self, mu: float) -> None:
        """Wheel-ground friction coefficient (analytic plants assume rolling and ignore it)."""

    def wheel_normal_forces(self) -> np.ndarray:
        """Contact normal force per wheel [N] (NaN on analytic plants)."""

    def generalized(self) -> tuple[np.ndarray, np.ndarray]:
        """(qpos[9], qvel[8]) in MuJoCo's layout: free joint, then left and right wheel."""


class MujocoPlant:
    """The MJCF robot stepped by MuJoCo with real friction contact."""

    def __init__(self, mj_model: mujoco.MjModel):
        self.name = "mujoco"
        self.model = mj_model
        self.data = mujoco.MjData(mj_model)
        self.params = model.extract_params(mj_model)
        self.dt = self.params.dt
        self.idx = rolling.Indices(mj_model)
        # Model indices (read by the compiled loop, which steps this model's data itself): the
        # pendulum body, the two wheel actuators and bodies, and sensordata's columns in sensors.py's order.
        self.body_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, model.BODY)
        self.actuator_ids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in model.ACTUATORS]
        self.sensor_columns = sensors.sensordata_columns(mj_model)
        wheel_bodies = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, w) for w in model.WHEELS]
        self._friction_geoms = model.ground_and_wheel_geoms(mj_model)
        self.wheel_body_ids = wheel_bodies
        # What payload and friction events change, to restore at every reset.
        self._base = (
            mj_model.body_mass[self.body_id],
            mj_model.body_inertia[self.body_id].copy(),
            mj_model.geom_friction[:, 0].copy(),
            self.params,
        )
        self._forces = {False: (0.0, 0.0), True: (0.0, 0.0)}
        self._sink = self._static_sink_in()
        self._s = 0.0
        self._yaw = rolling.YawUnwrap()

    def _static_sink_in(self) -> float:
        """Depth the wheels sink into the ground standing upright (so t = 0 has no drop)."""
        rolling.set_state(self.model, self.data, self.params, self.idx, np.zeros(3), np.zeros(3), self.params.R)
        for _ in range(int(0.5 / self.dt)):
            mujoco.mj_step(self.model, self.data)
        return self.params.R - float(self.data.qpos[self.idx.root_qpos + 2])

    def reset(self, zeta: np.ndarray, zeta_dot: np.ndarray) -> None:
        """Rolling state at zeta, zeta_dot, resting on the ground at the static sink-in; events undone."""
        mass, inertia, friction, self.params = self._base
        self.model.body_mass[self.body_id] = mass
        self.model.body_inertia[self.body_id] = inertia
        self.model.geom_friction[:, 0] = friction
        self._forces = {False: (0.0, 0.0), True: (0.0, 0.0)}
        mujoco.mj_resetData(self.model, self.data)
        rolling.set_state(self.model, self.data, self.params, self.idx, zeta, zeta_dot, self.params.R - self._sink)
        mujoco.mj_forward(self.model, self.data)
        self._s = float(zeta[1])
        self._steps = 0
        q = self.idx.root_qpos
        self._yaw = rolling.YawUnwrap(rolling.yaw_pitch_roll(self.data.qpos[q + 3 : q + 7])[0], float(zeta[0]))
        self._observe()

    def step(self, tau_l: float, tau_r: float) -> None:
        """mj_step2 then mj_step1: sensors always describe the current state, not the one before.

        s integrates the axle's forward speed (trapezoid).
        """
        v0 = self._truth[1][1]
        ctrl = self.data.ctrl
        ctrl[self.actuator_ids[0]] = tau_l
        ctrl[self.actuator_ids[1]] = tau_r
        mujoco.mj_step2(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)
        self._steps += 1
        self._observe(v0)

    def loop_state(self) -> tuple[float, float, float, float, int]:
        """(previous yaw [rad], turns [rad], s [m], v [m/s], steps taken): the bookkeeping the compiled
        loop carries on from (engine.Compiled), as step() would."""
        return self._yaw.prev, self._yaw.turns, self._s, self._truth[1][1], self._steps

    def resume(self, yaw_prev: float, turns: float, s: float, steps: int) -> None:
        """Take the bookkeeping back from a compiled loop that stepped this plant's MjData in place."""
        self._yaw.prev, self._yaw.turns, self._s, self._steps = yaw_prev, turns, s, steps
        self._observe()

    def _observe(self, v_prev: float | None = None) -> None:
        """Ground truth of the new state, computed once per step (heading unwrapped, s integrated)."""
        q, r = self.idx.root_qpos, self.idx.root_dof
        qpos = self.data.qpos[q : q + 7].tolist()
        qvel = self.data.qvel[r : r + 6].tolist()
        theta, alpha = rolling.yaw_pitch(qpos[3:7])
        v = math.cos(theta) * qvel[0] + math.sin(theta) * qvel[1]
        if v_prev is not None:
            self._s += 0.5 * (v_prev + v) * self.dt
        omega = -math.sin(alpha) * qvel[3] + math.cos(alpha) * qvel[5]
        self._truth = ((self._yaw(theta), self._s, alpha), (omega, v, qvel[4]))

    def sensor_vector(self) -> list[float]:
        """Gyro, quaternion, encoders and accelerometer read by sensor name (sensors.py layout)."""
        sd = self.data.sensordata.tolist()
        return [sd[i] for i in self.sensor_columns]

    def truth(self) -> tuple[tuple, tuple]:
        """zeta, zeta_dot of the free body (heading unwrapped, s integrated)."""
        return self._truth

    def push(self, force_n: float, lateral: bool = False) -> None:
        """xfrc_applied at the body CoM, along the current heading (or to its left); push and kick add up."""
        theta = self._truth[0][0] + (math.pi / 2 if lateral else 0.0)
        self._forces[lateral] = (force_n * math.cos(theta), force_n * math.sin(theta))
        fx = self._forces[False][0] + self._forces[True][0]
        fy = self._forces[False][1] + self._forces[True][1]
        self.data.xfrc_applied[self.body_id, :3] = (fx, fy, 0.0)

    def unstable(self) -> bool:
        """MuJoCo reset the state after a bad qacc/qvel/qpos warning: its time jumped back.

        (One attribute read per step. Non-finite controls never reach MuJoCo: the runner ends the
        episode first, and infinite ones are clipped to the motor limit.)
        """
        return self.data.time < (self._steps - 0.5) * self.dt

    def scale_body_mass(self, factor: float) -> None:
        """Scale body_mass and body_inertia of the pendulum in this plant's own model."""
        self.model.body_mass[self.body_id] *= factor
        self.model.body_inertia[self.body_id] *= factor
        self.params = model.extract_params(self.model)

    def set_friction(self, mu: float) -> None:
        """Set the sliding friction of the ground and the wheel colliders (MuJoCo takes the max)."""
        self.model.geom_friction[self._friction_geoms, 0] = mu
        self.params = model.extract_params(self.model)

    def generalized(self) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's qpos and qvel, reordered to the free-joint-then-wheels layout."""
        i = self.idx
        q = np.concatenate([self.data.qpos[i.root_qpos : i.root_qpos + 7], self.data.qpos[i.wheel_qpos]])
        v = np.concatenate([self.data.qvel[i.root_dof : i.root_dof + 6], self.data.qvel[i.wheel_dof]])
        return q, v

    def wheel_normal_forces(self) -> np.ndarray:
        """Vertical contact force on each wheel during the last step [N] (cfrc_ext, world z: the normal
        force on flat ground; MuJoCo computes it because the model has an accelerometer)."""
        return self.data.cfrc_ext[self.wheel_body_ids, 5].copy()


class AnalyticPlant:
    """The reduced model (variant ``full`` or ``paper``) integrated by fixed-step RK4."""

    def __init__(self, params: model.WipParams, variant: str):
        if variant not in analytic.VARIANTS:
            raise ValueError(f"unknown analytic variant {variant!r}")
        self.name = variant
        self.variant = variant
        self.params = self._base_params = params
        self.dt = params.dt
        self.coefficients = analytic.coefficients(params)
        self.state = np.zeros(6)
        self.xy = np.zeros(2)
        self._force = 0.0
        self._lateral = 0.0

    def reset(self, zeta: np.ndarray, zeta_dot: np.ndarray) -> None:
        """State x = [zeta, zeta_dot]."""
        self.state = np.concatenate([zeta, zeta_dot]).astype(float)
        self.xy = np.zeros(2)
        self.params = self._base_params  # undo payload and friction events of an earlier episode
        self.coefficients = analytic.coefficients(self.params)
        self._force = 0.0
        self._lateral = 0.0

    def step(self, tau_l: float, tau_r: float) -> None:
        """One RK4 step of length dt with the torques held (analytic.rk4_step)."""
        x = self.state
        self.state = analytic.rk4_step(
            self.variant == "full", self.coefficients, x, tau_l, tau_r, self._force, self._lateral, self.dt
        )
        # Where the axle is on the floor (for the 3D views): trapezoid on v (cos theta, sin theta).
        for state in (x, self.state):
            self.xy += 0.5 * self.dt * state[4] * np.array([math.cos(state[0]), math.sin(state[0])])

    def sensor_vector(self) -> np.ndarray:
        """The sensors of the ideal rolling robot in this state (accelerometer left at zero)."""
        y = np.empty(sensors.SIZE)
        analytic.rolling_sensors(self.params.R, self.params.D, self.state, y)
        return y

    def truth(self) -> tuple[tuple, tuple]:
        """The integrated state."""
        x = self.state.tolist()
        return tuple(x[:3]), tuple(x[3:])

    def push(self, force_n: float, lateral: bool = False) -> None:
        """Hold a force at the CoM: forward, or lateral, whose only generalized force is a yaw torque F L sin(alpha)."""
        if lateral:
            self._lateral = float(force_n)
        else:
            self._force = float(force_n)

    def unstable(self) -> bool:
        """RK4 blow-up shows as a non-finite state, which the runner checks itself."""
        return False

    def scale_body_mass(self, factor: float) -> None:
        """Scale M and the pendulum inertias."""
        p = self.params
        self.params = dataclasses.replace(p, M=p.M * factor, Ixx=p.Ixx * factor, Iyy=p.Iyy * factor, Izz=p.Izz * factor)
        self.coefficients = analytic.coefficients(self.params)

    def set_friction(self, mu: float) -> None:
        """Recorded only: the analytic model assumes rolling without slip."""
        self.params = dataclasses.replace(self.params, mu=mu)

    def generalized(self) -> tuple[np.ndarray, np.ndarray]:
        """The MuJoCo coordinates of this rolling state (axle at height R, wheel angles as the encoders)."""
        theta, v = self.state[0], self.state[4]
        y = self.sensor_vector()
        q = [self.xy[0], self.xy[1], self.params.R, *y[sensors.QUAT], *y[sensors.ENC_POS]]
        qd = [v * math.cos(theta), v * math.sin(theta), 0.0, *y[sensors.GYRO], *y[sensors.ENC_VEL]]
        return np.array(q), np.array(qd)

    def wheel_normal_forces(self) -> np.ndarray:
        """Not modelled."""
        return np.full(2, np.nan)


def with_obstacle(mj_model_path: str | Path | None, obstacle: dict, heading_rad: float) -> mujoco.MjModel:
    """The MJCF with a box step on the floor, distance_m ahead along the initial heading, 2 m wide."""
    path = Path(mj_model_path) if mj_model_path else model.DEFAULT_MODEL
    spec = mujoco.MjSpec.from_file(str(path))
    d, h, length = obstacle["distance_m"], obstacle["height_m"], obstacle["length_m"]
    spec.worldbody.add_geom(
        name="obstacle",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[length / 2, 1.0, h / 2],
        pos=[d * math.cos(heading_rad), d * math.sin(heading_rad), h / 2],
        quat=[math.cos(heading_rad / 2), 0, 0, math.sin(heading_rad / 2)],
        rgba=[0.8, 0.4, 0.1, 1],
    )
    return spec.compile()


def make_plant(name: str, model_path: str | Path | None = None, scenario=None, timestep_divisor: int = 1) -> Plant:
    """Build a plant by name: 'mujoco', 'full' or 'paper' (analytic ones take parameters from the MJCF).

    A scenario with an [obstacle] adds it to the MuJoCo model (the analytic models have a flat floor).
    timestep_divisor n steps the plant (and so the control loop) at the model's time step / n: the
    claims suite's continuous-time limit of a sampled-data identity (docs/claims.md).
    """
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; available: {', '.join(PLANTS)}")
    mj_model = model.load_model(model_path)  # checks the names either way
    obstacle = scenario.faults.get("obstacle") if scenario is not None else None
    if name == "mujoco" and obstacle:
        mj_model = with_obstacle(model_path, obstacle, float(scenario.zeta0[0]))
    mj_model.opt.timestep /= timestep_divisor
    if name == "mujoco":
        return MujocoPlant(mj_model)
    return AnalyticPlant(model.extract_params(mj_model), name)
