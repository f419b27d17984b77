"""The `panda` setup: Menagerie's Franka Panda with its hand, on a table with a cube and a bowl."""

from __future__ import annotations

import mujoco
import numpy as np

from robots.menagerie import load_spec
from robots.scene_parts import add_bowl, add_cube, add_scene_camera, add_table
from robots.scene_tasks import ObjectStart, SceneTask, cube_in_bowl
from robots.spec import ArmSpec, RobotSpec

MENAGERIE_NAME = "franka_emika_panda"
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
HOME_Q = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854)
EE_SITE = "ee"
TCP_OFFSET = 0.1034  # [m] flange-mounted hand: hand origin → point between the fingertips
FINGER_OPEN = 0.04  # [m] finger_joint1 travel
GRIPPER_CTRL_OPEN = 255.0  # actuator8: 0 = closed, 255 = open


def _add_ee_site(body: mujoco.MjsBody, pos: list[float], quat: list[float] | None = None) -> None:
    body.add_site(name=EE_SITE, pos=pos, quat=quat or [1, 0, 0, 0], size=[0.005, 0, 0])


def build_scene() -> mujoco.MjModel:
    """The full simulation scene (robot, floor, table, objects, cameras)."""
    spec = load_spec(MENAGERIE_NAME, "scene")
    for key in list(spec.keys):
        spec.delete(key)
    for body in spec.bodies:
        if body.name.startswith(("link", "hand", "left_finger", "right_finger")):
            body.gravcomp = 1.0  # as the real robot's controller does
    hand = spec.body("hand")
    _add_ee_site(hand, [0.0, 0.0, TCP_OFFSET])
    hand.add_camera(name="wrist", pos=[0.06, 0.0, 0.03], euler=[0.0, np.pi, np.pi / 2], fovy=70.0)
    add_table(spec, center_xy=(0.6, 0.0), half_size=(0.3, 0.45), top_z=0.2)
    add_cube(spec, pos=(0.55, -0.1, 0.2 + 0.025))
    add_bowl(spec, pos=(0.55, 0.2, 0.2))
    add_scene_camera(spec, name="scene", pos=(1.5, 0.0, 0.9), target=(0.45, 0.0, 0.3))
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    model = spec.compile()
    return model


def kinematic_model() -> mujoco.MjModel:
    """Robot-only model for IK: the arm without fingers, with the same `ee` site."""
    spec = load_spec(MENAGERIE_NAME, "panda_nohand")
    for key in list(spec.keys):
        spec.delete(key)
    # The hand is mounted 0.107 m along link7's z, turned −45° about z (as in panda.xml).
    hand_quat = [0.9238795, 0.0, 0.0, -0.3826834]
    _add_ee_site(spec.body("link7"), [0.0, 0.0, 0.107 + TCP_OFFSET], hand_quat)
    return spec.compile()


# The setup's tasks (`--task`, the first is the default).
TASKS = (
    SceneTask(
        name="panda/cube_in_bowl",
        language="put the cube in the bowl",
        check=cube_in_bowl(),
        objects=("cube", "bowl"),
        # The cube 12 × 12 cm round (0.55, -0.1), any yaw (a cube repeats every 90°); the bowl
        # 10 × 10 cm round (0.55, 0.2): at least 19 cm apart, centre to centre.
        starts=(
            ObjectStart("cube", dx=(-0.06, 0.06), dy=(-0.06, 0.06), yaw=(-45.0, 45.0)),
            ObjectStart("bowl", dx=(-0.05, 0.05), dy=(-0.05, 0.05)),
        ),
    ),
)

SPEC = RobotSpec(
    setup="panda",
    description="Franka Emika Panda with its parallel gripper, on a table with a 5 cm cube and a bowl",
    arms=(
        ArmSpec(
            name="right",
            joint_names=ARM_JOINTS,
            ee_site=EE_SITE,
            home_q=HOME_Q,
            gripper="right",
            max_joint_velocity=2.0,
            hand="right",
        ),
    ),
    control_rate_hz=90.0,
    kinematic_model=kinematic_model,
    workspace_min=(0.15, -0.6, 0.2),
    workspace_max=(0.85, 0.6, 0.9),
    cameras=("scene", "wrist"),
    task_success=True,
)


def gripper_ctrl(closure: float) -> float:
    """actuator8 command for a closure 0 (open) … 1 (closed)."""
    return GRIPPER_CTRL_OPEN * (1.0 - float(np.clip(closure, 0.0, 1.0)))


def gripper_closure(finger_q: float) -> float:
    """Measured closure from finger_joint1 [m]."""
    return float(np.clip(1.0 - finger_q / FINGER_OPEN, 0.0, 1.0))
