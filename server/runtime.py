"""The service layer: one object that owns the robot, session, control loop and telemetry.

REST routes, the WebSocket and the dashboard all call this object, so behaviour is the same
whichever door a request comes through.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from robots.base import Robot, SimAccess
from robots.spec import RobotSpec
from server.cameras import Camera, build_cameras
from server.cameras.webrtc import VideoService
from server.config import Settings
from server.control import ReceivedFrame, SnapshotSource
from server.core import make_core
from server.core.launch import CoreLaunch
from server.core.local import SWITCH_INTERVAL_S, LocalCore
from server.messages import Role, Status, StatusMessage, dump_json
from server.protocol import PROTOCOL_VERSION
from server.recording import Recorder, VideoOptions
from server.session import SessionControls, SessionError
from server.slots import LatestSlot

log = logging.getLogger(__name__)

# An idle operator's lease goes this long after the stale window: the core's watchdog, judging
# the same silence every tick, pauses first and says why ("input stale"), not "disconnected".
LEASE_AFTER_NS = 50_000_000

# The status is built at most once per period and shared: every socket's 10 Hz status, every
# GET /api/status and the dashboard read the same snapshot, so a hundred watchers cost one
# build. A request that changes something (`status_changed`) makes the next read build anew.
STATUS_PERIOD_S = 0.1

# A sim reset in the core process shows in the snapshot at the core's next control tick.
RESET_SEEN_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class RobotView:
    """What the server's observers may know of the robot behind a core: no way to move it."""

    spec: RobotSpec
    backend: str
    sim: SimAccess | None


class Runtime:
    def __init__(
        self, settings: Settings, robot: Robot | None = None, core: CoreLaunch | None = None
    ) -> None:
        self.settings = settings
        # The robot, the session and the control loop: in a process of their own unless
        # `--core thread` or a robot object is handed in (tests, benchmarks). `core`: that
        # process, spawned before the server's imports (`xrteach serve`); waited for here.
        self.core = make_core(settings, robot, core)
        self.robot = RobotView(self.core.spec, self.core.backend, self.core.sim)
        self.spec = self.core.spec
        self.session: SessionControls = self.core.session
        self.telemetry = self.core.telemetry
        # Beaten by the event loop (app lifespan): how far this server has read its sockets, so a
        # loop that stalled is not taken for an operator gone silent (server/hearing.py).
        self.hearing = self.core.hearing
        # Observers' view of the newest frame (the recorder's raw hand stream, the dashboard).
        self.frames: LatestSlot[ReceivedFrame] = (
            self.core.frames if isinstance(self.core, LocalCore) else LatestSlot()  # type: ignore[assignment]
        )
        self.control: SnapshotSource = (
            self.core.control if isinstance(self.core, LocalCore) else self.core
        )
        # Cameras the recorder records (and, later, video streams to the headset); register
        # them before start(): the dataset's features are fixed when it opens.
        # Synthetic, sim and OpenCV cameras (server/cameras), streamed by `self.video` (docs/video.md).
        self.cameras: dict[str, Camera] = build_cameras(settings, self.robot)
        self.video = VideoService(self.cameras, settings)
        self.recorder = Recorder(
            root=settings.dataset_dir(),
            robot=self.robot,
            control=self.control,
            session=self.session,
            frames=self.frames,
            cameras=self.cameras,
            fps=settings.fps,
            video=VideoOptions(codec=settings.video_codec),
        )
        self.started_ns = time.monotonic_ns()
        self._operator_lock = threading.Lock()
        self._operator: int | None = None
        self._operator_seen_ns = 0  # the lease holder's newest valid frame
        self._running = False
        self.dashboard: Any = None  # server.dashboard.Dashboard while it runs (app lifespan)
        self.event_loop_scheduling = "normal"  # set by the app's lifespan (`make_realtime`)
        self._status_lock = threading.Lock()
        self._status: tuple[int, Status, dict[str, Any]] | None = None  # built at, model, fields
        # Bumped by `status_changed` without a lock (the lease changes under its own lock, which
        # a status build takes too): a snapshot built at another generation is not reused.
        self._status_gen = 0
        self._status_built_gen = -1
        self._status_json: dict[Role, str] = {}  # the socket's message per role, of _status
        self.status_builds = 0

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        if self._running:
            return
        sys.setswitchinterval(
            SWITCH_INTERVAL_S
        )  # this process's threads too (docs/architecture.md)
        self.core.start()
        for camera in self.cameras.values():
            camera.start()
        self.recorder.open()
        self._running = True
        log.info(
            "robot %s (%s) and control loop started (core: %s)",
            self.spec.setup,
            self.robot.backend,
            self.core.mode,
        )

    def connect(self) -> None:
        """Start the robot backend (a driver connects): raises `RobotUnavailable` with the fix."""
        self.core.connect()

    def stop(self) -> None:
        if not self._running:
            self.core.stop()  # a core process started at construction exits with the server
            return
        try:  # first: nothing moves while the rest stops
            held = f"teleop {self.session.pause('server shutting down').value}, the robot held"
        except SessionError as exc:  # the core is gone or hung: nothing here to hold
            held = exc.message
        log.info("stopping: %s", held)
        self.recorder.close()  # an episode being recorded is kept
        # The cameras (a render in progress ends first) and the core (LIBERO's worker exits)
        # stop side by side: neither waits for the other, and a user for both at once.
        cameras = [
            threading.Thread(target=camera.stop, name=f"stop-{name}")
            for name, camera in self.cameras.items()
        ]
        for thread in cameras:
            thread.start()
        self.core.stop()
        for thread in cameras:
            thread.join()
        self._running = False
        log.info("control loop and robot stopped")

    # -- the operator ---------------------------------------------------------------------------
    # The lease: taken by the first valid hand frame of an authenticated socket when nobody holds
    # it; kept while that socket streams; released when it disconnects or sends no valid frame
    # for the stale window (--stale-after-ms) and LEASE_AFTER_NS, counted while the server could
    # hear (server/hearing.py). `take_over` moves it explicitly.
    def claim_operator(self, conn_id: int, now_ns: int | None = None) -> bool:
        """Take the lease when it is free, or renew it; True when `conn_id` holds it (now)."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._operator_lock:
            self._expire_locked(now)
            if self._operator is None:
                self._operator = conn_id
                self.session.operator_changed(True)
                self.status_changed()
            if self._operator != conn_id:
                return False
            self._operator_seen_ns = now
            return True

    def release_operator(self, conn_id: int) -> None:
        with self._operator_lock:
            if self._operator == conn_id:
                self._operator = None
                self.session.operator_changed(False)
                self.status_changed()

    def expire_idle_operator(self, now_ns: int | None = None) -> None:
        """Release the lease of a holder that sent no valid frame for the stale window."""
        with self._operator_lock:
            self._expire_locked(time.monotonic_ns() if now_ns is None else now_ns)

    def _expire_locked(self, now_ns: int) -> None:
        heard = self.hearing.heard_ns()  # idle while listening, as the watchdog judges it
        idle_ns = (now_ns if heard is None else min(now_ns, heard)) - self._operator_seen_ns
        if self._operator is not None and idle_ns > self.session.stale_after_ns + LEASE_AFTER_NS:
            log.info("operator lease of connection %d released: idle", self._operator)
            self._operator = None
            self.session.operator_changed(False)
            self.status_changed()

    # -- the robot: home, recover, sim reset (REST, HUD and dashboard alike) ----------------------
    def home(self) -> None:
        """Pause teleop and move to the home configuration at `--home-speed` (a planned motion)."""
        self.core.home()

    def recover(self) -> str:
        """Clear a robot fault after the operator confirmed; teleop stays paused until engage."""
        return self.core.recover()

    def reset_sim(self, seed: int | None = None) -> None:
        """Pause, put the robot home and the objects where `seed` places them (None: the next
        seed); the old command is forgotten (REST and dashboard). Returns once the control
        snapshot shows the new episode, so a status read next sees the new start."""
        before = self._task_episode()
        self.core.reset_sim(seed)
        deadline = time.monotonic() + RESET_SEEN_TIMEOUT_S
        while self._task_episode() == before and time.monotonic() < deadline:
            time.sleep(0.005)

    def _task_episode(self) -> int | None:
        task = self.control.snapshot().state.task
        return None if task is None else task.episode

    def take_over(self, conn_id: int) -> None:
        """Hand the lease to `conn_id`; an engaged session pauses so nothing jumps."""
        with self._operator_lock:
            if self._operator != conn_id:
                self.session.pause("control taken over by another client")
                self._operator = conn_id
                self.session.operator_changed(True)
                self.status_changed()
            self._operator_seen_ns = time.monotonic_ns()

    def has_operator(self) -> bool:
        return self._operator is not None

    def is_operator(self, conn_id: int) -> bool:
        return self._operator == conn_id

    # -- frames ---------------------------------------------------------------------------------
    def submit_frame(self, received: ReceivedFrame) -> None:
        """A validated operator frame (called on the event loop; only cheap work here)."""
        self.telemetry.frame_accepted(received.t_recv_ns)
        self.core.submit_frame(received)
        if not isinstance(self.core, LocalCore):
            self.frames.put(received)

    # -- status ---------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """`GET /api/status` and the dashboard: the `Status` model as JSON-ready values."""
        return self.status_model().model_dump(mode="json", exclude_unset=True)

    def status_message_json(self, role: Role) -> str:
        """The socket's status message (the same fields and the socket's role), as sent: one
        text per role and period, shared by every socket."""
        with self._status_lock:
            _, fields = self._current_locked()
            text = self._status_json.get(role)
            if text is None:
                message = StatusMessage.model_validate({**fields, "type": "status", "role": role})
                text = self._status_json[role] = dump_json(message)
            return text

    def status_model(self) -> Status:
        """One typed status (server/messages.py) for REST, the socket and the dashboard alike,
        at most STATUS_PERIOD_S old (newer after `status_changed`)."""
        with self._status_lock:
            return self._current_locked()[0]

    def status_changed(self) -> None:
        """Something a client asked for (or the lease) changed: the next status is built anew."""
        self._status_gen += 1

    def _current_locked(self) -> tuple[Status, dict[str, Any]]:
        now = time.monotonic_ns()
        cached = self._status
        gen = self._status_gen
        fresh = cached is not None and now - cached[0] < STATUS_PERIOD_S * 1e9
        if cached is not None and fresh and self._status_built_gen == gen:
            return cached[1], cached[2]
        fields = self._status_fields()
        self.status_builds += 1
        fields["server"]["status_builds"] = self.status_builds
        model = Status.model_validate(fields)
        self._status, self._status_json = (now, model, fields), {}
        self._status_built_gen = gen
        return model, fields

    def _status_fields(self) -> dict[str, Any]:
        snap = self.control.snapshot()
        state = snap.state
        health = snap.health
        robot: dict[str, Any] = {
            "setup": self.spec.setup,
            "backend": self.robot.backend,
            "simulated": self.robot.sim is not None,
            "health": {
                "ok": health.ok,
                "connected": health.connected,
                "fault": health.fault,
                "fault_code": health.fault_code,
                "fault_text": health.fault_text,
                "faults": health.faults,
                "last_error": health.last_error,
                "command_latency_ms": health.command_latency_ms,
            },
            "homing": snap.homing,
            "joint_names": list(self.spec.joint_names),
            "q": [round(float(v), 6) for v in state.q],
            "end_effectors": {
                name: {
                    "position": [round(float(v), 6) for v in ee.position],
                    "wxyz": [round(float(v), 6) for v in ee.wxyz],
                }
                for name, ee in state.end_effectors.items()
            },
            "grippers": {k: round(v, 4) for k, v in state.grippers.items()},
            **(
                {
                    "fingertips": {
                        hand: {f: [round(float(v), 6) for v in p] for f, p in tips.items()}
                        for hand, tips in state.fingertips.items()
                    }
                }
                if state.fingertips
                else {}
            ),
            "sim_time": round(state.sim_time, 4),
            "robot_time_s": round(state.robot_time_s, 6),
            "workspace": {"min": self.spec.workspace_min, "max": self.spec.workspace_max},
        }
        if state.task is not None:  # LIBERO: the task and its success check (HUD, dashboard)
            task = state.task
            robot["task"] = {
                "name": task.name,
                "language": task.language,
                "episode": task.episode,
                "seed": task.seed,
                "step": task.step,
                "success": task.success,
                "success_step": task.success_step,
                "objects": {
                    name: [round(float(v), 5) for v in pose.position]
                    for name, pose in task.objects.items()
                },
                "object_wxyz": {
                    name: [round(float(v), 5) for v in pose.wxyz]
                    for name, pose in task.objects.items()
                },
                "touching": {name: list(bodies) for name, bodies in task.touching.items()},
            }
        targets = snap.targets
        if targets:
            robot["targets"] = {
                name: {"position": [round(float(v), 6) for v in p]}
                for name, (p, _R) in targets.items()
            }
        return {
            "protocol": PROTOCOL_VERSION,
            "robot": robot,
            "teleop": {
                **self.session.snapshot(),
                "precision_scale": self.settings.precision_scale,  # the HUD's Precision toggle
                "inputs": snap.input_summary,  # hand or controller per side (HUD)
            },
            "input": self.telemetry.input_summary(),
            "latency_ms": self.telemetry.latency_summary(),
            "recording": self.recorder.summary(),
            "control": {
                "rate_hz": self.spec.control_rate_hz,
                "ik_failures": self.telemetry.ik_failures,
                "wrist_jumps": self.telemetry.wrist_jumps,
                "deadline_misses": self.telemetry.deadline_misses,
                "last_error": snap.last_error,
                "core": self.core.info(),
            },
            "server": {
                "uptime_s": round((time.monotonic_ns() - self.started_ns) / 1e9, 2),
                "scheme": self.settings.scheme(),
                "event_loop": self.event_loop_scheduling,
            },
            "dashboard": self.dashboard.info() if self.dashboard is not None else None,
            "video": self.video.summary(),
        }
