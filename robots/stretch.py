"""The `stretch` setup: Hello Robot Stretch 3, its base on a slide standing in for the wheels.

The differential-drive base (a free joint on wheels) becomes one position-controlled slide along
the base's driving direction, which is all the paper's mapping uses (lateral hand motion → base
translation); the wheels and base are kept for looks but do not touch the floor.
"""

from __future__ import annotations

import mujoco
import numpy as np

from robots.menagerie import load_spec
from robots.scene_parts import add_cube, add_scene_camera, add_table
from robots.spec import ArmSpec, RobotSpec

MENAGERIE_NAME = "hello_robot_stretch_3"
COORDINATES = (
    "base_translate",
    "joint_lift",
    "extend",  # the telescoping arm: a fixed tendon over four coupled slides
    "joint_wrist_yaw",
    "joint_wrist_pitch",
    "joint_wrist_roll",
)
HOME_Q = (0.0, 0.6, 0.1, 0.0, 0.0, 0.0)
EE_SITE = "grasp"
GRIPPER_OPEN, GRIPPER_CLOSED = 0.04, -0.02  # joint_gripper_slide [m]
TABLE_TOP = 0.45


def _stretch(*, scene: bool) -> mujoco.MjSpec:
    spec = load_spec(MENAGERIE_NAME, "stretch")
    for key in list(spec.keys):
        spec.delete(key)
    base = spec.body("base_link")
    for joint in list(base.joints):
        spec.delete(joint)
    base.pos = [0.0, 0.0, 0.0]
    base.add_joint(
        name="base_translate",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[1.0, 0.0, 0.0],
        range=[-1.0, 1.0],
        damping=200.0,
        armature=1.0,
    )
    base.gravcomp = 1.0
    spec.add_actuator(
        name="base_translate",
        target="base_translate",
        trntype=mujoco.mjtTrn.mjTRN_JOINT,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE,
        gainprm=[5000.0] + [0] * 9,
        biasprm=[0, -5000.0, -600.0] + [0] * 7,
        forcerange=[-500, 500],
    )
    for name in ("base_link", "link_left_wheel", "link_right_wheel"):
        for geom in spec.body(name).geoms:
            geom.contype = 0
            geom.conaffinity = 0
    spec.body("link_grasp_center").add_site(name=EE_SITE, size=[0.005, 0, 0])
    if scene:
        # The arm reaches out along the base's −Y: the table stands on that side.
        add_table(spec, center_xy=(0.0, -0.75), half_size=(0.5, 0.3), top_z=TABLE_TOP)
        add_cube(spec, pos=(0.0, -0.6, TABLE_TOP + 0.025))
        add_cube(spec, name="cube2", pos=(0.2, -0.7, TABLE_TOP + 0.025), edge=0.04)
        add_scene_camera(spec, name="scene", pos=(1.6, -1.4, 1.4), target=(0.0, -0.5, 0.5))
        # Menagerie's stretch.xml comes without floor or lights. The floor is only drawn (the base
        # rides on its slide joint); the lights let the cameras see something.
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[4.0, 4.0, 0.05],
            rgba=[0.35, 0.37, 0.4, 1.0],
            contype=0,
            conaffinity=0,
        )
        spec.worldbody.add_light(
            name="overhead",
            pos=[0.0, -0.5, 2.5],
            dir=[0.0, 0.0, -1.0],
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            diffuse=[0.7, 0.7, 0.7],
        )
        spec.worldbody.add_light(
            name="fill", pos=[1.5, -1.5, 2.0], dir=[-0.5, 0.5, -0.7], diffuse=[0.4, 0.4, 0.4]
        )
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960
    return spec


def build_scene() -> mujoco.MjModel:
    spec = _stretch(scene=True)
    return spec.compile()


def kinematic_model() -> mujoco.MjModel:
    return _stretch(scene=False).compile()


def gripper_ctrl(closure: float) -> float:
    c = float(np.clip(closure, 0.0, 1.0))
    return GRIPPER_OPEN + c * (GRIPPER_CLOSED - GRIPPER_OPEN)


def gripper_closure(slide_q: float) -> float:
    return float(np.clip((GRIPPER_OPEN - slide_q) / (GRIPPER_OPEN - GRIPPER_CLOSED), 0.0, 1.0))


SPEC = RobotSpec(
    setup="stretch",
    description="Hello Robot Stretch 3 (base slide, lift, telescoping arm, 3-DoF wrist, gripper)",
    arms=(
        ArmSpec(
            name="right",
            joint_names=COORDINATES,
            ee_site=EE_SITE,
            home_q=HOME_Q,
            gripper="right",
            max_joint_velocity=1.0,
            hand="right",
        ),
    ),
    mapping="stretch",
    control_rate_hz=30.0,
    kinematic_model=kinematic_model,
    workspace_min=(-1.0, -1.2, 0.0),
    workspace_max=(1.0, 0.2, 1.3),
    cameras=("scene", "d405_rgb", "d435i_camera_rgb"),
    notes=(
        "Mapped as the paper: hand forward/back → arm extension, up/down → lift, left/right → "
        "base translation, wrist yaw/pitch/roll → wrist joints, index–thumb pinch → gripper. "
        "30 Hz (the reference ran Stretch at 5 Hz). A base slide stands in for the wheels."
    ),
)
