"""`--core process`: the control core in its own process, so nothing that watches it delays it.

The server keeps the sockets, REST, video, dashboard and recording; the core process
(server/core/child.py) owns the robot, the session and the control loop, with its own GIL.
Between them (docs/architecture.md):
- frames in: one latest-value slot in shared memory plus a wake-up pipe (`FramePoster`);
- snapshots out: one latest-value slot the core fills once per tick (`ProcessCore.snapshot()`);
- telemetry: the core's latency rings, in shared memory (`Telemetry(buffer=...)`);
- commands: two pipes with replies, one for the immediate ones (engage, pause, e-stop, scale,
  lease) and one for those that may take seconds (start, home, recover, sim reset), so an e-stop
  never waits behind a recover.
If the core process dies, the server stays up and reports it: the robot's health is a fault
(`core_exited`), teleop shows paused, engage is refused; a real robot stops itself when its
driver's connection drops (docs/real-robots.md).
The core ignores SIGINT and SIGTERM (a terminal's Ctrl-C and `timeout` signal the whole process
group): the server stops it, in order, after holding the robot and closing the recording.
"""

from __future__ import annotations

import atexit
import dataclasses
import itertools
import json
import logging
import threading
import time
from multiprocessing.connection import Connection, wait
from typing import Any

import mujoco
import numpy as np

from robots.base import RecoverFailed, RobotHealth, RobotUnavailable
from robots.menagerie import ModelUnavailable
from robots.registry import UnknownBackend, get_setup
from robots.spec import RobotSpec
from server.config import Settings
from server.control import ControlSnapshot, ReceivedFrame
from server.core import wire
from server.core.launch import SNAPSHOT_BYTES, CoreLaunch, spawn_core
from server.core.shm import FRAME_SLOT_BYTES, FramePoster, SeqSlot
from server.hearing import Hearing
from server.inputs import has_driving_input
from server.session import SessionError, TeleopState
from server.telemetry import Telemetry
from server.worker import start_thread

log = logging.getLogger(__name__)

FAST_TIMEOUT_S = 3.0  # an engage/pause/e-stop reply; longer means the core is hung
SLOW_TIMEOUT_S = 120.0  # start (a driver connects, LIBERO's worker boots), recover, home


# -- errors across the pipe -------------------------------------------------------------------
# The errors the server's callers handle by type (cli.py prints ModelUnavailable and
# RobotUnavailable as one line with the fix): they keep their type across the pipe.
_ERRORS: dict[str, type[Exception]] = {
    "ModelUnavailable": ModelUnavailable,
    "RobotUnavailable": RobotUnavailable,
    "RecoverFailed": RecoverFailed,
    "ValueError": ValueError,
}


def error_reply(exc: BaseException) -> dict[str, Any]:
    if isinstance(exc, SessionError):
        return {
            "kind": "SessionError",
            "code": exc.code,
            "message": exc.message,
            "status": exc.status,
        }
    if isinstance(exc, UnknownBackend):  # a KeyError, but to the user a bad --backend value
        return {"kind": "ValueError", "message": str(exc)}
    kind = next((k for k, cls in _ERRORS.items() if isinstance(exc, cls)), "RuntimeError")
    return {"kind": kind, "message": str(exc)}


def raise_reply(error: dict[str, Any]) -> None:
    if error.get("kind") == "SessionError":
        raise SessionError(str(error["code"]), str(error["message"]), int(error["status"]))
    raise _ERRORS.get(str(error.get("kind")), RuntimeError)(str(error.get("message")))


class _Channel:
    """Request → reply over one pipe; one request at a time; late replies are dropped."""

    def __init__(self, conn: Connection, timeout_s: float) -> None:
        self.conn = conn
        self.timeout_s = timeout_s
        self._lock = threading.Lock()
        self._ids = itertools.count(1)

    def call(self, op: str, timeout_s: float | None = None, **args: Any) -> dict[str, Any]:
        timeout = self.timeout_s if timeout_s is None else timeout_s
        with self._lock:
            rid = next(self._ids)
            try:
                self.conn.send_bytes(json.dumps({"id": rid, "op": op, "args": args}).encode())
                deadline = time.monotonic() + timeout
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self.conn.poll(left):
                        raise SessionError(
                            "core_unresponsive",
                            f"the control core did not answer {op!r} within {timeout:.0f} s; "
                            "see the server log, restart the server if it persists",
                            503,
                        )
                    reply = json.loads(self.conn.recv_bytes())
                    if reply.get("id") == rid:
                        break
            except (EOFError, OSError) as exc:
                raise SessionError(
                    "core_exited", "the control core has exited: restart the server", 503
                ) from exc
        if not reply.get("ok"):
            raise_reply(reply.get("error") or {})
        return reply


class RemoteSession:
    """The server's view of the core's session: reads the newest copy, sends every change."""

    def __init__(self, core: ProcessCore, stale_after_ms: float) -> None:
        self._core = core
        self.stale_after_ns = int(stale_after_ms * 1e6)
        self._reply: tuple[int, dict[str, object]] = (-1, {})
        self._lock = threading.Lock()

    def _note(self, reply: dict[str, Any]) -> None:
        version, snap = reply.get("session") or (-1, {})
        with self._lock:
            if version > self._reply[0]:
                self._reply = (int(version), dict(snap))

    def _call(self, op: str, **args: Any) -> Any:
        reply = self._core.fast.call(op, **args)
        self._note(reply)
        return reply.get("value")

    def snapshot(self) -> dict[str, object]:
        if self._core.exit_code is not None:
            return {
                "state": TeleopState.PAUSED.value,
                "scale": self._reply[1].get("scale", 1.0),
                "operator_connected": False,
                "reason": self._core.exit_reason(),
            }
        version, snap = self._core.session_copy()
        with self._lock:
            if self._reply[0] > version:
                return dict(self._reply[1])
        return dict(snap)

    @property
    def state(self) -> TeleopState:
        return TeleopState(str(self.snapshot().get("state", "idle")))

    @property
    def scale(self) -> float:
        return float(self.snapshot().get("scale", 1.0))  # type: ignore[arg-type]

    @property
    def reason(self) -> str:
        return str(self.snapshot().get("reason", ""))

    def engage(self, now_ns: int | None = None) -> TeleopState:
        return TeleopState(self._call("engage"))

    def pause(self, reason: str = "paused by request") -> TeleopState:
        return TeleopState(self._call("pause", reason=reason))

    def estop(self, reason: str = "e-stop") -> TeleopState:
        return TeleopState(self._call("estop", reason=reason, t_ns=time.monotonic_ns()))

    def clear_estop(self) -> TeleopState:
        return TeleopState(self._call("clear_estop"))

    def set_scale(self, scale: float) -> float:
        return float(self._call("set_scale", scale=scale))

    def operator_changed(self, connected: bool) -> None:
        self._call("operator_changed", connected=connected)


class RemoteSim:
    """The `SimAccess` of a sim behind the core: its model here, the core's newest qpos."""

    def __init__(self, model: mujoco.MjModel, core: ProcessCore) -> None:
        self.model = model
        self._core = core

    def qpos_snapshot(self) -> np.ndarray:
        qpos = self._core.qpos()
        return qpos if qpos is not None else self.model.qpos0.copy()

    def reset(self, seed: int | None = None) -> None:
        self._core.reset_sim(seed)


class ProcessCore:
    """The server's handle on the core process (started at construction, driven by `start`)."""

    mode = "process"

    def __init__(self, settings: Settings, launch: CoreLaunch | None = None) -> None:
        """Takes over `launch` (a core `spawn_core` started early, `xrteach serve`) or starts
        one now, then waits until it is ready."""
        self.settings = settings
        self.spec: RobotSpec = get_setup(settings.robot).spec
        self.driving_hands = tuple(sorted({arm.hand for arm in self.spec.arms}))
        self.exit_code: int | None = None
        self.scheduling: str | None = None  # the control thread's, once started
        self._stopping = False
        self._ready = False  # the core said it is up
        if launch is None:
            launch = spawn_core(settings)
        elif launch.settings_json != settings.model_dump_json():
            launch.process.kill()
            raise ValueError("the control core was started with other settings than these")
        layout = launch.layout
        block = launch.block
        self._block = block
        model_path = launch.model_path
        self.process = launch.process
        self.fast = _Channel(launch.fast, FAST_TIMEOUT_S)
        self.slow = _Channel(launch.slow, SLOW_TIMEOUT_S)
        self._wake = launch.wake
        atexit.register(self._stop_at_exit)  # runs before multiprocessing's (which would wait)
        try:
            ready = self._wait_ready(launch.slow)
        finally:
            block.unlink()  # mapped by both now (or the core is gone): no name left behind
        self._ready = True
        self.backend = str(ready["backend"])
        self.sim: RemoteSim | None = None
        if ready.get("sim_model"):
            try:
                self.sim = RemoteSim(mujoco.MjModel.from_binary_path(str(model_path)), self)
            finally:
                model_path.unlink(missing_ok=True)
        self.telemetry = Telemetry(buffer=block.buf[layout.telemetry : layout.size])
        # The event loop's heartbeat: how far the server has read its sockets (the watchdog's)
        self.hearing = Hearing(block.buf[layout.hearing : layout.hearing + Hearing.BYTES])
        self.session = RemoteSession(self, settings.stale_after_ms)
        self._frames = FramePoster(
            SeqSlot(block.buf, layout.frames, FRAME_SLOT_BYTES), self._wake.fileno()
        )
        self._snapshots = SeqSlot(block.buf, layout.snapshot, SNAPSHOT_BYTES)
        self._snap_lock = threading.Lock()
        self._snap_version = -1
        self._snap: ControlSnapshot | None = None
        self._snap_session: tuple[int, dict[str, object]] = (-1, {})
        self._qpos: np.ndarray | None = None
        self._monitor = start_thread(self._watch, "core-monitor")
        log.info(
            "control core process %d up in %.1f s (%s, %s)",
            self.process.pid,
            time.monotonic() - launch.started_s,
            self.spec.setup,
            self.backend,
        )

    def _wait_ready(self, conn: Connection) -> dict[str, Any]:
        deadline = time.monotonic() + SLOW_TIMEOUT_S
        while time.monotonic() < deadline:
            if conn.poll(0.1):
                try:
                    ready: dict[str, Any] = json.loads(conn.recv_bytes())
                except EOFError:
                    break
                if not ready.get("ok"):
                    self.process.join(5.0)
                    raise_reply(ready.get("error") or {})
                return ready
            if not self.process.is_alive():
                break
        self.process.kill()
        raise RuntimeError(
            f"the control core process did not start (exit code {self.process.exitcode}); "
            "see the lines above in the server log"
        )

    def _watch(self) -> None:
        wait([self.process.sentinel])
        self.exit_code = self.process.exitcode if self.process.exitcode is not None else -1
        if not self._stopping:
            log.error("%s: the server stays up; restart it to drive the robot", self.exit_reason())

    def exit_reason(self) -> str:
        return (
            f"the control core process exited (code {self.exit_code}); the robot is not "
            "driven: see the server log, then restart the server"
        )

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        self.slow.call("connect")

    def start(self) -> None:
        self.scheduling = str(self.slow.call("start").get("value"))

    def stop(self) -> None:
        atexit.unregister(self._stop_at_exit)
        self._stopping = True
        if self.process.is_alive():
            try:
                self.slow.call("stop", timeout_s=15.0)
            except SessionError as exc:
                log.warning("control core stop: %s", exc.message)
            self.process.join(5.0)
        if self.process.is_alive():
            log.warning("the control core did not exit; killing it")
            self.process.kill()
            self.process.join(2.0)
        self._wake.close()

    def _stop_at_exit(self) -> None:
        """The server exits without `stop` (a start-up error, an uncaught exception): closing
        the pipes tells the core, which halts the robot and exits (it ignores SIGTERM, so
        multiprocessing's `terminate` at exit would leave it running and the server waiting).
        A core still starting has moved nothing: it is killed."""
        self._stopping = True
        if self.process.is_alive() and self._ready:
            for conn in (self.fast.conn, self.slow.conn, self._wake):
                conn.close()
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(2.0)

    def info(self) -> dict[str, object]:
        return {
            "mode": self.mode,
            "pid": self.process.pid,
            "alive": self.exit_code is None,
            "scheduling": self.scheduling,
        }

    # -- what observers read ----------------------------------------------------------------------
    def _read(self) -> None:
        with self._snap_lock:
            data, version = self._snapshots.read(self._snap_version)
            if data is None:
                return
            payload = wire.loads(data)
            self._snap = payload["snap"]
            version_s, session = payload["session"]
            self._snap_session = (int(version_s), session)
            self._qpos = payload.get("qpos")
            self._snap_version = version

    def snapshot(self) -> ControlSnapshot:
        self._read()
        deadline = time.monotonic() + 2.0
        while self._snap is None and time.monotonic() < deadline:  # before the first tick
            time.sleep(0.005)
            self._read()
        if self._snap is None:
            raise RuntimeError("the control core has not published a snapshot yet")
        snap = self._snap
        if self.exit_code is not None:
            h = snap.health
            snap = dataclasses.replace(
                snap,
                health=RobotHealth(
                    connected=False,
                    fault=True,
                    fault_code="core_exited",
                    fault_text=self.exit_reason(),
                    faults=h.faults + 1,
                    last_error=self.exit_reason(),
                ),
            )
        return snap

    def session_copy(self) -> tuple[int, dict[str, object]]:
        self._read()
        return self._snap_session

    def qpos(self) -> np.ndarray | None:
        self._read()
        return None if self._qpos is None else np.array(self._qpos, dtype=np.float64)

    def submit_frame(self, received: ReceivedFrame) -> None:
        if self.exit_code is None:
            self._frames.post(received, has_driving_input(received.frame, self.driving_hands))

    # -- the robot ---------------------------------------------------------------------------------
    def _slow(self, op: str, **args: Any) -> Any:
        reply = self.slow.call(op, **args)
        self.session._note(reply)
        return reply.get("value")

    def home(self) -> None:
        self._slow("home")

    def recover(self) -> str:
        return str(self._slow("recover"))

    def reset_sim(self, seed: int | None = None) -> None:
        self._slow("reset_sim", seed=seed)
