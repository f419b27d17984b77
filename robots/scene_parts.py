"""Reusable pieces of task scenes: a table, graspable objects and cameras, added with MjSpec."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco


def add_table(
    spec: mujoco.MjSpec,
    *,
    center_xy: Sequence[float] = (0.55, 0.0),
    half_size: Sequence[float] = (0.3, 0.45),
    top_z: float = 0.2,
) -> None:
    """A static table whose top is at `top_z` [m]."""
    half_height = top_z / 2.0
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half_size[0], half_size[1], half_height],
        pos=[center_xy[0], center_xy[1], half_height],
        rgba=[0.55, 0.42, 0.3, 1.0],
        friction=[1.0, 0.005, 0.0001],
    )


def add_cube(
    spec: mujoco.MjSpec, *, name: str = "cube", pos: Sequence[float], edge: float = 0.05
) -> None:
    """A free cube of `edge` [m] (default 5 cm), 50 g."""
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[edge / 2] * 3,
        mass=0.05,
        rgba=[0.85, 0.2, 0.2, 1.0],
        friction=[1.5, 0.01, 0.001],
        condim=4,
    )


def add_bowl(
    spec: mujoco.MjSpec,
    *,
    name: str = "bowl",
    pos: Sequence[float],
    radius: float = 0.07,
    height: float = 0.04,
    walls: int = 12,
) -> None:
    """A free bowl: a disc and a ring of thin wall boxes (no mesh files needed)."""
    import numpy as np

    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    color = [0.25, 0.45, 0.8, 1.0]
    body.add_geom(
        name=f"{name}_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius * 0.7, 0.004, 0],
        pos=[0, 0, 0.004],
        mass=0.1,
        rgba=color,
    )
    wall_half_len = radius * np.sin(np.pi / walls) * 1.05
    for i in range(walls):
        a = 2 * np.pi * i / walls
        tilt = 0.35  # walls lean outwards
        body.add_geom(
            name=f"{name}_wall{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.003, wall_half_len, height / 2],
            pos=[radius * 0.85 * np.cos(a), radius * 0.85 * np.sin(a), height / 2 + 0.004],
            euler=[0.0, tilt, a],
            mass=0.01,
            rgba=color,
        )


def add_scene_camera(
    spec: mujoco.MjSpec, *, name: str, pos: Sequence[float], target: Sequence[float]
) -> None:
    """A fixed camera at `pos` looking at `target` (world frame)."""
    import numpy as np

    p, t = np.asarray(pos, float), np.asarray(target, float)
    back = p - t
    back /= np.linalg.norm(back)  # camera looks along its −Z
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    xyaxes = [*right.tolist(), *up.tolist()]
    spec.worldbody.add_camera(name=name, pos=list(pos), xyaxes=xyaxes, fovy=55.0)


def add_floor_and_light(spec: mujoco.MjSpec) -> None:
    """A checker-free grey floor and an overhead light (for scenes built from robot-only models)."""
    spec.worldbody.add_light(name="xrteach_top", pos=[0.3, 0.0, 2.0], dir=[0.0, 0.0, -1.0])
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], rgba=[0.8, 0.8, 0.8, 1]
    )
