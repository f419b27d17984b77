"""Menagerie's right Allegro hand, prepared for retargeting and mounting; the floating `allegro` setup.

`hand_spec()` returns the hand as an MjSpec ready to attach: the palm is shifted so the attachment
frame sits at the base of the palm (where the operator's wrist would be), with fingers along the
frame's +Z, and it gains the sites that retargeting needs (`palm_site`, one pad site per finger).
"""

from __future__ import annotations

import mujoco
import numpy as np

from retarget.transforms import mat_to_quat
from robots.menagerie import load_spec
from robots.scene_parts import add_cube, add_scene_camera, add_table
from robots.scene_tasks import ObjectStart, SceneTask, cube_flipped, pinched_up
from robots.spec import ArmSpec, HandSpec, RobotSpec

MENAGERIE_NAME = "wonik_allegro"
PALM_LENGTH = 0.095  # [m] palm base → finger knuckles along the palm's +Z (palm collision box)
PREFIX = "allegro/"  # names of attached hand elements (an empty prefix breaks saving the model)
HAND_JOINTS = tuple(f"{PREFIX}{f}j{i}" for f in ("ff", "mf", "rf", "th") for i in range(4))
# Relaxed: fingers slightly bent, thumb rotated under the palm so it can oppose each finger.
HOME_Q = (0.0, 0.15, 0.15, 0.15) * 3 + (0.9, 0.3, 0.2, 0.2)
PALM_SITE = f"{PREFIX}palm_site"
FINGERTIP_SITES = (
    ("thumb", f"{PREFIX}th_tip_site"),
    ("index", f"{PREFIX}ff_tip_site"),
    ("middle", f"{PREFIX}mf_tip_site"),
    ("ring", f"{PREFIX}rf_tip_site"),
)
# Pad sites: on the flexion side (+X of the tip body) of each fingertip capsule, near its end.
TIP_RADIUS = 0.012  # [m] fingertip capsule radius
_TIP_SITE_POS = {
    "ff_tip": (0.011, 0.0, 0.026),
    "mf_tip": (0.011, 0.0, 0.026),
    "rf_tip": (0.011, 0.0, 0.026),
    "th_tip": (0.011, 0.0, 0.040),
}
# The palm site in palm coordinates: −Z along the fingers (+Z_palm), +Y out of the back of the
# hand (the fingers flex towards +X_palm), thumb side (+Y_palm) on −X — the WebXR wrist convention.
R_PALM_SITE = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def hand_spec() -> mujoco.MjSpec:
    """The right Allegro hand as an MjSpec whose origin is the base of the palm."""
    spec = load_spec(MENAGERIE_NAME, "right_hand")
    for key in list(spec.keys):
        spec.delete(key)
    palm = spec.body("palm")
    palm.quat = [1.0, 0.0, 0.0, 0.0]
    palm.pos = [0.0, 0.0, PALM_LENGTH]
    palm.add_site(
        name="palm_site",
        pos=[0.0, 0.0, -PALM_LENGTH],
        quat=mat_to_quat(R_PALM_SITE).tolist(),
        size=[0.005, 0, 0],
    )
    for body_name, pos in _TIP_SITE_POS.items():
        body = spec.body(body_name)
        body.add_site(
            name=f"{body_name}_site", pos=list(pos), size=[0.004, 0, 0], rgba=[0.1, 0.8, 0.2, 1]
        )
        # On the capsule's axis behind the pad: pads that touch face each other when their
        # cores are two radii apart (retarget/finger_tasks.py uses `<tip>_core` when present).
        body.add_site(name=f"{body_name}_core", pos=[0.0, 0.0, pos[2]], size=[0.002, 0, 0])
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    return spec


def hand_only_model() -> mujoco.MjModel:
    """The hand alone with a fixed palm (dexterous-retargeting unit tests and benchmarks)."""
    spec = mujoco.MjSpec()
    match_hand_options(spec)
    mount = spec.worldbody.add_site(name="mount")
    spec.attach(hand_spec(), site=mount, prefix=PREFIX)
    return spec.compile()


def match_hand_options(parent: mujoco.MjSpec) -> None:
    """Set the parent's options to the hand's on purpose, so attaching raises no conflict.

    The Allegro model asks for elliptic friction cones and impratio 10 (stable fingertip grasps);
    Menagerie arms use MuJoCo's defaults, and MjSpec.attach would keep the parent's values with a
    warning.
    """
    parent.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    parent.option.impratio = 10.0


_THUMB_LINKS = tuple(f"{PREFIX}th_{b}" for b in ("medial", "distal", "tip"))


def make_hand(arm: str | None) -> HandSpec:
    return HandSpec(
        name="right",
        joint_names=HAND_JOINTS,
        home_q=HOME_Q,
        palm_site=PALM_SITE,
        fingertip_sites=FINGERTIP_SITES,
        size_finger="middle",
        hand="right",
        arm=arm,
        max_joint_velocity=8.0,
        abduction_joints=tuple(f"{PREFIX}{f}j0" for f in ("ff", "mf", "rf")),
        # Thumb rotation held near opposition (home 0.9 rad): see HandSpec.posture_overrides.
        posture_overrides=((f"{PREFIX}thj0", 1.2, 0.05, 0.1),),
        held_damping_cost=0.03,  # see HandSpec.held_damping_cost
        collision_gain=0.5,
        collision_backtrack=True,
        flexion_joints=tuple(
            (finger, tuple(f"{PREFIX}{f}j{i}" for i in (1, 2, 3)))
            for finger, f in (("index", "ff"), ("middle", "mf"), ("ring", "rf"))
        ),
        # Thumb vs each finger's last three links is guarded by retarget/finger_tasks.py (limits
        # with hysteresis); vs the palm and the proximal links always: in a fist the thumb's
        # targets lie across the index finger's proximal link, which the IK put the thumb
        # 20–23 mm through, and the simulated hand, held apart by contact, chattered there
        # (up to 48 mrad a tick).
        self_collision_pairs=(
            ((f"{PREFIX}palm",), _THUMB_LINKS),
            (tuple(f"{PREFIX}{f}_proximal" for f in ("ff", "mf", "rf")), _THUMB_LINKS),
        ),
    )


# -- the floating `allegro` setup -----------------------------------------------------------------
WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_yaw", "wrist_pitch", "wrist_roll")
WRIST_HOME_POS = (0.42, 0.0, 0.36)  # [m] palm base above the table, fingers forward, palm down
TABLE_TOP = 0.2
# Sliding friction between the peg and the table (allegro/peg_lift). With the default (1.5, the
# peg's own) the closing thumb–index pinch, which moves ~8 cm towards the palm side as it closes
# (docs/robots.md), dragged the 2.4 cm wide, 6 cm tall peg along and tipped it over in most runs
# (a push at its middle tips it unless the friction is below radius / height = 0.4).
PEG_TABLE_FRICTION = 0.25
# Palm site at zero wrist joints: fingers along world +X, back of the hand up (operator at rest).
R_WORLD_PALM_HOME = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _add_floating_wrist(spec: mujoco.MjSpec) -> mujoco.MjsSite:
    """Six position-controlled joints (3 slides, yaw-pitch-roll hinges) standing in for a free wrist."""
    parent = spec.worldbody.add_body(name="wrist_base", pos=list(WRIST_HOME_POS))
    axes = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
    for i, (name, axis) in enumerate(zip(WRIST_JOINTS, axes, strict=True)):
        body = parent.add_body(name=f"{name}_link", gravcomp=1.0)
        body.mass = 0.05
        body.inertia = [1e-4, 1e-4, 1e-4]
        slide = i < 3
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_SLIDE if slide else mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(axis),
            # An MjSpec's compiler reads hinge ranges in degrees (its default, as MJCF's).
            range=[-0.35, 0.35]
            if slide
            else np.degrees([-1.4, 1.4] if name == "wrist_pitch" else [-3.0, 3.0]).tolist(),
            damping=5.0 if slide else 0.5,
            armature=0.01,
        )
        kp, kv = (800.0, 80.0) if slide else (60.0, 6.0)
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[kp] + [0] * 9,
            biasprm=[0, -kp, -kv] + [0] * 7,
        )
        parent = body
    # Mount so that the palm site (R_PALM_SITE in the mount frame) starts at R_WORLD_PALM_HOME.
    R_mount = R_WORLD_PALM_HOME @ R_PALM_SITE.T
    return parent.add_site(name="mount", quat=mat_to_quat(R_mount).tolist())


def _floating_spec(*, scene: bool) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "allegro_floating"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    match_hand_options(spec)
    mount = _add_floating_wrist(spec)
    spec.attach(hand_spec(), site=mount, prefix=PREFIX)
    if scene:
        spec.worldbody.add_light(pos=[0.4, 0.0, 1.5], dir=[0, 0, -1])
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            rgba=[0.8, 0.8, 0.8, 1],
        )
        add_table(spec, center_xy=(0.55, 0.0), half_size=(0.3, 0.35), top_z=TABLE_TOP)
        add_cube(spec, name="cube", pos=(0.6, -0.18, TABLE_TOP + 0.03), edge=0.06)
        # 6 cm tall: a pinch from above (the floating wrist rolled, thumb side down) holds it
        # with both pads 2 cm or more from its ends (allegro/peg_lift).
        # On a smooth table (PEG_TABLE_FRICTION): the closing pinch slides it instead of tipping it.
        add_pinch_object(
            spec,
            pos=(0.7, 0.25, TABLE_TOP + 0.03),
            height=0.06,
            table_friction=PEG_TABLE_FRICTION,
        )
        add_scene_camera(spec, name="scene", pos=(1.2, 0.4, 0.75), target=(0.55, 0.0, 0.25))
        spec.body(f"{PREFIX}palm").add_camera(
            name="wrist", pos=[0.06, 0.0, -0.04], xyaxes=[0, 1, 0, -1, 0, 0.6], fovy=75.0
        )
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960
    return spec


def add_pinch_object(
    spec: mujoco.MjSpec,
    *,
    pos: tuple[float, float, float],
    height: float = 0.04,
    table_friction: float | None = None,
) -> None:
    """A `height` tall (4 cm), 2.4 cm wide cylinder of 20 g: small enough to need a thumb–index
    pinch. `pos` is its centre: half its height above the table. `table_friction`: the sliding
    friction of its contact with the `table` geom (an explicit contact pair, which replaces
    MuJoCo's default of the larger of the two geoms' frictions, 1.5 here, for that pair only:
    its grip on the fingers stays 1.5)."""
    body = spec.worldbody.add_body(name="peg", pos=list(pos))
    body.add_freejoint(name="peg_free")
    body.add_geom(
        name="peg",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.012, height / 2, 0],
        mass=0.02,
        rgba=[0.2, 0.6, 0.9, 1.0],
        friction=[1.5, 0.01, 0.001],
        condim=4,
    )
    if table_friction is not None:
        spec.add_pair(
            geomname1="peg",
            geomname2="table",
            condim=3,
            friction=[table_friction, table_friction, 0.005, 0.0001, 0.0001],
        )


def build_scene() -> mujoco.MjModel:
    return _floating_spec(scene=True).compile()


def kinematic_model() -> mujoco.MjModel:
    return _floating_spec(scene=False).compile()


# Where a seeded reset puts the cube and the peg (both tasks; docs/robots.md): the cube 8 × 8 cm
# round (0.6, -0.18), turned up to 15° either way (a push still tips it over an edge, not a
# corner); the peg 6 × 6 cm round (0.7, 0.25), its pinch still inside the workspace.
STARTS = (
    ObjectStart("cube", dx=(-0.04, 0.04), dy=(-0.04, 0.04), yaw=(-15.0, 15.0)),
    ObjectStart("peg", dx=(-0.03, 0.03), dy=(-0.03, 0.03)),
)
# The setup's tasks (status, recording; `--task`, the first is the default).
PEG_LIFT = 0.05  # [m] the peg held this far above where it stood counts as lifted
TASKS = (
    SceneTask(
        name="allegro/cube_flipped",
        language="flip the cube onto another face",
        check=cube_flipped(),
        objects=("cube", "peg"),
        starts=STARTS,
    ),
    SceneTask(
        name="allegro/peg_lift",
        language="pinch the peg and lift it",
        check=pinched_up(
            "peg",
            thumb=f"{PREFIX}th_",
            fingers=tuple(f"{PREFIX}{f}_" for f in ("ff", "mf", "rf")),
            lift=PEG_LIFT,
        ),
        objects=("peg", "cube"),
        starts=STARTS,
    ),
)

SPEC = RobotSpec(
    setup="allegro",
    description=(
        "floating right Allegro hand (wrist follows the operator's wrist) over a table "
        "with a 6 cm cube to flip and a small peg to pinch"
    ),
    arms=(
        ArmSpec(
            name="right",
            joint_names=WRIST_JOINTS,
            ee_site=PALM_SITE,
            home_q=(0.0,) * 6,
            gripper=None,
            max_joint_velocity=3.0,
            hand="right",
        ),
    ),
    hands=(make_hand(arm="right"),),
    control_rate_hz=90.0,
    kinematic_model=kinematic_model,
    workspace_min=(0.1, -0.33, TABLE_TOP + 0.02),
    workspace_max=(0.75, 0.33, 0.7),
    cameras=("scene", "wrist"),
    task_success=True,
    notes=(
        "A 6-DoF position-controlled virtual wrist (3 slides + yaw/pitch/roll hinges) stands in "
        "for the reference's free-floating Isaac Gym hand."
    ),
)
