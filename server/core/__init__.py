"""The control core: robot, session and control loop, in a thread or in their own process.

`make_core(settings)` gives a `LocalCore` (server/core/local.py, `--core thread`, or a robot
object handed in) or a `ProcessCore` (server/core/process.py, `--core process`, the default).
Both offer what the server needs: `session` (engage, pause, e-stop, scale, lease changes),
`snapshot()`, `telemetry`, `submit_frame()`, `home()`, `recover()`, `reset_sim()`, `sim`.
`xrteach serve` spawns the core process before its own heavy imports (server/core/launch.py).
docs/architecture.md has the picture.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from robots.base import Robot
    from server.config import Settings
    from server.core.launch import CoreLaunch
    from server.core.local import LocalCore
    from server.core.process import ProcessCore

__all__ = ["make_core"]


def make_core(
    settings: Settings, robot: Robot | None = None, launch: CoreLaunch | None = None
) -> LocalCore | ProcessCore:
    """The core `--core` asks for; a robot object handed in always runs in this process.
    `launch`: the core process, already started (`server.core.launch.spawn_core`)."""
    if robot is not None or settings.core == "thread":
        from server.core.local import LocalCore

        return LocalCore(settings, robot)
    from server.core.process import ProcessCore

    return ProcessCore(settings, launch)
