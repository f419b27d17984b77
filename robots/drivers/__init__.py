"""Real-robot drivers (`--backend NAME`, docs/real-robots.md); each imports its SDK only when selected.

The drivers are imported on first use (`from robots.drivers import FrankaDriver`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robots.drivers.franka import FrankaDriver, FrankaOptions
    from robots.drivers.xarm import XArmDriver, XArmSettings

__all__ = ["FrankaDriver", "FrankaOptions", "XArmDriver", "XArmSettings"]

_FROM = {
    "FrankaDriver": "robots.drivers.franka",
    "FrankaOptions": "robots.drivers.franka",
    "XArmDriver": "robots.drivers.xarm",
    "XArmSettings": "robots.drivers.xarm",
}


def __getattr__(name: str) -> Any:
    if name in _FROM:
        return getattr(importlib.import_module(_FROM[name]), name)
    raise AttributeError(f"module 'robots.drivers' has no attribute {name!r}")
