"""xrteach's server: FastAPI app, socket, runtime, cameras, recording, twin and dashboard.

The public names below are imported on first use (`from server import Settings`), so importing
one submodule does not load them all. docs/ describes each part (README.md lists the pages).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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

_FROM = {
    "Camera": "server.cameras.base",
    "CameraFrame": "server.cameras.base",
    "LatestSlot": "server.slots",
    "Runtime": "server.runtime",
    "Settings": "server.config",
    "Status": "server.messages",
    "Telemetry": "server.telemetry",
    "Worker": "server.worker",
    "create_app": "server.app",
}


def __getattr__(name: str) -> Any:
    if name in _FROM:
        return getattr(importlib.import_module(_FROM[name]), name)
    raise AttributeError(f"module 'server' has no attribute {name!r}")
