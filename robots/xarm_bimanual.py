"""The `xarm7-bimanual` setup: two xArm7 arms with their grippers, side by side, facing a table.

Both arms come from one Menagerie file, attached twice with MjSpec under the prefixes `left/` and
`right/`. The IK keeps the arms apart from each other and from the table with a mink
CollisionAvoidanceLimit over the forearm, wrist and gripper geoms.
"""

from __future__ import annotations

import mujoco
import numpy as np

from robots.menagerie import load_spec
from robots.scene_parts import (
    add_bowl,
    add_cube,
    add_floor_and_light,
    add_scene_camera,
    add_table,
)
from robots.spec import ArmSpec, RobotSpec

MENAGERIE_NAME = "ufactory_xarm7"
ARM_Y = 0.3  # [m] each base sits ±0.3 m from the centre line
TABLE_TOP = 0.15
HOME_Q = (0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0)
GRIPPER_CTRL_CLOSED = 255.0
DRIVER_CLOSED = 0.85  # [rad] driver joint travel
# Kept apart (collision_min_distance) between the arms and from the table: the upper arm, forearm
# and wrist meshes, and two spheres enveloping the gripper (fingers open or closed), which exists only in
# the kinematic model (its 18 small gripper meshes would make the limit ~10x dearer).
_CHECKED = ("link3", "link4", "link5", "link6", "link7")
GRIPPER_PROXY = "gripper_proxy"
_PROXIES = (f"{GRIPPER_PROXY}0", f"{GRIPPER_PROXY}1")


def _two_arms(*, scene: bool) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "xarm7_bimanual"
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    for side, y in (("left", ARM_Y), ("right", -ARM_Y)):
        arm = load_spec(MENAGERIE_NAME, "xarm7")
        for key in list(arm.keys):
            arm.delete(key)
        for body in arm.bodies:
            if body.name != "world":
                body.gravcomp = 1.0
        mount = spec.worldbody.add_site(name=f"{side}_mount", pos=[0.0, y, 0.0])
        spec.attach(arm, site=mount, prefix=f"{side}/")
        if not scene:
            for k, y in enumerate((-0.045, 0.045)):
                # Two spheres cover the gripper's collision meshes (x ±0.045, y ±0.09, z 0…0.16)
                # and give the collision limit smooth distance gradients.
                spec.body(f"{side}/xarm_gripper_base_link").add_geom(
                    name=f"{side}/{GRIPPER_PROXY}{k}",
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    pos=[-0.003, y, 0.075],
                    size=[0.095, 0, 0],
                    group=4,
                    material=f"{side}/white",  # the attached default class names a material
                )
    # The table is part of the kinematic model too: the IK keeps the arms off it.
    add_table(spec, center_xy=(0.5, 0.0), half_size=(0.25, 0.5), top_z=TABLE_TOP)
    if scene:
        add_floor_and_light(spec)
        add_cube(spec, pos=(0.45, 0.2, TABLE_TOP + 0.025))
        add_cube(spec, name="cube2", pos=(0.45, -0.2, TABLE_TOP + 0.025))
        add_bowl(spec, pos=(0.55, 0.0, TABLE_TOP))
        add_scene_camera(spec, name="scene", pos=(1.4, 0.0, 0.9), target=(0.4, 0.0, 0.2))
        for side in ("left", "right"):
            spec.body(f"{side}/xarm_gripper_base_link").add_camera(
                name=f"{side}_wrist", pos=[0.07, 0.0, 0.02], xyaxes=[0, -1, 0, 1, 0, 0.5], fovy=75
            )
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960
    return spec


def build_scene() -> mujoco.MjModel:
    return _two_arms(scene=True).compile()


def kinematic_model() -> mujoco.MjModel:
    return _two_arms(scene=False).compile()


def gripper_ctrl(closure: float) -> float:
    return GRIPPER_CTRL_CLOSED * float(np.clip(closure, 0.0, 1.0))


def gripper_closure(driver_q: float) -> float:
    return float(np.clip(driver_q / DRIVER_CLOSED, 0.0, 1.0))


def _arm(side: str) -> ArmSpec:
    return ArmSpec(
        name=side,
        joint_names=tuple(f"{side}/joint{i}" for i in range(1, 8)),
        ee_site=f"{side}/link_tcp",
        home_q=HOME_Q,
        gripper=side,
        max_joint_velocity=2.0,
        hand=side,
    )


SPEC = RobotSpec(
    setup="xarm7-bimanual",
    description="two xArm7 with grippers side by side at a table with two cubes and a bowl",
    arms=(_arm("left"), _arm("right")),
    control_rate_hz=90.0,
    kinematic_model=kinematic_model,
    workspace_min=(0.15, -0.7, TABLE_TOP + 0.02),
    workspace_max=(0.8, 0.7, 0.8),
    cameras=("scene", "left_wrist", "right_wrist"),
    collision_pairs=(
        (
            tuple(f"left/{b}" for b in (*_CHECKED, *_PROXIES)),
            tuple(f"right/{b}" for b in (*_CHECKED, *_PROXIES)),
        ),
        (("left/link6", *(f"left/{p}" for p in _PROXIES)), ("table",)),
        (("right/link6", *(f"right/{p}" for p in _PROXIES)), ("table",)),
    ),
    collision_min_distance=0.04,
    notes=(
        "Left hand drives the left arm, right hand the right arm; one clutch engages both arms "
        "together (each is anchored at its own hand and end effector at engage)."
    ),
)
