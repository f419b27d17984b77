"""Real-robot drivers (`--backend NAME`, docs/real-robots.md); each imports its SDK only when selected.

The drivers are imported on first use (`from robots.drivers import FrankaDriver`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robots.lazy import lazy_exports

if TYPE_CHECKING:
    from robots.drivers.franka import FrankaDriver, FrankaOptions
    from robots.drivers.targets import JointTarget, check_joint_target
    from robots.drivers.xarm import XArmDriver, XArmSettings

__all__ = [
    "FrankaDriver",
    "FrankaOptions",
    "JointTarget",
    "XArmDriver",
    "XArmSettings",
    "check_joint_target",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "robots.drivers.franka": (
            "FrankaDriver",
            "FrankaOptions",
        ),
        "robots.drivers.targets": ("JointTarget", "check_joint_target"),
        "robots.drivers.xarm": (
            "XArmDriver",
            "XArmSettings",
        ),
    },
)
