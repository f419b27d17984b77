"""Retargeting (docs/robots.md, "Mappings"): operator hands and controllers → robot targets.

The public names below are imported on first use (`from retarget import ArmIK`), so importing one
module (the hand model, the filters) does not load mink.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robots.lazy import lazy_exports

if TYPE_CHECKING:
    from retarget.arm import ClutchedArmMapper
    from retarget.controller import ControllerInput, GripClutch, SynergyHands
    from retarget.dexterous import DexterousRetargeter
    from retarget.filters import OneEuroFilter
    from retarget.gripper import PinchGripper
    from retarget.hand import Joint
    from retarget.ik import ArmIK, IKFailed
    from retarget.safety import JumpGuard
    from retarget.stretch import StretchMapper

__all__ = [
    "ArmIK",
    "ClutchedArmMapper",
    "ControllerInput",
    "DexterousRetargeter",
    "GripClutch",
    "IKFailed",
    "Joint",
    "JumpGuard",
    "OneEuroFilter",
    "PinchGripper",
    "StretchMapper",
    "SynergyHands",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "retarget.arm": ("ClutchedArmMapper",),
        "retarget.controller": (
            "ControllerInput",
            "GripClutch",
            "SynergyHands",
        ),
        "retarget.dexterous": ("DexterousRetargeter",),
        "retarget.filters": ("OneEuroFilter",),
        "retarget.gripper": ("PinchGripper",),
        "retarget.hand": ("Joint",),
        "retarget.ik": (
            "ArmIK",
            "IKFailed",
        ),
        "retarget.safety": ("JumpGuard",),
        "retarget.stretch": ("StretchMapper",),
    },
)
