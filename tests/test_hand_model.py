"""Hand frames: the orthonormal palm frame from positions, and pinch distances."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.hand import Joint, palm_frame_from_positions, pinch_distance, wrist_pose
from retarget.synthetic_hand import synthetic_hand
from retarget.transforms import quat_from_axis_angle, quat_to_mat, rotation_angle


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("seed", range(5))
def test_palm_frame_is_orthonormal_and_matches_wrist_orientation(side: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, np.pi))
    joints = synthetic_hand((0.1, 1.2, -0.3), q, side=side)
    R = palm_frame_from_positions(joints, side=side)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # The synthetic hand's knuckles are not symmetric about the wrist's −Z, so the palm frame is
    # the wrist frame turned a few degrees about the palm normal — never more.
    assert rotation_angle(R.T @ quat_to_mat(q)) < np.radians(8)


def test_wrist_pose_reads_position_and_rotation() -> None:
    q = quat_from_axis_angle([0, 1, 0], 0.5)
    p, R = wrist_pose(synthetic_hand((0.3, 1.0, -0.2), q))
    np.testing.assert_allclose(p, [0.3, 1.0, -0.2])
    np.testing.assert_allclose(R, quat_to_mat(q), atol=1e-12)


def test_pinch_distance_shrinks_to_five_millimetres() -> None:
    d = [pinch_distance(synthetic_hand((0, 1, 0), pinch=p)) for p in (0.0, 0.5, 1.0)]
    assert d[0] > 0.08
    assert d[0] > d[1] > d[2]
    assert d[2] == pytest.approx(0.005, abs=1e-6)


def test_joint_order_is_webxr_hand_input_order() -> None:
    assert len(Joint) == 25
    assert Joint.THUMB_TIP == 4 and Joint.INDEX_TIP == 9 and Joint.PINKY_TIP == 24
