"""Clutched relative arm mapping: operator hand motion since engage → end-effector target.

The convention (docs/protocol.md, "Mapping convention"): at engage the head's yaw defines the operator's forward; hand motion
since engage maps forward → robot +X, left → +Y, up → +Z, times the motion scale; wrist rotation
since engage is applied to the end-effector orientation at engage in the same aligned frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from retarget.transforms import rot_y, rot_z

Array = npt.NDArray[np.float64]

# Yaw-frame axes (x right, y up, z back) → robot base axes (x forward, y left, z up).
R_BASE_YAWFRAME = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Anchor:
    p_xr_hand: Array  # wrist position at engage, WebXR local-floor [m]
    R_xr_hand: Array
    p_base_ee: Array  # end-effector at engage, robot base frame [m]
    R_base_ee: Array
    R_base_xr: Array  # the rotation that takes WebXR vectors into the robot base frame


class ClutchedArmMapper:
    """Maps one operator wrist onto one end effector, relative to an anchor taken at engage."""

    def __init__(
        self,
        *,
        scale: float = 1.0,
        facing_operator: bool = False,
        workspace_min: npt.ArrayLike | None = None,
        workspace_max: npt.ArrayLike | None = None,
    ) -> None:
        self.scale = scale
        self.facing_operator = facing_operator
        self.workspace_min = None if workspace_min is None else np.asarray(workspace_min, float)
        self.workspace_max = None if workspace_max is None else np.asarray(workspace_max, float)
        self.anchor: Anchor | None = None
        self.clipped = False  # the last target was clipped to the workspace box

    def rotation_base_from_xr(self, head_yaw_rad: float) -> Array:
        """R_base_xr for an operator whose forward is `head_yaw_rad` about WebXR +Y."""
        R = R_BASE_YAWFRAME @ rot_y(head_yaw_rad).T
        if self.facing_operator:
            R = rot_z(np.pi) @ R
        return R

    def set_anchor(
        self,
        p_xr_hand: Array,
        R_xr_hand: Array,
        p_base_ee: Array,
        R_base_ee: Array,
        head_yaw_rad: float,
    ) -> None:
        """Clutch in: from now on, motion is measured from this hand pose and this EE pose."""
        self.anchor = Anchor(
            p_xr_hand=np.array(p_xr_hand, float),
            R_xr_hand=np.array(R_xr_hand, float),
            p_base_ee=np.array(p_base_ee, float),
            R_base_ee=np.array(R_base_ee, float),
            R_base_xr=self.rotation_base_from_xr(head_yaw_rad),
        )

    def reanchor(
        self, p_xr_hand: Array, R_xr_hand: Array, p_base_ee: Array, R_base_ee: Array
    ) -> None:
        """Clutch in again (a new input or a re-grip) keeping the operator's forward of engage."""
        if self.anchor is None:
            raise RuntimeError("set_anchor() must be called before reanchor()")
        self.anchor = Anchor(
            p_xr_hand=np.array(p_xr_hand, float),
            R_xr_hand=np.array(R_xr_hand, float),
            p_base_ee=np.array(p_base_ee, float),
            R_base_ee=np.array(R_base_ee, float),
            R_base_xr=self.anchor.R_base_xr,
        )

    def clear_anchor(self) -> None:
        self.anchor = None

    def target_in_base(self, p_xr_hand: Array, R_xr_hand: Array) -> tuple[Array, Array]:
        """End-effector target (position [m], rotation) in the robot base frame."""
        a = self.anchor
        if a is None:
            raise RuntimeError("set_anchor() must be called before target_in_base()")
        dp_base = a.R_base_xr @ (np.asarray(p_xr_hand) - a.p_xr_hand)
        p = a.p_base_ee + self.scale * dp_base
        if self.workspace_min is not None and self.workspace_max is not None:
            clipped = np.clip(p, self.workspace_min, self.workspace_max)
            self.clipped = bool((clipped != p).any())
            p = clipped
        R_rel_xr = np.asarray(R_xr_hand) @ a.R_xr_hand.T
        R_rel_base = a.R_base_xr @ R_rel_xr @ a.R_base_xr.T
        return p, R_rel_base @ a.R_base_ee
