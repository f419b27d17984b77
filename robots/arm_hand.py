"""Arm + Allegro setups: `franka-allegro` (Panda, no gripper) and `kinova-allegro` (Kinova Gen3).

The right Allegro hand (robots/allegro.py) is attached at the arm's flange with MjSpec; the arm's
end-effector site is the hand's palm site, so the wrist follows the operator's wrist and the
fingertips are solved in the same mink problem as the arm.
"""

from __future__ import annotations

import mujoco

from robots import allegro
from robots.menagerie import load_spec
from robots.scene_parts import add_cube, add_floor_and_light, add_scene_camera, add_table
from robots.spec import ArmSpec, RobotSpec

TABLE_TOP = 0.2


def _arm_with_hand(menagerie: str, entry: str, *, kinova: bool) -> mujoco.MjSpec:
    spec = load_spec(menagerie, entry)
    for key in list(spec.keys):
        spec.delete(key)
    if kinova:
        # Gen3 has no attachment site; its bracelet's `pinch_site` frame is the tool flange, and a
        # 2 cm spacer keeps the Allegro thumb base clear of the bracelet.
        spec.body("bracelet_link").add_site(
            name="attachment_site", pos=[0.0, 0.0, -0.061525 - 0.02], quat=[0.0, 1.0, 0.0, 0.0]
        )
        # The base and shoulder meshes overlap at some joint_1 angles; the real arm has no contact.
        spec.add_exclude(bodyname1="base_link", bodyname2="shoulder_link")
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0  # as the real arms' controllers do
    allegro.match_hand_options(spec)
    spec.attach(allegro.hand_spec(), site=spec.site("attachment_site"), prefix=allegro.PREFIX)
    return spec


def _scene(menagerie: str, entry: str, *, kinova: bool) -> mujoco.MjModel:
    spec = _arm_with_hand(menagerie, entry, kinova=kinova)
    add_floor_and_light(spec)
    add_table(spec, center_xy=(0.6, 0.0), half_size=(0.3, 0.45), top_z=TABLE_TOP)
    add_cube(spec, pos=(0.55, -0.1, TABLE_TOP + 0.03), edge=0.06)
    allegro.add_pinch_object(spec, pos=(0.55, 0.15, TABLE_TOP + 0.02))
    add_scene_camera(spec, name="scene", pos=(1.5, 0.0, 0.9), target=(0.45, 0.0, 0.3))
    if not kinova:  # Gen3's bracelet already carries its `wrist` camera
        spec.body(f"{allegro.PREFIX}palm").add_camera(
            name="wrist", pos=[0.06, 0.0, -0.04], xyaxes=[0, 1, 0, -1, 0, 0.6], fovy=75.0
        )
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    return spec.compile()


def franka_scene() -> mujoco.MjModel:
    return _scene("franka_emika_panda", "panda_nohand", kinova=False)


def franka_kinematic() -> mujoco.MjModel:
    return _arm_with_hand("franka_emika_panda", "panda_nohand", kinova=False).compile()


def kinova_scene() -> mujoco.MjModel:
    return _scene("kinova_gen3", "gen3", kinova=True)


def kinova_kinematic() -> mujoco.MjModel:
    return _arm_with_hand("kinova_gen3", "gen3", kinova=True).compile()


FRANKA_SPEC = RobotSpec(
    setup="franka-allegro",
    description="Franka Panda (no gripper) + right Allegro hand at the flange; cube and peg on a table",
    arms=(
        ArmSpec(
            name="right",
            joint_names=tuple(f"joint{i}" for i in range(1, 8)),
            ee_site=allegro.PALM_SITE,
            home_q=(0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7854),
            gripper=None,
            max_joint_velocity=2.0,
            hand="right",
        ),
    ),
    hands=(allegro.make_hand(arm="right"),),
    control_rate_hz=90.0,
    kinematic_model=franka_kinematic,
    workspace_min=(0.15, -0.6, TABLE_TOP + 0.05),
    workspace_max=(0.85, 0.6, 0.95),
    cameras=("scene", "wrist"),
    notes="Panda without its hand (panda_nohand.xml); the Allegro's palm site is the end effector.",
)

KINOVA_SPEC = RobotSpec(
    setup="kinova-allegro",
    description="Kinova Gen3 (stands in for the paper's Jaco) + right Allegro hand; cube and peg",
    arms=(
        ArmSpec(
            name="right",
            joint_names=tuple(f"joint_{i}" for i in range(1, 8)),
            ee_site=allegro.PALM_SITE,
            home_q=(0.0, 0.26179939, 3.14159265, -2.26892803, 0.0, 0.95993109, 1.57079633),
            gripper=None,
            max_joint_velocity=1.5,
            hand="right",
        ),
    ),
    hands=(allegro.make_hand(arm="right"),),
    control_rate_hz=60.0,
    kinematic_model=kinova_kinematic,
    workspace_min=(0.2, -0.6, TABLE_TOP + 0.05),
    workspace_max=(0.85, 0.6, 0.95),
    cameras=("scene", "wrist"),
    notes=(
        "Menagerie has no Kinova Jaco (the paper's j2n6s300); the 7-DoF Kinova Gen3 stands in. "
        "60 Hz as the reference's Kinova operator."
    ),
)
