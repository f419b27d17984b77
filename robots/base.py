"""The `Robot` protocol that every backend (MuJoCo sim, real drivers) implements."""

from __future__ import annotations

from typing import Protocol

from robots.spec import RobotCommand, RobotSpec, RobotState


class Robot(Protocol):
    """A robot the control loop can drive. Methods are thread-safe; `command` never blocks."""

    spec: RobotSpec
    backend: str  # "sim" or the driver's name

    def start(self) -> None:
        """Start the backend's own thread(s)."""

    def stop(self) -> None:
        """Stop and join them; the robot holds its last command."""

    def state(self) -> RobotState:
        """The newest measured state."""
        ...

    def command(self, command: RobotCommand) -> None:
        """Hand new targets to the backend (latest value wins)."""

    def reset(self) -> None:
        """Back to the home configuration (the sim also resets its objects)."""
