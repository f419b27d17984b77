"""The `fr3` setup: a Franka Research 3 with the Franka Hand, driven through franky.

Kinematics: the FR3's kinematic chain (DH parameters, 0.107 m flange, the hand's 0.1034 m TCP
turned −45° about z) is the Panda's, so IK runs on Menagerie's Panda (`panda_nohand`, the
package xrteach already ships with) with the FR3's joint limits written into it. franky-sim
simulates the FR3 from its own `fr3.xml` (a Menagerie FR3 with the Panda hand) and reports the
end-effector pose libfranka computes; tests/test_franka.py checks our FK against that pose.
The `sim` backend reuses the `panda` table scene with the same FR3 limits.
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np

from robots import panda
from robots.base import DriverRequest, Robot
from robots.menagerie import load_spec

ARM_JOINTS = panda.ARM_JOINTS  # joint1 … joint7, the order libfranka uses
# franky-sim's start pose (libfranka's "ready" pose with joint 7 at +45°).
HOME_Q = (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.7854)
# FR3 joint position limits [rad] (Franka's FR3 datasheet; the same as Menagerie's fr3.xml).
Q_MIN = (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159)
Q_MAX = (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159)
# FR3 joint velocity limits [rad/s] (datasheet; franky's defaults for the FR3).
DQ_MAX = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)
DDQ_MAX = 10.0  # [rad/s²] franky's FR3 joint acceleration limit (all joints)
GRIPPER_MAX_WIDTH = 0.08  # [m] Franka Hand, both fingers


def _apply_fr3_limits(model: mujoco.MjModel) -> None:
    for name, lo, hi in zip(ARM_JOINTS, Q_MIN, Q_MAX, strict=True):
        jid = model.joint(name).id
        model.jnt_range[jid] = (lo, hi)
        model.jnt_limited[jid] = 1


def kinematic_model() -> mujoco.MjModel:
    """Robot-only model for IK: Menagerie's Panda arm with FR3 limits and the hand's TCP site."""
    spec = load_spec(panda.MENAGERIE_NAME, "panda_nohand")
    for key in list(spec.keys):
        spec.delete(key)
    hand_quat = [0.9238795, 0.0, 0.0, -0.3826834]  # the hand is turned −45° about link7's z
    spec.body("link7").add_site(
        name=panda.EE_SITE,
        pos=[0.0, 0.0, 0.107 + panda.TCP_OFFSET],
        quat=hand_quat,
        size=[0.005, 0, 0],
    )
    model = spec.compile()
    _apply_fr3_limits(model)
    return model


def build_scene() -> mujoco.MjModel:
    """The `sim` backend's scene: the `panda` table scene with FR3 joint limits."""
    model = panda.build_scene()
    _apply_fr3_limits(model)
    return model


def gripper_width(closure: float) -> float:
    """Franka Hand width [m] for a closure 0 (open) … 1 (closed)."""
    return GRIPPER_MAX_WIDTH * (1.0 - float(np.clip(closure, 0.0, 1.0)))


def gripper_closure(width: float) -> float:
    return float(np.clip(1.0 - width / GRIPPER_MAX_WIDTH, 0.0, 1.0))


# The Panda setup's spec (same kinematics, table and cameras) with FR3 limits and home.
SPEC = replace(
    panda.SPEC,
    setup="fr3",
    description="Franka Research 3 with the Franka Hand (real arm through franky, or simulated)",
    arms=(replace(panda.SPEC.arms[0], home_q=HOME_Q),),
    kinematic_model=kinematic_model,
    task_success=False,
    notes=(
        "IK on Menagerie's Panda with FR3 joint limits (same kinematics as the FR3); "
        "--backend franka drives a real FR3 (or franky-sim) through franky"
    ),
)


def make_franka(request: DriverRequest) -> Robot:
    """`--backend franka`: the FR3 at `--robot-host` through franky (docs/real-robots.md)."""
    from robots.drivers.franka import FrankaDriver, FrankaOptions

    return FrankaDriver(SPEC, request.host, FrankaOptions.from_mapping(request.options))
