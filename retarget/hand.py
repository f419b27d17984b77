"""The tracked hand: WebXR joint indices, the wrist and palm frames, and pinch distances."""

from __future__ import annotations

from enum import IntEnum

import numpy as np
import numpy.typing as npt

from retarget.transforms import quat_to_mat

Array = npt.NDArray[np.float64]


class Joint(IntEnum):
    """WebXR Hand Input joint order (25 joints)."""

    WRIST = 0
    THUMB_METACARPAL = 1
    THUMB_PHALANX_PROXIMAL = 2
    THUMB_PHALANX_DISTAL = 3
    THUMB_TIP = 4
    INDEX_METACARPAL = 5
    INDEX_PHALANX_PROXIMAL = 6
    INDEX_PHALANX_INTERMEDIATE = 7
    INDEX_PHALANX_DISTAL = 8
    INDEX_TIP = 9
    MIDDLE_METACARPAL = 10
    MIDDLE_PHALANX_PROXIMAL = 11
    MIDDLE_PHALANX_INTERMEDIATE = 12
    MIDDLE_PHALANX_DISTAL = 13
    MIDDLE_TIP = 14
    RING_METACARPAL = 15
    RING_PHALANX_PROXIMAL = 16
    RING_PHALANX_INTERMEDIATE = 17
    RING_PHALANX_DISTAL = 18
    RING_TIP = 19
    PINKY_METACARPAL = 20
    PINKY_PHALANX_PROXIMAL = 21
    PINKY_PHALANX_INTERMEDIATE = 22
    PINKY_PHALANX_DISTAL = 23
    PINKY_TIP = 24


def wrist_pose(joints: Array) -> tuple[Array, Array]:
    """(position [m], rotation matrix) of the wrist from a (25, 7) wxyz joint array."""
    return joints[Joint.WRIST, :3].copy(), quat_to_mat(joints[Joint.WRIST, 3:7])


def palm_frame_from_positions(positions: Array, side: str = "right") -> Array:
    """Orthonormal wrist rotation from joint positions alone (for sources without orientations).

    Axes follow the WebXR wrist convention: −Z from the wrist towards the middle of the index and
    pinky metacarpals, +Y out of the back of the hand, +X completing a right-handed frame. The
    reference system used the raw (non-orthogonal) knuckle vectors; here Gram–Schmidt makes it exact.
    """
    wrist = positions[Joint.WRIST, :3]
    index = positions[Joint.INDEX_METACARPAL, :3] - wrist
    pinky = positions[Joint.PINKY_METACARPAL, :3] - wrist
    minus_z = index + pinky
    z = -minus_z / np.linalg.norm(minus_z)
    # For a right hand the index is on −X; across-the-palm vector index→pinky points to +X.
    across = pinky - index if side == "right" else index - pinky
    x = across - np.dot(across, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def pinch_distance(joints: Array) -> float:
    """Thumb-tip to index-tip distance [m]."""
    return float(np.linalg.norm(joints[Joint.THUMB_TIP, :3] - joints[Joint.INDEX_TIP, :3]))
