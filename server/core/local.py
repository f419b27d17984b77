"""The control core: the robot, the session and the control loop, with home/recover/reset.

`LocalCore` runs them in the calling process (`--core thread`, and inside the core process of
`--core process`, server/core/process.py). Everything that can move the robot goes through here.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time

from robots.base import DriverRequest, RecoverFailed, Robot, SimAccess
from robots.registry import UnknownBackend, get_setup
from robots.spec import RobotSpec
from server.config import Settings
from server.control import ControlLoop, ControlSnapshot, FrameSource, ReceivedFrame
from server.hearing import Hearing
from server.inputs import has_driving_input
from server.session import Session, SessionError, TeleopState
from server.slots import LatestSlot
from server.telemetry import Telemetry

log = logging.getLogger(__name__)

# The control thread must get the GIL soon after a frame wakes it; CPython's default 5 ms switch
# interval alone would put up to 5 ms on the pipeline latency.
SWITCH_INTERVAL_S = 0.0005


def make_robot(settings: Settings) -> Robot:
    """The robot `--robot` and `--backend` name (not started; drivers connect in `start()`)."""
    setup = get_setup(settings.robot)
    backend = setup.backend_for(settings.backend)  # libero: "sim" is its worker
    if backend is None:
        raise UnknownBackend(settings.robot, settings.backend, setup.backends)
    if backend == "sim" and setup.make_sim is not None:
        return setup.sim_for(
            settings.task, settings.seed
        )  # raises UnknownTask (lists the setup's tasks)
    factory = setup.drivers[backend]
    return factory(DriverRequest(host=settings.robot_host, options=settings.model_dump()))


class LocalCore:
    """Robot + session + control loop in this process."""

    mode = "thread"
    # SCHED_FIFO priority of the control thread (0: none). The core process sets it from
    # --rt-priority; in the server's own process (--core thread) it stays normal.
    rt_priority = 0

    def __init__(
        self,
        settings: Settings,
        robot: Robot | None = None,
        *,
        frames: FrameSource | None = None,
        telemetry: Telemetry | None = None,
    ) -> None:
        self.settings = settings
        self.robot: Robot = robot if robot is not None else make_robot(settings)
        self.spec: RobotSpec = self.robot.spec
        self.backend = self.robot.backend
        self.session = Session(scale=settings.scale, stale_after_ms=settings.stale_after_ms)
        self.session.engage_blocker = self.robot_blocks_engage
        self.session.on_estop.append(self.robot.halt)
        self.telemetry = telemetry if telemetry is not None else Telemetry()
        self.session.on_estopped = self.telemetry.estopped
        # The server's event loop beats it when one runs (server/hearing.py); else no effect.
        self.hearing = Hearing()
        self.session.heard_ns = self.hearing.heard_ns
        self.frames: FrameSource = frames if frames is not None else LatestSlot[ReceivedFrame]()
        self.control = ControlLoop(self.robot, self.session, self.frames, self.telemetry, settings)
        self.driving_hands = tuple(sorted({arm.hand for arm in self.spec.arms}))
        self._connected = False
        self._running = False

    @property
    def sim(self) -> SimAccess | None:
        return self.robot.sim

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Start the robot backend (a driver connects): raises `RobotUnavailable` with the fix."""
        if not self._connected:
            self.robot.start()
            self._connected = True

    def start(self) -> None:
        if self._running:
            return
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.connect()
        self.control.start(self.rt_priority)
        self._running = True
        log.info("control loop running (%s)", self.control.scheduling)

    def stop(self) -> None:
        self.session.pause("server shutting down")
        if self._running:
            self.control.stop()
            self._running = False
        if self._connected:
            self.robot.stop()
            self._connected = False

    def info(self) -> dict[str, object]:
        return {"mode": self.mode, "alive": True, "scheduling": self.control.scheduling}

    # -- what observers read ----------------------------------------------------------------------
    def snapshot(self) -> ControlSnapshot:
        return self.control.snapshot()

    def submit_frame(self, received: ReceivedFrame) -> None:
        """A validated operator frame (called on the event loop; only cheap work here)."""
        received = dataclasses.replace(received, t_posted_ns=time.monotonic_ns())
        if has_driving_input(received.frame, self.driving_hands):  # a hand or a controller
            self.session.input_seen(received.t_recv_ns, received.sender_gap_ns)
        self.frames.put(received)  # type: ignore[attr-defined]  # a LatestSlot in this mode

    # -- the robot: home, recover, sim reset (REST, HUD and dashboard alike) ----------------------
    def robot_blocks_engage(self) -> SessionError | None:
        health = self.robot.health()
        if health.ok:
            return None
        what = health.fault_text or health.last_error or "the robot is not connected"
        return SessionError(
            "robot_fault",
            f"robot fault: {what}; confirm it is safe, then POST /api/robot/recover (HUD / "
            "dashboard: Recover) and engage again",
        )

    def home(self) -> None:
        """Pause teleop and move to the home configuration at `--home-speed` (a planned motion)."""
        if self.session.state is TeleopState.ESTOPPED:
            raise SessionError("estopped", "the e-stop is active: clear it first, then home")
        blocked = self.robot_blocks_engage()
        if blocked is not None:
            raise blocked
        self.session.pause("moving home")
        self.control.request_home()
        log.info("home motion requested (%.2f rad/s)", self.settings.home_speed)

    def recover(self) -> str:
        """Clear a robot fault after the operator confirmed; teleop stays paused until engage."""
        self.session.pause("robot recovered: engage to move")
        try:
            self.robot.recover()
        except RecoverFailed as exc:
            raise SessionError("recover_failed", str(exc), 409) from exc
        health = self.robot.health()
        if not health.ok:
            raise SessionError(
                "recover_failed",
                f"the robot is still in a fault after recover: {health.fault_text or health.last_error}",
                409,
            )
        log.info("robot fault cleared by the operator")
        return "recovered: engage to move"

    def reset_sim(self, seed: int | None = None) -> None:
        """Pause, put the robot home and the objects where `seed` places them (None: the next
        seed); the old command is forgotten (REST and dashboard)."""
        sim = self.robot.sim
        if sim is None:
            raise SessionError(
                "not_a_simulation",
                f"--backend {self.robot.backend} drives a real robot: a reset cannot teleport it; "
                "use Home (POST /api/robot/home) for a planned motion to the home configuration",
            )
        self.session.pause("simulation reset")
        sim.reset(seed)
        self.control.forget_command()  # the robot holds home now, not the old command
