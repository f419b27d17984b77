"""The `Robot` contract every backend implements: MuJoCo sim, real drivers, worker processes.

This is everything the rest of xrteach may use of a robot (docs/real-robots.md). Nothing outside a
backend probes it for other attributes; what only a simulation can do sits behind `sim`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np

from robots.spec import RobotCommand, RobotSpec, RobotState


@dataclass(frozen=True)
class RobotHealth:
    """What a backend says about itself; read every control tick, so it must be cheap.

    `faults` counts every fault since start: the control loop pauses teleop whenever it changes,
    so a fault that cleared itself (a sim that reset itself home) still stops the operator.
    While `fault` is set the backend ignores commands; only `recover()` (after the operator
    confirmed) clears it, and motion never resumes by itself: the operator engages again.
    """

    connected: bool
    fault: bool = False
    fault_code: str | None = None  # the robot's own code ("reflex", "ufactory_error_22", …)
    fault_text: str | None = None  # what happened and what to do, for the status / HUD
    faults: int = 0
    last_error: str | None = None
    command_latency_ms: float | None = None  # command → measured motion, the backend's estimate

    @property
    def ok(self) -> bool:
        return self.connected and not self.fault


@dataclass(frozen=True)
class DriverRequest:
    """What `--backend NAME` hands a driver factory: the address and every setting.

    `host` is `--robot-host` ("LEFT,RIGHT" for two arms); `options` is the server's settings as a
    flat mapping, of which each driver reads its own prefixed keys (`franka_*`, `xarm_*`, …).
    """

    host: str
    options: Mapping[str, Any] = field(default_factory=dict)


class RobotUnavailable(RuntimeError):
    """The robot cannot be reached or set up at start; the message names the fix (one line)."""


class RecoverFailed(RuntimeError):
    """`recover()` could not clear the fault; the message says why and what to do."""


@runtime_checkable
class SimAccess(Protocol):
    """What only a simulation behind a robot can do (sim cameras, the twin's model, sim reset)."""

    model: mujoco.MjModel

    def qpos_snapshot(self) -> np.ndarray:
        """A copy of the whole `qpos` of `model` (renderers run their own kinematics on it)."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """Teleport the robot home and the task's objects to the start `seed` draws (None: the
        next seed) at once (a simulation only: on hardware, `home`)."""


class RobotInfo(Protocol):
    """What observers may know of a robot: spec, backend and sim access; no way to move it."""

    @property
    def spec(self) -> RobotSpec: ...

    @property
    def backend(self) -> str: ...

    @property
    def sim(self) -> SimAccess | None: ...


class Robot(Protocol):
    """A robot the control loop can drive. Every method is thread-safe; none blocks for long.

    `start()` connects (raising `RobotUnavailable` with a one-line fix when it cannot) and starts
    the backend's own threads; `state()` is the newest measurement; `command()` hands over joint
    targets (latest value wins, never queued); `halt()` stops any motion on the robot now (the
    e-stop; the robot stays usable); `recover()` clears a fault after the operator confirmed.
    Homing is not a backend method: the control loop plans a speed-limited joint motion to
    `spec` home and streams it through `command()` like any other target (server/homing.py).
    """

    spec: RobotSpec
    backend: str  # "sim" or the driver's name ("franka", "xarm", "libero")
    sim: SimAccess | None  # only where a simulation is behind the robot

    def start(self) -> None: ...

    def stop(self) -> None:
        """Stop motion, stop and join the backend's threads, disconnect."""

    def state(self) -> RobotState:
        """The newest measured state (joints, FK end effectors, grippers, robot time)."""
        ...

    def command(self, command: RobotCommand) -> None:
        """New targets (latest value wins); ignored while the backend is in a fault."""

    def halt(self) -> None:
        """Stop the motion on the robot now and hold where it is (e-stop)."""

    def health(self) -> RobotHealth: ...

    def recover(self) -> None:
        """Clear a fault (reflex, lost connection, error code); raises `RecoverFailed`."""
