"""xrteach's server: FastAPI app, socket, runtime, cameras, recording, twin and dashboard.

The public names below are imported on first use (`from server import Settings`), so importing
one submodule does not load them all. docs/ describes each part (README.md lists the pages).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robots.lazy import lazy_exports

if TYPE_CHECKING:
    from server.app import create_app
    from server.cameras.base import Camera, CameraFrame
    from server.config import Settings
    from server.messages import Status
    from server.runtime import Runtime
    from server.slots import LatestSlot
    from server.telemetry import Telemetry
    from server.worker import Worker

__all__ = [
    "Camera",
    "CameraFrame",
    "LatestSlot",
    "Runtime",
    "Settings",
    "Status",
    "Telemetry",
    "Worker",
    "create_app",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "server.app": ("create_app",),
        "server.cameras.base": (
            "Camera",
            "CameraFrame",
        ),
        "server.config": ("Settings",),
        "server.messages": ("Status",),
        "server.runtime": ("Runtime",),
        "server.slots": ("LatestSlot",),
        "server.telemetry": ("Telemetry",),
        "server.worker": ("Worker",),
    },
)
