"""Robot setups (docs/robots.md): the `Robot` protocol, specs, the registry, sim and drivers.

The public names below are imported on first use (`from robots import get_setup`), so importing
one submodule (the LIBERO worker's siblings, a driver) does not load MuJoCo scenes.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robots.base import (
        DriverRequest,
        RecoverFailed,
        Robot,
        RobotHealth,
        RobotUnavailable,
        SimAccess,
    )
    from robots.registry import Setup, UnknownBackend, UnknownSetup, get_setup, setup_names
    from robots.spec import ArmSpec, HandSpec, RobotCommand, RobotSpec, RobotState

__all__ = [
    "ArmSpec",
    "DriverRequest",
    "HandSpec",
    "RecoverFailed",
    "Robot",
    "RobotCommand",
    "RobotHealth",
    "RobotSpec",
    "RobotState",
    "RobotUnavailable",
    "Setup",
    "SimAccess",
    "UnknownBackend",
    "UnknownSetup",
    "get_setup",
    "setup_names",
]

_FROM = {
    **dict.fromkeys(
        ("DriverRequest", "RecoverFailed", "Robot", "RobotHealth", "RobotUnavailable", "SimAccess"),
        "robots.base",
    ),
    **dict.fromkeys(
        ("Setup", "UnknownBackend", "UnknownSetup", "get_setup", "setup_names"), "robots.registry"
    ),
    **dict.fromkeys(
        ("ArmSpec", "HandSpec", "RobotCommand", "RobotSpec", "RobotState"), "robots.spec"
    ),
}


def __getattr__(name: str) -> Any:
    if name in _FROM:
        return getattr(importlib.import_module(_FROM[name]), name)
    raise AttributeError(f"module 'robots' has no attribute {name!r}")
