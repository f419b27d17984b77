"""Dexterous-hand retargeting: operator fingertips in their palm frame → mink tasks on robot tips.

The operator's fingertips (and the thumb-to-finger vectors) are expressed in the WebXR wrist frame,
scaled by `s = robot hand length / operator hand length`, and become targets in the robot's palm
site frame, which follows the same axis convention. The operator's hand length (the wrist → middle
tip bone chain, which does not change as the fingers curl) is measured over the first second of
tracking, so no calibration poses are needed. The IK (retarget/ik.py) solves:

- one `mink.RelativeFrameTask` per robot fingertip site, position only, rooted at the palm site;
- one `PinchVectorTask` per finger: the thumb-tip → finger-tip vector in the palm frame, whose cost
  rises as the operator's thumb and that finger close (so pinches are exact even when the scaled
  fingertip positions are out of the robot's reach);
- a posture task and the joint-range and velocity limits shared with the arm.

The thumb is one more fully 3-D fingertip target: no fixed height, no zones, no calibration.
Fingers the robot lacks (the pinky on four-finger hands) are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from retarget.hand import Joint
from retarget.transforms import quat_to_mat
from robots.spec import HandSpec

Array = npt.NDArray[np.float64]

TIP_JOINT = {
    "thumb": Joint.THUMB_TIP,
    "index": Joint.INDEX_TIP,
    "middle": Joint.MIDDLE_TIP,
    "ring": Joint.RING_TIP,
    "pinky": Joint.PINKY_TIP,
}
# Wrist → fingertip bone chains (WebXR joints) whose summed length is the hand size.
CHAIN = {
    "index": (0, 5, 6, 7, 8, 9),
    "middle": (0, 10, 11, 12, 13, 14),
    "ring": (0, 15, 16, 17, 18, 19),
}
DEFAULT_HAND_LENGTH = 0.19  # [m] wrist → middle tip of an average adult hand, until measured


def fingertips_in_wrist(joints: Array, side: str = "right") -> Array:
    """(25, 3) joint positions [m] in the wrist frame; a left hand is mirrored into a right one."""
    R = quat_to_mat(joints[Joint.WRIST, 3:7])
    local = (joints[:, :3] - joints[Joint.WRIST, :3]) @ R
    if side == "left":
        local = local * np.array([-1.0, 1.0, 1.0])
    return local


def hand_length(joints: Array, finger: str = "middle") -> float:
    """Wrist → fingertip bone-chain length [m] (independent of how curled the finger is)."""
    p = joints[list(CHAIN[finger]), :3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


class HandSizeEstimator:
    """Operator hand length: the median over the first `window_s` of tracking, then frozen."""

    def __init__(self, *, finger: str = "middle", window_s: float = 1.0) -> None:
        self.finger = finger
        self.window_s = window_s
        self._t0: float | None = None
        self._samples: list[float] = []
        self.length: float = DEFAULT_HAND_LENGTH
        self.ready = False

    def reset(self) -> None:
        """Measure again (a new operator)."""
        self._t0 = None
        self._samples.clear()
        self.length = DEFAULT_HAND_LENGTH
        self.ready = False

    def observe(self, joints: Array, t_s: float) -> None:
        if self.ready:
            return
        if self._t0 is None:
            self._t0 = t_s
        length = hand_length(joints, self.finger)
        if 0.08 < length < 0.35:  # reject a garbled frame
            self._samples.append(length)
            self.length = float(np.median(self._samples))
        if t_s - self._t0 >= self.window_s and len(self._samples) >= 5:
            self.ready = True


@dataclass
class FingerTargets:
    """Targets in the robot palm-site frame [m]."""

    tips: dict[str, Array]  # finger → position
    pinch: dict[str, tuple[Array, float]]  # finger → (thumb → finger vector, task cost)
    tip_costs: dict[str, float]  # finger → position-task cost (lowered for a pinching pair)


def robot_hand_length(model: mujoco.MjModel, hand: HandSpec) -> float:
    """Palm site → `size_finger` tip with the fingers straight (joints at 0, clipped to range)."""
    data = mujoco.MjData(model)
    for j in hand.joint_names:
        jid = model.joint(j).id
        lo, hi = model.jnt_range[jid]
        data.qpos[model.jnt_qposadr[jid]] = np.clip(0.0, lo, hi) if lo < hi else 0.0
    mujoco.mj_kinematics(model, data)
    site = dict(hand.fingertip_sites)[hand.size_finger]
    return float(np.linalg.norm(data.site(site).xpos - data.site(hand.palm_site).xpos))


class DexterousRetargeter:
    """Per-frame fingertip targets for one robot hand (targets only; `ik.ArmIK` solves them)."""

    def __init__(
        self,
        hand: HandSpec,
        robot_length: float,
        *,
        low_pass: float | None = None,
        pinch_cost: float = 4.0,
        pinch_near: float = 0.02,
        pinch_far: float = 0.05,
    ) -> None:
        """`low_pass` in (0, 1]: weight of the new frame in an exponential average (None: off)."""
        self.hand = hand
        self.side = hand.hand
        self.robot_length = robot_length
        self.size = HandSizeEstimator(finger=hand.size_finger)
        self.low_pass = low_pass
        self.pinch_cost = pinch_cost
        self.pinch_near = pinch_near
        self.pinch_far = pinch_far
        self.fingers = hand.fingers
        self._rows = [TIP_JOINT[f] for f in self.fingers]
        self._filtered: Array | None = None

    @property
    def scale(self) -> float:
        return self.robot_length / self.size.length

    def observe(self, joints: Array, t_s: float) -> None:
        """Feed every tracked frame (engaged or not): the first second measures the hand size."""
        self.size.observe(joints, t_s)

    def reset_filter(self) -> None:
        self._filtered = None

    def human_tips(self, joints: Array) -> Array:
        """(n_fingers, 3) operator fingertips in their wrist frame [m], unscaled."""
        return fingertips_in_wrist(joints, self.side)[self._rows]

    def targets(self, joints: Array) -> FingerTargets:
        tips = self.scale * self.human_tips(joints)
        if self.low_pass is not None:
            if self._filtered is None:
                self._filtered = tips
            else:
                self._filtered = self.low_pass * tips + (1.0 - self.low_pass) * self._filtered
            tips = self._filtered
        by_finger = dict(zip(self.fingers, tips, strict=True))
        pinch = {}
        costs = dict.fromkeys(self.fingers, 1.0)
        if "thumb" in by_finger:
            thumb = by_finger["thumb"]
            span = self.pinch_far - self.pinch_near
            for finger, tip in by_finger.items():
                if finger == "thumb":
                    continue
                v = tip - thumb
                d_human = float(np.linalg.norm(v)) / self.scale
                closeness = float(np.clip((self.pinch_far - d_human) / span, 0.0, 1.0))
                # A closing pair: where the tips meet matters less than that they meet (the
                # scaled meeting point is often outside the robot's reach), so the vector task
                # takes over, and its target shrinks to contact as the operator's tips touch.
                pinch[finger] = (v * (1.0 - closeness), self.pinch_cost * closeness)
                relax = 1.0 - 0.8 * closeness
                costs[finger] = min(costs[finger], relax)
                costs["thumb"] = min(costs["thumb"], relax)
        return FingerTargets(tips=by_finger, pinch=pinch, tip_costs=costs)


class PinchVectorTask(mink.Task):
    """The thumb-tip → finger-tip vector, expressed in the palm-site frame, tracks a target [m].

    e = R_wpᵀ (p_f − p_t) − v*; with ω the palm's world angular velocity,
    de = R_wpᵀ (J_f − J_t + [p_f − p_t]× J_ω,palm) dq, so arm motion that carries the whole hand
    leaves the error unchanged.
    """

    k = 3

    def __init__(
        self, model: mujoco.MjModel, thumb_site: str, finger_site: str, palm_site: str
    ) -> None:
        super().__init__(cost=np.zeros(self.k), gain=1.0, lm_damping=1e-3)
        self._thumb = int(model.site(thumb_site).id)
        self._finger = int(model.site(finger_site).id)
        self._palm = int(model.site(palm_site).id)
        nv = model.nv
        self._jt, self._jf = np.zeros((3, nv)), np.zeros((3, nv))
        self._jp, self._jr = np.zeros((3, nv)), np.zeros((3, nv))
        self.target = np.zeros(3)

    def set_target(self, vector: Array, cost: float) -> None:
        self.target = np.asarray(vector, dtype=np.float64)
        self.cost[:] = cost

    def compute_error(self, configuration: mink.Configuration) -> Array:
        d = configuration.data
        R = d.site_xmat[self._palm].reshape(3, 3)
        v = d.site_xpos[self._finger] - d.site_xpos[self._thumb]
        return np.asarray(R.T @ v - self.target)

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._jt, None, self._thumb)
        mujoco.mj_jacSite(m, d, self._jf, None, self._finger)
        mujoco.mj_jacSite(m, d, None, self._jr, self._palm)
        R = d.site_xmat[self._palm].reshape(3, 3)
        v = d.site_xpos[self._finger] - d.site_xpos[self._thumb]
        skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        return np.asarray(R.T @ (self._jf - self._jt + skew @ self._jr))


class CoreDistanceTask(mink.Task):
    """Distance between two fingertip cores (capsule axes) tracks `2·radius` while pinching.

    With the pad sites brought together by `PinchVectorTask`, this makes the pads face each other
    instead of the fingers crossing through one another. e = |c_f − c_t| − d*.
    """

    k = 1

    def __init__(self, model: mujoco.MjModel, thumb_core: str, finger_core: str, distance: float):
        super().__init__(cost=np.zeros(self.k), gain=1.0, lm_damping=1e-3)
        self._a = int(model.site(thumb_core).id)
        self._b = int(model.site(finger_core).id)
        self.distance = distance
        self._ja, self._jb = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def set_cost(self, cost: float) -> None:
        self.cost[:] = cost

    def _vector(self, configuration: mink.Configuration) -> Array:
        d = configuration.data
        return np.asarray(d.site_xpos[self._b] - d.site_xpos[self._a])

    def compute_error(self, configuration: mink.Configuration) -> Array:
        return np.array([np.linalg.norm(self._vector(configuration)) - self.distance])

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._ja, None, self._a)
        mujoco.mj_jacSite(m, d, self._jb, None, self._b)
        v = self._vector(configuration)
        u = v / max(float(np.linalg.norm(v)), 1e-9)
        return np.asarray(u @ (self._jb - self._ja))[None, :]


class FingertipTasks:
    """The mink tasks of one hand: fingertip RelativeFrameTasks and thumb–finger pinch vectors."""

    def __init__(self, model: mujoco.MjModel, hand: HandSpec, *, tip_cost: float = 1.0) -> None:
        self.hand = hand
        self.tip_cost = tip_cost
        sites = dict(hand.fingertip_sites)
        self.tip_tasks = {
            finger: mink.RelativeFrameTask(
                frame_name=site,
                frame_type="site",
                root_name=hand.palm_site,
                root_type="site",
                position_cost=tip_cost,
                orientation_cost=0.0,
                lm_damping=1e-3,
            )
            for finger, site in hand.fingertip_sites
        }
        self.pinch_tasks = (
            {
                finger: PinchVectorTask(model, sites["thumb"], site, hand.palm_site)
                for finger, site in hand.fingertip_sites
                if finger != "thumb"
            }
            if "thumb" in sites
            else {}
        )
        self.core_tasks: dict[str, CoreDistanceTask] = {}
        for finger in self.pinch_tasks:
            cores = [sites[f].replace("_site", "_core") for f in ("thumb", finger)]
            if all(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, c) >= 0 for c in cores):
                # Touching capsules (plus the self-collision limit's margin): 2·pad offset would
                # ask the cores into each other, a target the collision limit keeps unreachable,
                # which left the pads stuck ~15 mm apart instead of facing each other.
                d = sum(_tip_radius(model, c) for c in cores) + hand.self_collision_distance
                self.core_tasks[finger] = CoreDistanceTask(model, cores[0], cores[1], d)
        self._active = False

    @property
    def tasks(self) -> list[mink.Task]:
        return [*self.tip_tasks.values(), *self.pinch_tasks.values(), *self.core_tasks.values()]

    def set_targets(self, targets: FingerTargets) -> None:
        for finger, p in targets.tips.items():
            task = self.tip_tasks[finger]
            task.set_target(mink.SE3.from_translation(p))
            task.set_position_cost(self.tip_cost * targets.tip_costs.get(finger, 1.0))
        for finger, (v, cost) in targets.pinch.items():
            self.pinch_tasks[finger].set_target(v, cost)
            if finger in self.core_tasks:
                self.core_tasks[finger].set_cost(cost)
        self._active = True

    def hold(self, configuration: mink.Configuration) -> None:
        """Targets = the current fingertips (before the first operator targets arrive)."""
        for task in self.tip_tasks.values():
            task.set_target_from_configuration(configuration)
        for pinch in self.pinch_tasks.values():
            pinch.set_target(np.zeros(3), 0.0)
        for core in self.core_tasks.values():
            core.set_cost(0.0)

    def tip_positions(self, configuration: mink.Configuration) -> dict[str, Array]:
        """Robot fingertips in the palm-site frame [m]."""
        return {
            finger: configuration.get_transform(
                task.frame_name, "site", self.hand.palm_site, "site"
            ).translation()
            for finger, task in self.tip_tasks.items()
        }


def _tip_radius(model: mujoco.MjModel, site: str) -> float:
    """Radius [m] of the largest colliding geom on a site's body (the fingertip capsule)."""
    body = model.site_bodyid[model.site(site).id]
    return max(
        float(model.geom_size[g][0])
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    )


def _site_local(model: mujoco.MjModel, site: str, other: str) -> Array:
    """Offset [m] between two sites on the same body (in the body frame)."""
    return np.asarray(model.site(site).pos - model.site(other).pos)
