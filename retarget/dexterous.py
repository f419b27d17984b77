"""Dexterous-hand retargeting: operator fingertips in their wrist frame → fingertip targets.

This module owns the mapping (`DexterousRetargeter` → `FingerTargets`). The operator's fingertips
(and the thumb-to-finger vectors) are expressed in the WebXR wrist frame, scaled finger by finger
(retarget/hand_geometry.py measures both hands), and become targets in the robot's palm site
frame, which follows the same axis convention. The IK (retarget/ik.py) solves them with the
hand's terms assembled by retarget/finger_tasks.py:

- `FingertipsTask`: every robot fingertip site's position in the palm frame (retarget/tasks/);
- one `PinchVectorTask` per finger: the thumb-tip → finger-tip vector in the palm frame, whose cost
  rises as the operator's thumb and that finger close (so pinches are exact even when the scaled
  fingertip positions are out of the robot's reach), and a `CoreDistanceTask` so the pads face;
- a `JointCouplingTask`, the thumb–finger collision limits (retarget/limits/), and the posture
  task and the joint-range and velocity limits shared with the arm.

The thumb is one more fully 3-D fingertip target: no fixed height, no zones, no calibration.
Fingers the robot lacks (the pinky on four-finger hands) are ignored.

The names that lived here before the split are re-exported (`__all__`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from retarget.finger_tasks import FingertipTasks
from retarget.hand_geometry import (
    FINGER_CHAIN,
    TIP_JOINT,
    HandGeometry,
    HandSizeEstimator,
    finger_length,
    fingertips_in_wrist,
    hand_length,
    robot_hand_length,
)
from retarget.limits import HandCollisions, NearCollisionLimit, collision_step_bound
from retarget.tasks import (
    CoreDistanceTask,
    FingertipsTask,
    HandTask,
    JointCouplingTask,
    PinchVectorTask,
)
from robots.spec import HandSpec

__all__ = [
    "CoreDistanceTask",
    "DexterousRetargeter",
    "FingerTargets",
    "FingertipTasks",
    "FingertipsTask",
    "HandCollisions",
    "HandGeometry",
    "HandSizeEstimator",
    "HandTask",
    "JointCouplingTask",
    "NearCollisionLimit",
    "PinchVectorTask",
    "collision_step_bound",
    "finger_length",
    "fingertips_in_wrist",
    "hand_length",
    "robot_hand_length",
]

Array = npt.NDArray[np.float64]


@dataclass
class FingerTargets:
    """Targets in the robot palm-site frame [m]."""

    tips: dict[str, Array]  # finger → position
    pinch: dict[str, tuple[Array, float]]  # finger → (thumb → finger vector, task cost)
    tip_costs: dict[str, float]  # finger → position-task cost (lowered for a pinching pair)
    # Fingers whose thumb–finger collision limit is on (hysteresis on the operator's tip gap).
    guarded: frozenset[str] = frozenset()
    # 0 … 1: how far the operator's thumb is into opposing some finger (their tips from
    # `oppose_far` to `pinch_far` apart); scales `HandSpec.posture_overrides`.
    opposition: float = 0.0


class DexterousRetargeter:
    """Per-frame fingertip targets for one robot hand (targets only; `ik.ArmIK` solves them).

    Each finger is scaled on its own: the operator's base → tip vector (thumb from its CMC joint,
    fingers from their MCP), times robot / operator finger length (the thumb: the hand scale),
    starts at the robot finger's base. A straight operator finger thus asks for exactly a straight robot finger, whatever the
    two hands' proportions; a curled one for a proportionally curled one.
    """

    def __init__(
        self,
        hand: HandSpec,
        geometry: HandGeometry,
        *,
        low_pass: float | None = None,
        pinch_cost: float = 4.0,
        pinch_near: float = 0.02,
        pinch_far: float = 0.05,
        oppose_far: float = 0.10,
        guard_on: float = 0.06,
        guard_off: float = 0.075,
        pinch_relax: float | None = None,
    ) -> None:
        """`low_pass` in (0, 1]: weight of the new frame in an exponential average (None: off).

        A thumb–finger pair's vector task ramps in as the operator's tips close from `pinch_far`
        to `pinch_near` (the hand's opposition posture overrides from `oppose_far` to `pinch_far`); its collision limit turns on below `guard_on` and off above `guard_off`.
        """
        self.hand = hand
        self.side = hand.hand
        self.geometry = geometry
        self.robot_length = geometry.length
        self.size = HandSizeEstimator(finger=hand.size_finger)
        self.low_pass = low_pass
        self.pinch_cost = pinch_cost
        self.pinch_near = pinch_near
        self.pinch_far = pinch_far
        self.oppose_far = oppose_far
        self.guard_on = guard_on
        self.guard_off = guard_off
        self.pinch_relax = hand.pinch_relax if pinch_relax is None else pinch_relax
        self.fingers = hand.fingers
        self._tip_rows = [TIP_JOINT[f] for f in self.fingers]
        self._base_rows = [FINGER_CHAIN[f][0] for f in self.fingers]
        self._bases = np.array([geometry.bases[f] for f in self.fingers])
        self._robot_lengths = np.array([geometry.finger_lengths[f] for f in self.fingers])
        self._align = np.array([geometry.alignment[f] for f in self.fingers])
        seg = [f for f in self.fingers if hand.segment_scaling and f in geometry.segments]
        self._seg_rows = np.array([self.fingers.index(f) for f in seg], dtype=int)
        self._seg_chain = np.array([FINGER_CHAIN[f] for f in seg], dtype=int).reshape(-1, 4)
        self._seg_lengths = np.array([geometry.segments[f] for f in seg]).reshape(-1, 3)
        self._filtered: Array | None = None
        self._guarded: set[str] = set()

    @property
    def scale(self) -> float:
        """Hand scale (robot / operator hand length): the scaled human pinch point uses it."""
        return self.robot_length / self.size.length

    def finger_scales(self) -> Array:
        human = np.array([self.size.finger_lengths[f] for f in self.fingers])
        scales = self._robot_lengths / human
        if "thumb" in self.fingers:
            # The thumb takes the hand scale: robot thumbs are long for what they can reach
            # (the Allegro's is 1.9× a human's), and its own length ratio put its targets out
            # of its workspace (Allegro fingertip error 39 → 27 mm).
            scales[self.fingers.index("thumb")] = self.scale
        return np.asarray(scales)

    def observe(self, joints: Array, t_s: float) -> None:
        """Feed every tracked frame (engaged or not): the first second measures the hand size."""
        self.size.observe(joints, t_s)

    def reset_filter(self) -> None:
        self._filtered = None
        self._guarded.clear()

    def human_tips(self, joints: Array) -> Array:
        """(n_fingers, 3) operator fingertips in their wrist frame [m], unscaled."""
        return fingertips_in_wrist(joints, self.side)[self._tip_rows]

    def mapped_tips(self, joints: Array) -> Array:
        """(n_fingers, 3) per-finger scaled fingertips in the robot palm frame [m]."""
        return self._mapped(fingertips_in_wrist(joints, self.side))

    def _mapped(self, local: Array) -> Array:
        rel = np.matmul(self._align, (local[self._tip_rows] - local[self._base_rows])[:, :, None])
        out = np.asarray(self._bases + self.finger_scales()[:, None] * rel[:, :, 0])
        if self._seg_rows.size:
            # HandSpec.segment_scaling: each operator bone (MCP → PIP → DIP → tip) scaled to
            # its robot segment, so the target is where the robot's tip would be at the
            # operator's own bend angles (straight still asks for straight).
            pts = local[self._seg_chain]  # (n, 4, 3)
            bones = np.diff(pts, axis=1)
            lens = np.linalg.norm(bones, axis=2, keepdims=True)
            v = (bones * (self._seg_lengths[:, :, None] / np.maximum(lens, 1e-9))).sum(axis=1)
            rows = self._seg_rows
            out[rows] = self._bases[rows] + np.matmul(self._align[rows], v[:, :, None])[:, :, 0]
        return out

    def targets(self, joints: Array) -> FingerTargets:
        local = fingertips_in_wrist(joints, self.side)
        tips = self._mapped(local)
        if self.low_pass is not None:
            if self._filtered is None:
                self._filtered = tips
            else:
                self._filtered = self.low_pass * tips + (1.0 - self.low_pass) * self._filtered
            tips = self._filtered
        by_finger = dict(zip(self.fingers, tips, strict=True))
        pinch = {}
        costs = dict.fromkeys(self.fingers, 1.0)
        if "thumb" not in by_finger:
            return FingerTargets(tips=by_finger, pinch={}, tip_costs=costs)
        human_rows = local[self._tip_rows]
        t = self.fingers.index("thumb")
        human_thumb = human_rows[t]
        # The operator's thumb–finger tip distances, and from them every pair's ramps at once.
        d_all = np.linalg.norm(human_rows - human_thumb, axis=1)
        oppose_all = np.clip(
            (self.oppose_far - d_all) / (self.oppose_far - self.pinch_far), 0.0, 1.0
        )
        close_all = np.clip((self.pinch_far - d_all) / (self.pinch_far - self.pinch_near), 0.0, 1.0)
        thumb = by_finger["thumb"]
        thumb_shift, weight, opposition = np.zeros(3), 0.0, 0.0
        out = dict(by_finger)
        for i, finger in enumerate(self.fingers):
            if i == t:
                continue
            d_human = float(d_all[i])
            opposition = max(opposition, float(oppose_all[i]))
            if d_human < self.guard_on:
                self._guarded.add(finger)
            elif d_human > self.guard_off:
                self._guarded.discard(finger)
            closeness = float(close_all[i])
            if closeness <= 0.0:
                continue
            tip = tips[i]
            # DexPilot-style: the thumb → finger vector shrinks to contact as the operator's
            # tips close, about the midpoint of the two mapped tips; both tip targets move
            # with it, so the position and vector tasks agree instead of pulling apart.
            # At contact the pads stay `pad_contact_distance` apart: the pad sites sit inside
            # the collision geometry, so a zero target would ask the tips into each other.
            gap = tip - thumb
            unit = gap / max(float(np.linalg.norm(gap)), 1e-9)
            v = gap * (1.0 - closeness) + closeness * self.hand.pad_contact_distance * unit
            # The pair meets where the operator's does, at the hand scale (not each finger's).
            mid = 0.5 * self.scale * (human_rows[i] + human_thumb)
            mid = (1.0 - closeness) * 0.5 * (tip + thumb) + closeness * mid
            pinch[finger] = (v, self.pinch_cost * closeness)
            # That the pads meet matters more than where: the meeting point is often beyond
            # the robot thumb's reach, and tip tasks at full cost left the tips touching side
            # by side, pads 15 mm apart.
            relax = 1.0 - self.pinch_relax * closeness
            costs[finger] = min(costs[finger], relax)
            costs["thumb"] = min(costs["thumb"], relax)
            out[finger] = mid + 0.5 * v
            thumb_shift += closeness * (mid - 0.5 * v - thumb)
            weight += closeness
        if weight > 0.0:  # the thumb meets each closing finger; several: their weighted mean
            out["thumb"] = thumb + thumb_shift / weight
        return FingerTargets(
            tips=out,
            pinch=pinch,
            tip_costs=costs,
            guarded=frozenset(self._guarded),
            opposition=opposition,
        )
