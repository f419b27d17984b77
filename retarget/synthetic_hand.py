"""A plausible 25-joint WebXR hand, for tests, benchmarks and scripted clients."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from retarget.hand import Joint
from retarget.transforms import quat_to_mat

Array = npt.NDArray[np.float64]

# Joint positions [m] of a relaxed right hand in its wrist frame (WebXR: −Z towards the fingers,
# +Y out of the back of the hand, thumb on −X). Rows follow `Joint`.
_RIGHT_HAND_OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.025, -0.010, -0.020],
        [-0.045, -0.015, -0.045],
        [-0.055, -0.015, -0.070],
        [-0.060, -0.015, -0.090],
        [-0.020, 0.000, -0.030],
        [-0.025, 0.000, -0.090],
        [-0.027, 0.000, -0.130],
        [-0.028, 0.000, -0.155],
        [-0.029, 0.000, -0.175],
        [0.000, 0.000, -0.030],
        [0.000, 0.000, -0.095],
        [0.000, 0.000, -0.140],
        [0.000, 0.000, -0.167],
        [0.000, 0.000, -0.190],
        [0.015, 0.000, -0.030],
        [0.020, 0.000, -0.090],
        [0.021, 0.000, -0.130],
        [0.022, 0.000, -0.155],
        [0.023, 0.000, -0.175],
        [0.025, 0.000, -0.030],
        [0.040, 0.000, -0.080],
        [0.042, 0.000, -0.110],
        [0.044, 0.000, -0.130],
        [0.045, 0.000, -0.148],
    ]
)


_FINGER_ROWS = {
    "index": (5, 6, 7, 8, 9),
    "middle": (10, 11, 12, 13, 14),
    "ring": (15, 16, 17, 18, 19),
    "pinky": (20, 21, 22, 23, 24),
}
_THUMB_ROWS = (1, 2, 3, 4)
# Flexion [rad] at full curl for the MCP, PIP and DIP joints (a loose fist).
_CURL_ANGLES = (1.3, 1.5, 0.9)
MAX_CURL = 1.2  # a tight fist: 1.56 / 1.8 / 1.08 rad


def _rot_x(a: float) -> Array:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _flex_chain(offsets: Array, rows: tuple[int, ...], angles: tuple[float, ...]) -> None:
    """Bend a finger towards the palm (−Y): each joint rotates everything beyond it about X."""
    for k, angle in enumerate(angles):
        pivot = offsets[rows[k + 1]].copy()
        R = _rot_x(-angle)
        for r in rows[k + 2 :]:
            offsets[r] = pivot + R @ (offsets[r] - pivot)


def synthetic_hand(
    wrist_position: npt.ArrayLike,
    wrist_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    *,
    pinch: float = 0.0,
    side: str = "right",
    curl: float = 0.0,
    pinch_with: str = "index",
    scale: float = 1.0,
    curls: Mapping[str, float] | None = None,
) -> Array:
    """(25, 7) joint poses `px py pz qw qx qy qz`.

    `curl` 0 (open) … 1 (loose fist) bends index to pinky; `curls` overrides it per finger and
    may reach `MAX_CURL` (a tighter fist). `pinch` 0 (open) … 1 brings the thumb tip and the
    `pinch_with` fingertip to 5 mm apart (opposition when it is not the index). `scale` sizes
    the whole hand (1: a 19 cm wrist → middle-tip hand).
    """
    offsets = _RIGHT_HAND_OFFSETS * float(scale)
    for finger, rows in _FINGER_ROWS.items():
        c = float(np.clip((curls or {}).get(finger, np.clip(curl, 0.0, 1.0)), 0.0, MAX_CURL))
        if c > 0.0:
            _flex_chain(offsets, rows, tuple(c * a for a in _CURL_ANGLES))
    if side == "left":
        offsets[:, 0] *= -1.0
    tip_row = _FINGER_ROWS[pinch_with][-1]
    thumb, index = offsets[Joint.THUMB_TIP].copy(), offsets[tip_row].copy()
    gap = index - thumb
    closing = np.clip(pinch, 0.0, 1.0) * (1.0 - 0.005 / np.linalg.norm(gap)) / 2.0
    offsets[Joint.THUMB_TIP] = thumb + closing * gap
    offsets[tip_row] = index - closing * gap
    q = np.asarray(wrist_wxyz, dtype=np.float64)
    R = quat_to_mat(q)
    positions = np.asarray(wrist_position, dtype=np.float64) + offsets @ R.T
    return np.hstack([positions, np.tile(q / np.linalg.norm(q), (len(Joint), 1))])


def head_pose(position: npt.ArrayLike = (0.0, 1.6, 0.0), yaw_rad: float = 0.0) -> Array:
    """Head pose `px py pz qw qx qy qz`, turned `yaw_rad` about +Y (0 = looking along −Z)."""
    q = np.array([np.cos(yaw_rad / 2), 0.0, np.sin(yaw_rad / 2), 0.0])
    return np.concatenate([np.asarray(position, dtype=np.float64), q])
