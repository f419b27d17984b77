"""Motion controllers (Quest Touch): grip pose, the hold-to-move grip clutch, trigger → closure.

A controller section of the hand frame (server/protocol.py) is the grip pose (`px py pz qw qx qy
qz`, WebXR local-floor) followed by the xr-standard gamepad values this module names. The grip pose
drives an arm through the same clutched relative mapping as a wrist (retarget/arm.py): the mapping
uses rotation *since the clutch closed*, so the grip frame's own axis convention does not matter.

- `GripClutch`: the grip (squeeze) button held = this arm follows; released = it holds. Hysteresis
  keeps a half-pressed grip from chattering.
- `trigger_closure`: the analog trigger is the gripper closure (0 open … 1 closed), continuous.
- `GraspSynergy`: on a dexterous hand the trigger curls a model hand from open to a power grasp,
  and that hand is retargeted like a tracked one (retarget/dexterous.py), so there is one mapping.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from retarget.dexterous import DexterousRetargeter, FingerTargets, HandGeometry
from retarget.synthetic_hand import synthetic_hand
from retarget.transforms import quat_to_mat
from robots.spec import HandSpec

Array = npt.NDArray[np.float64]

# Value order after the 7 pose floats (docs/protocol.md, controller section).
TRIGGER, SQUEEZE, STICK_X, STICK_Y, BUTTON_A_X, BUTTON_B_Y, STICK_PRESS, RESERVED = range(7, 15)
VALUE_NAMES = ("trigger", "squeeze", "stick_x", "stick_y", "a_x", "b_y", "stick_press")

# The grip counts as held above PRESS and as released only below RELEASE.
GRIP_PRESS = 0.6
GRIP_RELEASE = 0.35
# Trigger travel that maps to nothing at either end (a resting finger, a fully pulled trigger) [0..1].
TRIGGER_DEADBAND = 0.02
# A thumbstick deflection smaller than this is treated as centred (Touch sticks rest at ±0.05).
STICK_DEADZONE = 0.15


@dataclass(frozen=True, slots=True)
class ControllerInput:
    """One controller's sample: grip pose in WebXR local-floor and its gamepad values."""

    position: Array  # (3,) [m]
    rotation: Array  # (3, 3)
    trigger: float  # 0 … 1
    squeeze: float  # 0 … 1, the grip button
    stick: tuple[float, float]  # thumbstick x (right +), y (down +, as the Gamepad API gives it)
    a_x: float  # A on the right controller, X on the left: 0 or 1
    b_y: float
    stick_press: float

    @classmethod
    def from_section(cls, values: Array) -> ControllerInput:
        """From a decoded controller section (15 floats, pose wxyz first)."""
        return cls(
            position=np.array(values[:3], dtype=np.float64),
            rotation=quat_to_mat(values[3:7]),
            trigger=float(values[TRIGGER]),
            squeeze=float(values[SQUEEZE]),
            stick=(float(values[STICK_X]), float(values[STICK_Y])),
            a_x=float(values[BUTTON_A_X]),
            b_y=float(values[BUTTON_B_Y]),
            stick_press=float(values[STICK_PRESS]),
        )


class GripClutch:
    """Hold-to-move: `update(squeeze)` is True while the grip button is held (with hysteresis)."""

    def __init__(self, press: float = GRIP_PRESS, release: float = GRIP_RELEASE) -> None:
        if not 0.0 < release < press < 1.0:
            raise ValueError("need 0 < release < press < 1")
        self.press = press
        self.release = release
        self.held = False

    def reset(self) -> None:
        self.held = False

    def update(self, squeeze: float) -> bool:
        self.held = squeeze > self.release if self.held else squeeze >= self.press
        return self.held


def trigger_closure(trigger: float, deadband: float = TRIGGER_DEADBAND) -> float:
    """Gripper closure 0 (open) … 1 (closed), proportional to the trigger between the deadbands."""
    span = 1.0 - 2.0 * deadband
    return float(min(1.0, max(0.0, (trigger - deadband) / span)))


def stick_value(v: float, deadzone: float = STICK_DEADZONE) -> float:
    """A thumbstick axis with the dead zone removed and rescaled to −1 … 1."""
    if abs(v) < deadzone:
        return 0.0
    return float(np.sign(v) * min(1.0, (abs(v) - deadzone) / (1.0 - deadzone)))


class GraspSynergy:
    """Trigger → a model hand from open (0) to a power grasp (1), for dexterous retargeting.

    The hand is `synthetic_hand` with all four fingers curled by the trigger and the thumb brought
    in opposition towards the middle finger: one degree of freedom, as a power grasp needs. Hands
    are cached per 1 % of trigger travel (the retargeter only reads their shape).
    """

    def __init__(self, side: str = "right", thumb: float = 0.7) -> None:
        self.side = side
        self.thumb = thumb
        self._cache: dict[int, Array] = {}

    def hand(self, trigger: float) -> Array:
        """(25, 7) joint poses `px py pz qw qx qy qz` at the origin, identity wrist orientation."""
        key = round(min(1.0, max(0.0, trigger)) * 100)
        joints = self._cache.get(key)
        if joints is None:
            t = key / 100
            joints = synthetic_hand(
                np.zeros(3), side=self.side, curl=t, pinch=self.thumb * t, pinch_with="middle"
            )
            self._cache[key] = joints
        return joints


class SynergyHands:
    """Dexterous hands driven by a controller: trigger → power-grasp model hand → fingertips.

    The model hand is retargeted with its own (known) size, so an open trigger is the robot hand's
    open pose whatever the operator's hand measured.
    """

    def __init__(self, hands: tuple[HandSpec, ...], geometries: dict[str, HandGeometry]) -> None:
        self.synergies = {h.name: GraspSynergy(h.hand) for h in hands}
        self.retargeters = {}
        for h in hands:
            r = DexterousRetargeter(h, geometries[h.name])
            r.size.set_from(self.synergies[h.name].hand(0.0))
            self.retargeters[h.name] = r

    def targets(self, hand: str, trigger: float) -> FingerTargets:
        return self.retargeters[hand].targets(self.synergies[hand].hand(trigger))
