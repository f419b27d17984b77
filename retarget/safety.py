"""Motion safety on the hand → target path: jump rejection and end-effector rate limits."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from retarget.transforms import rotation_angle

Array = npt.NDArray[np.float64]


class JumpGuard:
    """Ignores a tracked wrist that leaps between consecutive frames until it settles.

    Hand tracking sometimes swaps hands or snaps a lost hand back several centimetres away. A
    frame whose wrist moved more than `max_jump_m` (or `max_speed` × the time since the last frame,
    whichever is larger) from the previous one starts a settling period; the wrist must then move
    less than `max_jump_m` between `settle_frames` consecutive frames before it drives again, and
    the caller re-anchors there so the robot does not follow the jump.
    """

    def __init__(
        self, max_jump_m: float = 0.05, max_speed: float = 3.0, settle_frames: int = 5
    ) -> None:
        self.max_jump_m = max_jump_m
        self.max_speed = max_speed
        self.settle_frames = settle_frames
        self._last_p: Array | None = None
        self._last_t: float = 0.0
        self._calm = settle_frames
        self.jumps = 0

    def reset(self) -> None:
        self._last_p = None
        self._calm = self.settle_frames

    def check(self, p: Array, t_s: float) -> tuple[bool, bool]:
        """(usable, settled_now): `usable` False while settling; `settled_now` on the frame it ends."""
        last, self._last_p = self._last_p, np.array(p, dtype=np.float64)
        last_t, self._last_t = self._last_t, t_s
        if last is None:
            return True, False
        step = float(np.linalg.norm(p - last))
        allowed = max(self.max_jump_m, self.max_speed * max(0.0, t_s - last_t))
        if step > allowed:
            if self._calm >= self.settle_frames:
                self.jumps += 1
            self._calm = 0
            return False, False
        if self._calm < self.settle_frames:
            self._calm += 1 if step < self.max_jump_m else 0
            if self._calm >= self.settle_frames:
                return True, True
            return False, False
        return True, False


def limit_pose_step(
    p_prev: Array,
    R_prev: Array,
    p_new: Array,
    R_new: Array,
    *,
    max_speed: float,
    max_angular_speed: float,
    dt: float,
) -> tuple[Array, Array]:
    """Move from (p_prev, R_prev) towards (p_new, R_new) by at most the speeds [m/s, rad/s] × dt."""
    dp = p_new - p_prev
    dist = float(np.linalg.norm(dp))
    max_step = max_speed * dt
    p = p_new if dist <= max_step else p_prev + dp * (max_step / dist)
    R_delta = R_new @ R_prev.T
    angle = rotation_angle(R_delta)
    max_angle = max_angular_speed * dt
    if angle <= max_angle or angle < 1e-9:
        return p, R_new
    # Rodrigues on the rotation axis, shortened to the allowed angle.
    axis = np.array(
        [
            R_delta[2, 1] - R_delta[1, 2],
            R_delta[0, 2] - R_delta[2, 0],
            R_delta[1, 0] - R_delta[0, 1],
        ]
    )
    norm = np.linalg.norm(axis)
    if norm < 1e-9:  # angle ≈ π: any perpendicular axis is as good; keep the previous orientation
        return p, R_prev
    k = axis / norm
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R_step = np.eye(3) + np.sin(max_angle) * K + (1 - np.cos(max_angle)) * K @ K
    return p, R_step @ R_prev
