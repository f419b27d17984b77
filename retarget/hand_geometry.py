"""The two hands' measurements: the operator's (from WebXR joints) and the robot's (on its model).

The operator's hand length (the wrist → middle tip bone chain, which does not change as the
fingers curl) and finger lengths are measured over the first second of tracking
(`HandSizeEstimator`), so no calibration poses are needed; the robot's (`HandGeometry`) once on
its model with the fingers straight.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
# Each finger's WebXR joints from its base (thumb CMC, finger MCP) to its tip.
FINGER_CHAIN = {
    "thumb": (1, 2, 3, 4),
    "index": (6, 7, 8, 9),
    "middle": (11, 12, 13, 14),
    "ring": (16, 17, 18, 19),
    "pinky": (21, 22, 23, 24),
}
# Wrist → fingertip bone chains (WebXR joints) whose summed length is the hand size.
CHAIN = {
    "index": (0, 5, 6, 7, 8, 9),
    "middle": (0, 10, 11, 12, 13, 14),
    "ring": (0, 15, 16, 17, 18, 19),
}
DEFAULT_HAND_LENGTH = 0.19  # [m] wrist → middle tip of an average adult hand, until measured
# Base → tip lengths [m] of an average adult's fingers, until measured.
DEFAULT_FINGER_LENGTH = {
    "thumb": 0.10,
    "index": 0.085,
    "middle": 0.095,
    "ring": 0.085,
    "pinky": 0.068,
}


def fingertips_in_wrist(joints: Array, side: str = "right") -> Array:
    """(25, 3) joint positions [m] in the wrist frame; a left hand is mirrored into a right one."""
    R = quat_to_mat(joints[Joint.WRIST, 3:7])
    local = (joints[:, :3] - joints[Joint.WRIST, :3]) @ R
    if side == "left":
        local = local * np.array([-1.0, 1.0, 1.0])
    return local


def _chain_length(joints: Array, rows: tuple[int, ...]) -> float:
    p = joints[list(rows), :3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def hand_length(joints: Array, finger: str = "middle") -> float:
    """Wrist → fingertip bone-chain length [m] (independent of how curled the finger is)."""
    return _chain_length(joints, CHAIN[finger])


def finger_length(joints: Array, finger: str) -> float:
    """A finger's base → tip bone-chain length [m] (thumb: from the CMC joint)."""
    return _chain_length(joints, FINGER_CHAIN[finger])


class HandSizeEstimator:
    """Operator hand and finger lengths: medians over the first `window_s` of tracking, then frozen."""

    def __init__(self, *, finger: str = "middle", window_s: float = 1.0) -> None:
        self.finger = finger
        self.window_s = window_s
        self._t0: float | None = None
        self._samples: list[float] = []
        self._finger_samples: dict[str, list[float]] = {f: [] for f in FINGER_CHAIN}
        self.length: float = DEFAULT_HAND_LENGTH
        self.finger_lengths: dict[str, float] = dict(DEFAULT_FINGER_LENGTH)
        self.ready = False

    def reset(self) -> None:
        """Measure again (a new operator)."""
        self._t0 = None
        self._samples.clear()
        for samples in self._finger_samples.values():
            samples.clear()
        self.length = DEFAULT_HAND_LENGTH
        self.finger_lengths = dict(DEFAULT_FINGER_LENGTH)
        self.ready = False

    def set_from(self, joints: Array) -> None:
        """Take the sizes of one known hand (a model hand) and stop measuring."""
        self.length = hand_length(joints, self.finger)
        self.finger_lengths = {f: finger_length(joints, f) for f in FINGER_CHAIN}
        self.ready = True

    def observe(self, joints: Array, t_s: float) -> None:
        if self.ready:
            return
        if self._t0 is None:
            self._t0 = t_s
        length = hand_length(joints, self.finger)
        if 0.08 < length < 0.35:  # reject a garbled frame
            self._samples.append(length)
            self.length = float(np.median(self._samples))
            for f, samples in self._finger_samples.items():
                samples.append(finger_length(joints, f))
                self.finger_lengths[f] = float(np.median(samples))
        if t_s - self._t0 >= self.window_s and len(self._samples) >= 5:
            self.ready = True


def _open_data(model: mujoco.MjModel, hand: HandSpec) -> mujoco.MjData:
    """The hand with its joints at 0 (clipped to range): fingers straight."""
    data = mujoco.MjData(model)
    for j in hand.joint_names:
        jid = model.joint(j).id
        lo, hi = model.jnt_range[jid]
        data.qpos[model.jnt_qposadr[jid]] = np.clip(0.0, lo, hi) if lo < hi else 0.0
    mujoco.mj_kinematics(model, data)
    return data


def robot_hand_length(model: mujoco.MjModel, hand: HandSpec) -> float:
    """Palm site → `size_finger` tip with the fingers straight (joints at 0, clipped to range)."""
    data = _open_data(model, hand)
    site = dict(hand.fingertip_sites)[hand.size_finger]
    return float(np.linalg.norm(data.site(site).xpos - data.site(hand.palm_site).xpos))


def finger_bodies(model: mujoco.MjModel, hand: HandSpec, finger: str) -> list[int]:
    """Body ids of one finger from its tip body up to its root (the palm's child)."""
    body = int(model.site_bodyid[model.site(dict(hand.fingertip_sites)[finger]).id])
    palm = int(model.site_bodyid[model.site(hand.palm_site).id])
    chain = []
    while body not in (palm, 0):
        chain.append(body)
        body = int(model.body_parentid[body])
    return chain


@dataclass(frozen=True)
class HandGeometry:
    """The robot hand measured on its model with straight fingers, in the palm-site frame [m]."""

    length: float  # palm site → `size_finger` tip: the hand scale's numerator
    bases: dict[str, Array]  # finger → its first joint's anchor (thumb CMC, finger MCP)
    finger_lengths: dict[str, float]  # finger → base → tip site, straight
    # finger → rotation taking the operator's straight-finger direction (−Z) onto the robot's
    # (base → tip, straight): the robot's splay and pad offset; identity for the thumb.
    alignment: dict[str, Array]
    # finger → its three flexion segments (first flexion joint → second → third → pad) [m],
    # scaled to sum to its straight length (HandSpec.segment_scaling); fingers with three
    # `flexion_joints` only.
    segments: dict[str, Array] = field(default_factory=dict)

    @classmethod
    def measure(cls, model: mujoco.MjModel, hand: HandSpec) -> HandGeometry:
        data = _open_data(model, hand)
        palm = model.site(hand.palm_site).id
        p0, R = data.site_xpos[palm], data.site_xmat[palm].reshape(3, 3)
        bases, lengths, align = {}, {}, {}
        for finger, site in hand.fingertip_sites:
            root = finger_bodies(model, hand, finger)[-1]
            jnt = int(model.body_jntadr[root])
            anchor = data.xanchor[jnt] if jnt >= 0 else data.xpos[root]
            bases[finger] = np.asarray(R.T @ (anchor - p0))
            tip = R.T @ (data.site(site).xpos - p0)
            lengths[finger] = float(np.linalg.norm(tip - bases[finger]))
            align[finger] = (
                np.eye(3)
                if finger == "thumb"
                else _rotation_between(np.array([0.0, 0.0, -1.0]), tip - bases[finger])
            )
        segments = {}
        sites = dict(hand.fingertip_sites)
        for finger, js in hand.flexion_joints:
            if len(js) != 3 or finger not in sites:
                continue
            pts = [data.xanchor[model.joint(j).id] for j in js] + [data.site(sites[finger]).xpos]
            seg = np.linalg.norm(np.diff(np.array(pts), axis=0), axis=1)
            # The pad sits off the finger's axis: the segments sum to more than the straight
            # base → pad length, which a straight operator finger must still ask for exactly.
            segments[finger] = seg * lengths[finger] / float(seg.sum())
        return cls(robot_hand_length(model, hand), bases, lengths, align, segments)


def _rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation taking direction a onto direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -0.999999:
        return -np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.asarray(np.eye(3) + K + K @ K / (1.0 + c))
