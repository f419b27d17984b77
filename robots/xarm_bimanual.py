"""The `xarm7-bimanual` setup: two xArm7 arms with their grippers, side by side, facing a table.

Both arms come from one Menagerie file, attached twice with MjSpec under the prefixes `left/` and
`right/`. The IK keeps the arms apart from each other and from the table with mink
CollisionAvoidanceLimits over the forearm and wrist meshes and proxies fitted to the grippers'
bodies and fingers, each pair with its own margin (`fitted_collision_pairs`), and firms up an
arm's posture prior while it lags its target, so that arms that crossed unwind
(docs/robots.md, "Tasks and success").
"""

from __future__ import annotations

import mujoco

from robots import xarm7
from robots.scene_parts import (
    add_bowl,
    add_cube,
    add_floor_and_light,
    add_scene_camera,
    add_table,
)
from robots.scene_tasks import ObjectStart, SceneTask, handed_over
from robots.spec import RobotSpec

ARM_Y = 0.3  # [m] each base sits ±0.3 m from the centre line
TABLE_TOP = xarm7.TABLE_TOP
GRIPPER_PROXY = xarm7.GRIPPER_PROXY
_CHECKED = xarm7.CHECKED_LINKS
_PROXIES = xarm7.PROXIES


def _two_arms(*, scene: bool, fitted: bool = False) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "xarm7_bimanual"
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    for side, y in (("left", ARM_Y), ("right", -ARM_Y)):
        mount = spec.worldbody.add_site(name=f"{side}_mount", pos=[0.0, y, 0.0])
        spec.attach(xarm7.load_arm(), site=mount, prefix=f"{side}/")
        if not scene:
            xarm7.add_gripper_proxies(spec, prefix=f"{side}/")
            if fitted:
                xarm7.add_fitted_gripper_proxies(spec, prefix=f"{side}/")
    # The table is part of the kinematic model too: the IK keeps the arms off it.
    add_table(spec, center_xy=(0.5, 0.0), half_size=(0.25, 0.5), top_z=TABLE_TOP)
    if scene:
        add_floor_and_light(spec)
        add_cube(spec, pos=(0.45, 0.2, TABLE_TOP + 0.025))
        add_cube(spec, name="cube2", pos=(0.45, -0.2, TABLE_TOP + 0.025))
        add_bowl(spec, pos=(0.55, 0.0, TABLE_TOP))
        add_scene_camera(spec, name="scene", pos=(1.4, 0.0, 0.9), target=(0.4, 0.0, 0.2))
        for side in ("left", "right"):
            xarm7.add_wrist_camera(spec, name=f"{side}_wrist", prefix=f"{side}/")
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960
    return spec


def build_scene() -> mujoco.MjModel:
    return _two_arms(scene=True).compile()


def kinematic_model() -> mujoco.MjModel:
    return _two_arms(scene=False).compile()


# -- the IK's collision proxies and margins (docs/robots.md, "The arms' collision proxies") -----
# Margins [m]: links, and each gripper's enveloping spheres, 4 cm from the other arm's links;
# gripper bodies 4 cm from each other; link4–link7 and the gripper body 4 cm from the table; a
# finger 2 cm from the other gripper's body; the fingers of the two grippers 5 mm from each other
# and 1 cm from the table (their capsules leave the fingertip's corners up to 7 mm out), so that
# both grippers' pads reach a 5 cm cube on the table and each other round it.
LINK_MARGIN = xarm7.LINK_MARGIN
FINGER_LINK_MARGIN = 0.02
FINGER_MARGIN = 0.005
# An arm's posture cost while it lags its target (ArmIK `lagging_posture_cost`): 0.01 → 0.1 over
# a lag of 5 → 15 cm. Two arms that crossed otherwise wind round each other and lock on the way
# back (a local minimum of the IK; docs/robots.md "Arms that cross and come back").
LAGGING_POSTURE_COST = 0.1


def fitted_kinematic_model() -> mujoco.MjModel:
    """The kinematic model with the finger-fitted proxies too (for `fitted_collision_pairs`)."""
    return _two_arms(scene=False, fitted=True).compile()


def fitted_collision_pairs() -> tuple[tuple[tuple[tuple[str, ...], tuple[str, ...]], float], ...]:
    """(pair, margin) for `ArmIK(collision_pairs=…, collision_margins=…)`."""
    arm = lambda side: tuple(f"{side}/{b}" for b in _CHECKED)  # noqa: E731
    envelope = lambda side: tuple(f"{side}/{p}" for p in _PROXIES)  # noqa: E731
    body = lambda side: tuple(f"{side}/{b}" for b in xarm7.GRIPPER_BODY)  # noqa: E731
    fingers = lambda side: tuple(f"{side}/{f}" for f in xarm7.FINGER_PROXIES)  # noqa: E731
    left, right = "left", "right"
    return (
        ((arm(left), arm(right)), LINK_MARGIN),
        ((envelope(left), arm(right)), LINK_MARGIN),
        ((arm(left), envelope(right)), LINK_MARGIN),
        ((body(left), body(right)), LINK_MARGIN),
        ((fingers(left), body(right)), FINGER_LINK_MARGIN),
        ((body(left), fingers(right)), FINGER_LINK_MARGIN),
        ((fingers(left), fingers(right)), FINGER_MARGIN),
        *xarm7.table_pairs(f"{left}/"),
        *xarm7.table_pairs(f"{right}/"),
    )


# The cube in front of the left arm, lifted by the left gripper, then held by the right alone.
TASKS = (
    SceneTask(
        name="xarm7-bimanual/handover",
        language="hand the cube from the left arm to the right arm",
        check=handed_over("cube", giver="left/", taker="right/"),
        objects=("cube", "cube2", "bowl"),
        # The cube 6 × 6 cm round (0.45, 0.2), turned up to 20° either way; the other cube and
        # the bowl 4 × 4 cm round theirs.
        starts=(
            ObjectStart("cube", dx=(-0.03, 0.03), dy=(-0.03, 0.03), yaw=(-20.0, 20.0)),
            ObjectStart("cube2", dx=(-0.02, 0.02), dy=(-0.02, 0.02), yaw=(-20.0, 20.0)),
            ObjectStart("bowl", dx=(-0.02, 0.02), dy=(-0.02, 0.02)),
        ),
    ),
)

SPEC = RobotSpec(
    setup="xarm7-bimanual",
    description="two xArm7 with grippers side by side at a table with two cubes and a bowl",
    arms=(xarm7.arm_spec("left", "left/"), xarm7.arm_spec("right", "right/")),
    control_rate_hz=90.0,
    kinematic_model=fitted_kinematic_model,
    workspace_min=(0.15, -0.7, TABLE_TOP + 0.005),
    workspace_max=(0.8, 0.7, 0.8),
    cameras=("scene", "left_wrist", "right_wrist"),
    collision_pairs=tuple(pair for pair, _ in fitted_collision_pairs()),
    collision_min_distance=LINK_MARGIN,
    collision_margins=tuple(margin for _, margin in fitted_collision_pairs()),
    lagging_posture_cost=LAGGING_POSTURE_COST,
    task_success=True,
    notes=(
        "Left hand drives the left arm, right hand the right arm; one clutch engages both arms "
        "together (each is anchored at its own hand and end effector at engage)."
    ),
)
