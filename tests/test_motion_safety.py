"""Jump rejection and end-effector rate limits on the hand → target path."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.safety import JumpGuard, limit_pose_step
from retarget.transforms import quat_from_axis_angle, quat_to_mat, rotation_angle

DT = 1 / 90


def test_smooth_motion_passes_the_jump_guard() -> None:
    g = JumpGuard()
    for i in range(100):
        usable, settled = g.check(np.array([0.01 * i, 0, 0]), i * DT)  # 0.9 m/s
        assert usable and not settled
    assert g.jumps == 0


def test_a_jump_is_ignored_until_the_wrist_settles() -> None:
    g = JumpGuard(max_jump_m=0.05, settle_frames=5)
    t = 0.0
    for _ in range(3):
        assert g.check(np.zeros(3), t)[0]
        t += DT
    usable, _ = g.check(np.array([0.2, 0, 0]), t)  # 20 cm in one frame
    assert not usable and g.jumps == 1
    results = []
    for _ in range(6):
        t += DT
        results.append(g.check(np.array([0.2, 0, 0.001]), t))
    assert [u for u, _ in results] == [False, False, False, False, True, True]
    assert [s for _, s in results] == [False, False, False, False, True, False]


def test_a_long_gap_allows_a_proportionally_longer_step() -> None:
    g = JumpGuard(max_jump_m=0.05, max_speed=3.0)
    g.check(np.zeros(3), 0.0)
    assert g.check(np.array([0.2, 0, 0]), 0.1)[0]  # 2 m/s over 100 ms: a real motion


def test_position_step_is_limited_to_max_speed() -> None:
    p, R = limit_pose_step(
        np.zeros(3), np.eye(3), np.array([1.0, 0, 0]), np.eye(3),
        max_speed=0.9, max_angular_speed=3.0, dt=DT,
    )  # fmt: skip
    assert np.linalg.norm(p) == pytest.approx(0.9 * DT)
    np.testing.assert_allclose(R, np.eye(3))


def test_rotation_step_is_limited_to_max_angular_speed() -> None:
    R_new = quat_to_mat(quat_from_axis_angle([0, 0, 1], 1.0))
    _, R = limit_pose_step(
        np.zeros(3), np.eye(3), np.zeros(3), R_new, max_speed=1.0, max_angular_speed=2.0, dt=DT
    )
    assert rotation_angle(R) == pytest.approx(2.0 * DT)
    assert rotation_angle(R_new @ R.T) == pytest.approx(1.0 - 2.0 * DT)


def test_small_steps_pass_unchanged() -> None:
    R_new = quat_to_mat(quat_from_axis_angle([1, 0, 0], 0.01))
    p, R = limit_pose_step(
        np.zeros(3), np.eye(3), np.array([0.005, 0, 0]), R_new,
        max_speed=1.0, max_angular_speed=3.0, dt=DT,
    )  # fmt: skip
    np.testing.assert_allclose(p, [0.005, 0, 0])
    np.testing.assert_allclose(R, R_new)
