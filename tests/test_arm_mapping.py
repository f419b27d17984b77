"""Clutched relative mapping: known hand motions in, expected end-effector targets out."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.arm import ClutchedArmMapper
from retarget.transforms import quat_from_axis_angle, quat_to_mat, rot_y, rotation_angle

P_EE = np.array([0.55, 0.0, 0.5])
R_EE = quat_to_mat([0.0, 1.0, 0.0, 0.0])  # pointing down
P_HAND = np.array([0.2, 1.2, -0.35])


def anchored(yaw: float = 0.0, **kw: object) -> ClutchedArmMapper:
    m = ClutchedArmMapper(**kw)  # type: ignore[arg-type]
    m.set_anchor(P_HAND, np.eye(3), P_EE, R_EE, yaw)
    return m


@pytest.mark.parametrize(
    ("xr_delta", "robot_delta"),
    [
        ([0, 0, -0.1], [0.1, 0, 0]),  # forward → +X
        ([-0.1, 0, 0], [0, 0.1, 0]),  # left → +Y
        ([0, 0.1, 0], [0, 0, 0.1]),  # up → +Z
        ([0.05, -0.02, 0.03], [-0.03, -0.05, -0.02]),
    ],
)
def test_hand_displacement_maps_to_robot_axes(xr_delta: list, robot_delta: list) -> None:
    p, R = anchored().target_in_base(P_HAND + xr_delta, np.eye(3))
    np.testing.assert_allclose(p, P_EE + robot_delta, atol=1e-12)
    np.testing.assert_allclose(R, R_EE, atol=1e-12)


@pytest.mark.parametrize("yaw", [np.pi / 2, -0.7, np.pi])
def test_operator_forward_follows_head_yaw_at_engage(yaw: float) -> None:
    forward_xr = rot_y(yaw) @ np.array([0, 0, -0.1])
    p, _ = anchored(yaw).target_in_base(P_HAND + forward_xr, np.eye(3))
    np.testing.assert_allclose(p, P_EE + [0.1, 0, 0], atol=1e-12)


def test_motion_scale_is_a_true_scale_of_displacement() -> None:
    p, _ = anchored(scale=0.3).target_in_base(P_HAND + [0, 0, -0.1], np.eye(3))
    np.testing.assert_allclose(p, P_EE + [0.03, 0, 0], atol=1e-12)


def test_wrist_yaw_turns_end_effector_about_robot_up() -> None:
    R_hand = quat_to_mat(quat_from_axis_angle([0, 1, 0], np.radians(30)))  # turn left
    _, R = anchored().target_in_base(P_HAND, R_hand)
    R_rel = R @ R_EE.T
    assert rotation_angle(R_rel) == pytest.approx(np.radians(30))
    axis = np.array(
        [R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]]
    )
    np.testing.assert_allclose(axis / np.linalg.norm(axis), [0, 0, 1], atol=1e-12)


def test_wrist_roll_about_forward_rolls_about_robot_x() -> None:
    R_hand = quat_to_mat(quat_from_axis_angle([0, 0, -1], np.radians(20)))
    _, R = anchored().target_in_base(P_HAND, R_hand)
    R_rel = R @ R_EE.T
    axis = np.array(
        [R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]]
    )
    np.testing.assert_allclose(axis / np.linalg.norm(axis), [1, 0, 0], atol=1e-12)


def test_robot_facing_operator_mirrors_the_map() -> None:
    p, _ = anchored(facing_operator=True).target_in_base(P_HAND + [0, 0, -0.1], np.eye(3))
    np.testing.assert_allclose(p, P_EE + [-0.1, 0, 0], atol=1e-12)


def test_targets_are_clamped_to_the_workspace_box() -> None:
    m = anchored(workspace_min=[0.2, -0.5, 0.1], workspace_max=[0.7, 0.5, 0.8])
    p, _ = m.target_in_base(P_HAND + [0, 0, -1.0], np.eye(3))
    np.testing.assert_allclose(p, [0.7, 0.0, 0.5])


def test_re_anchoring_keeps_the_target_where_it_was() -> None:
    m = anchored()
    p1, R1 = m.target_in_base(P_HAND + [0, 0, -0.1], np.eye(3))
    m.set_anchor(P_HAND + [0, 0, -0.1], np.eye(3), p1, R1, 0.0)
    p2, R2 = m.target_in_base(P_HAND + [0, 0, -0.1], np.eye(3))
    np.testing.assert_allclose(p2, p1)
    np.testing.assert_allclose(R2, R1)
