"""Retargeting (docs/robots.md, "Mappings"): operator hands and controllers → robot targets.

The public names below are imported on first use (`from retarget import ArmIK`), so importing one
module (the hand model, the filters) does not load mink.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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

_FROM = {
    "ArmIK": "retarget.ik",
    "ClutchedArmMapper": "retarget.arm",
    "ControllerInput": "retarget.controller",
    "DexterousRetargeter": "retarget.dexterous",
    "GripClutch": "retarget.controller",
    "IKFailed": "retarget.ik",
    "Joint": "retarget.hand",
    "JumpGuard": "retarget.safety",
    "OneEuroFilter": "retarget.filters",
    "PinchGripper": "retarget.gripper",
    "StretchMapper": "retarget.stretch",
    "SynergyHands": "retarget.controller",
}


def __getattr__(name: str) -> Any:
    if name in _FROM:
        return getattr(importlib.import_module(_FROM[name]), name)
    raise AttributeError(f"module 'retarget' has no attribute {name!r}")
