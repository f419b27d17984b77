"""mink IK on the real Panda model: reaching, limits, failure holds, model consistency."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from retarget.ik import ArmIK, IKFailed
from robots import panda

DT = 1 / 90


@pytest.fixture(scope="module")
def kin_model() -> mujoco.MjModel:
    return panda.kinematic_model()


def test_reaches_a_target_ten_centimetres_away(kin_model: mujoco.MjModel) -> None:
    ik = ArmIK(kin_model, panda.SPEC.arms, dt=DT)
    p0, R0 = ik.ee_pose("right")
    target = p0 + [0.08, -0.1, -0.08]
    for _ in range(90):
        ik.solve({"right": (target, R0)})
    p, R = ik.ee_pose("right")
    assert np.linalg.norm(p - target) < 1e-3
    assert np.abs(R - R0).max() < 1e-2


def test_joint_velocity_limit_bounds_each_tick(kin_model: mujoco.MjModel) -> None:
    ik = ArmIK(kin_model, panda.SPEC.arms, dt=DT)
    p0, R0 = ik.ee_pose("right")
    q_prev = ik.arm_q()["right"]
    vmax = panda.SPEC.arms[0].max_joint_velocity
    for _ in range(20):
        q = ik.solve({"right": (p0 + [0.0, 0.4, -0.2], R0)})["right"]
        assert np.abs(q - q_prev).max() <= vmax * DT * 1.001
        q_prev = q


def test_unreachable_target_stays_within_joint_limits(kin_model: mujoco.MjModel) -> None:
    ik = ArmIK(kin_model, panda.SPEC.arms, dt=DT)
    _, R0 = ik.ee_pose("right")
    for _ in range(300):
        q = ik.solve({"right": (np.array([2.0, 0.0, 0.5]), R0)})["right"]
    lo = kin_model.jnt_range[:7, 0]
    hi = kin_model.jnt_range[:7, 1]
    assert np.isfinite(q).all()
    assert (q >= lo - 1e-3).all() and (q <= hi + 1e-3).all()


def test_non_finite_target_raises_and_holds_configuration(kin_model: mujoco.MjModel) -> None:
    ik = ArmIK(kin_model, panda.SPEC.arms, dt=DT)
    q_before = ik.arm_q()["right"]
    _, R0 = ik.ee_pose("right")
    with pytest.raises(IKFailed):
        ik.solve({"right": (np.array([np.nan, 0, 0]), R0)})
    np.testing.assert_array_equal(ik.arm_q()["right"], q_before)


def test_kinematic_model_site_matches_the_scene(kin_model: mujoco.MjModel) -> None:
    scene = panda.build_scene()
    d_scene, d_kin = mujoco.MjData(scene), mujoco.MjData(kin_model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(kin_model.jnt_range[:7, 0], kin_model.jnt_range[:7, 1])
        for i, name in enumerate(panda.ARM_JOINTS):
            d_scene.qpos[scene.joint(name).qposadr[0]] = q[i]
            d_kin.qpos[kin_model.joint(name).qposadr[0]] = q[i]
        mujoco.mj_kinematics(scene, d_scene)
        mujoco.mj_kinematics(kin_model, d_kin)
        np.testing.assert_allclose(d_scene.site("ee").xpos, d_kin.site("ee").xpos, atol=1e-9)
        np.testing.assert_allclose(d_scene.site("ee").xmat, d_kin.site("ee").xmat, atol=1e-9)
