"""End-effector pose targets → LIBERO's OSC_POSE delta actions (numpy only: both venvs use it).

robosuite's OSC_POSE controller (control_delta) maps each action in [-1, 1] to a goal offset of up
to `output_max` (LIBERO: 0.05 m per axis, 0.5 rad) from the measured pose, translation in the world
frame and rotation as a world-frame axis-angle applied on the left. The target pose is what the
clutched hand mapping asks for; the action moves towards it by `gain` × the error each control
step, the whole vector shortened (not clipped per axis, which would bend the direction) to ±1.
Gripper: closure 0 (open) … 1 (closed) → −1 … +1, as robosuite's Panda gripper takes it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

POS_LIMIT = 0.05  # [m] LIBERO's OSC_POSE output_max for x, y, z
ROT_LIMIT = 0.5  # [rad] for the axis-angle components


def quat_wxyz_to_mat(q: Array) -> Array:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_rotvec(R: Array) -> Array:
    """The axis-angle vector (angle in [0, π]) of a rotation matrix."""
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * v
    if np.pi - angle < 1e-4:  # near π the antisymmetric part vanishes: use the diagonal
        axis = np.sqrt(np.clip((np.diag(R) + 1.0) / 2.0, 0.0, None))
        k = int(np.argmax(axis))
        signs = np.sign(R[k] + R[:, k])
        signs[k] = 1.0
        axis = axis * np.where(signs == 0, 1.0, signs)
        return angle * axis / np.linalg.norm(axis)
    return angle * v / (2.0 * np.sin(angle))


def _shorten(v: Array) -> Array:
    m = float(np.max(np.abs(v)))
    return v / m if m > 1.0 else v


def delta_action(
    p: Array,
    R: Array,
    p_target: Array,
    R_target: Array,
    closure: float,
    *,
    gain: float = 1.0,
    pos_limit: float = POS_LIMIT,
    rot_limit: float = ROT_LIMIT,
) -> Array:
    """The 7-D OSC_POSE action taking the measured pose (p, R) towards the target."""
    dp = _shorten(gain * (np.asarray(p_target) - p) / pos_limit)
    dr = _shorten(gain * mat_to_rotvec(np.asarray(R_target) @ R.T) / rot_limit)
    g = 2.0 * float(np.clip(closure, 0.0, 1.0)) - 1.0
    return np.concatenate([dp, dr, [g]])
