"""The `xarm7-leap` setup: a UFactory xArm7 (no gripper) with the right LEAP hand at its flange.

The hand (robots/leap.py) is attached at the arm's `attachment_site` with MjSpec; the arm's
end-effector site is the hand's palm site, so the arm and the fingertips are solved in one mink
problem, through the same retargeter as the Allegro setups (only the HandSpec differs).
"""

from __future__ import annotations

import mujoco

from robots import leap
from robots.allegro import add_pinch_object
from robots.menagerie import load_spec
from robots.scene_parts import add_cube, add_floor_and_light, add_scene_camera, add_table
from robots.spec import ArmSpec, RobotSpec

TABLE_TOP = 0.2
# Palm forward and down over the table, fingers along +X, back of the hand up.
HOME_Q = (0.0, 0.3, 0.0, 0.4, 0.0, -1.5, 0.0)


def _arm_with_hand() -> mujoco.MjSpec:
    spec = load_spec("ufactory_xarm7", "xarm7_nohand")
    for key in list(spec.keys):
        spec.delete(key)
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    leap.match_hand_options(spec)
    spec.attach(leap.hand_spec(), site=spec.site("attachment_site"), prefix=leap.PREFIX)
    return spec


def build_scene() -> mujoco.MjModel:
    spec = _arm_with_hand()
    add_floor_and_light(spec)
    add_table(spec, center_xy=(0.6, 0.0), half_size=(0.3, 0.45), top_z=TABLE_TOP)
    add_cube(spec, pos=(0.55, -0.1, TABLE_TOP + 0.03), edge=0.06)
    add_pinch_object(spec, pos=(0.55, 0.15, TABLE_TOP + 0.02))
    add_scene_camera(spec, name="scene", pos=(1.5, 0.0, 0.9), target=(0.45, 0.0, 0.3))
    spec.body(f"{leap.PREFIX}palm").add_camera(
        name="wrist", pos=[-0.1, -0.037, 0.06], xyaxes=[0, -1, 0, 0.6, 0, 1], fovy=75.0
    )
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    return spec.compile()


def kinematic_model() -> mujoco.MjModel:
    return _arm_with_hand().compile()


SPEC = RobotSpec(
    setup="xarm7-leap",
    description="UFactory xArm7 (no gripper) + right LEAP hand at the flange; cube and peg",
    arms=(
        ArmSpec(
            name="right",
            joint_names=tuple(f"joint{i}" for i in range(1, 8)),
            ee_site=leap.PALM_SITE,
            home_q=HOME_Q,
            gripper=None,
            max_joint_velocity=2.0,
            hand="right",
        ),
    ),
    hands=(leap.make_hand(arm="right"),),
    control_rate_hz=90.0,
    kinematic_model=kinematic_model,
    workspace_min=(0.15, -0.6, TABLE_TOP + 0.05),
    workspace_max=(0.85, 0.6, 0.95),
    cameras=("scene", "wrist"),
    notes=(
        "xarm7_nohand.xml with Menagerie's right LEAP hand at attachment_site; the LEAP palm "
        "site (WebXR wrist convention) is the end effector; same retargeter as the Allegro."
    ),
)
