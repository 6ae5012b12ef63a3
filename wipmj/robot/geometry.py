"""The robot's visible shapes, read from the MJCF (for Rerun and Foxglove views; no sizes typed here)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from wipmj.robot.model import BODY, WHEELS

TYPES = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
}


@dataclasses.dataclass(frozen=True)
class Shape:
    """One visible geom in its body's frame: sizes are MuJoCo's (half sizes, radius, half length)."""

    body: str
    kind: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]


def robot_shapes(model: mujoco.MjModel) -> list[Shape]:
    """Visible geoms (group < 3) of the pendulum and both wheels."""
    out = []
    for name in (BODY, *WHEELS):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        for g in range(model.ngeom):
            kind = TYPES.get(int(model.geom_type[g]))
            if model.geom_bodyid[g] != body or kind is None or model.geom_group[g] >= 3:
                continue
            out.append(
                Shape(
                    body=name,
                    kind=kind,
                    size=tuple(float(v) for v in model.geom_size[g]),
                    pos=tuple(float(v) for v in model.geom_pos[g]),
                    quat_wxyz=tuple(float(v) for v in model.geom_quat[g]),
                    rgba=tuple(float(v) for v in model.geom_rgba[g]),
                )
            )
    return out


def wheel_offsets(model: mujoco.MjModel) -> dict[str, tuple[float, float, float]]:
    """Position of each wheel body in the pendulum frame."""
    return {
        w: tuple(float(v) for v in model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, w)])
        for w in WHEELS
    }


def quat_about_y(angle: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z), shape (n, 4), of rotations by angle [rad] about y."""
    angle = np.asarray(angle, dtype=float)
    return np.stack([np.cos(angle / 2), np.zeros_like(angle), np.sin(angle / 2), np.zeros_like(angle)], axis=-1)
