"""Robot setups (docs/robots.md): the `Robot` protocol, specs, the registry, sim and drivers.

The public names below are imported on first use (`from robots import get_setup`), so importing
one submodule (the LIBERO worker's siblings, a driver) does not load MuJoCo scenes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robots.lazy import lazy_exports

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

__getattr__ = lazy_exports(
    __name__,
    {
        "robots.base": (
            "DriverRequest",
            "RecoverFailed",
            "Robot",
            "RobotHealth",
            "RobotUnavailable",
            "SimAccess",
        ),
        "robots.registry": (
            "Setup",
            "UnknownBackend",
            "UnknownSetup",
            "get_setup",
            "setup_names",
        ),
        "robots.spec": (
            "ArmSpec",
            "HandSpec",
            "RobotCommand",
            "RobotSpec",
            "RobotState",
        ),
    },
)
