"""The teleoperation session: `idle → engaged ⇄ paused`, and `estopped`, left only by a clear.

One object serves the socket, REST and the dashboard alike; every method is thread-safe.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection
from enum import Enum
from typing import Protocol


class TeleopState(str, Enum):
    IDLE = "idle"
    ENGAGED = "engaged"
    PAUSED = "paused"
    ESTOPPED = "estopped"


class SessionError(Exception):
    """A request the session refuses; `status` is the HTTP status that fits."""

    def __init__(self, code: str, message: str, status: int = 409) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.status = status


class SessionControls(Protocol):
    """The session as the server's doors use it: `Session` here, or the core process's copy
    (server/core/process.py `RemoteSession`)."""

    stale_after_ns: int

    @property
    def state(self) -> TeleopState: ...

    @property
    def scale(self) -> float: ...

    @property
    def reason(self) -> str: ...

    def snapshot(self) -> dict[str, object]: ...

    def engage(self, now_ns: int | None = None) -> TeleopState: ...

    def pause(self, reason: str = "paused by request") -> TeleopState: ...

    def estop(self, reason: str = "e-stop") -> TeleopState: ...

    def clear_estop(self) -> TeleopState: ...

    def set_scale(self, scale: float) -> float: ...

    def operator_changed(self, connected: bool) -> None: ...


MIN_SCALE = 0.05
MAX_SCALE = 2.0
# However long the server itself could not read (its event loop stalled or frozen: `hearing`),
# input older than this (or than the stale window, when that is longer: `--stale-after-ms 3000`
# for a slow desktop emulator) pauses: the robot has held still that long, and a server that deaf
# is not one to follow the operator with (docs/safety.md, "stale input").
DEAF_LIMIT_NS = 500_000_000
# Past a longer window, by this much: a server that hears says "no tracked hand" first (its
# heard time trails the clock by a heartbeat or two).
DEAF_MARGIN_NS = 100_000_000


class Session:
    def __init__(self, *, scale: float = 1.0, stale_after_ms: float = 150.0) -> None:
        self._lock = threading.Lock()
        self._state = TeleopState.IDLE
        self._scale = scale
        self.stale_after_ns = int(stale_after_ms * 1e6)
        self._version = 0  # bumped at every change of what `snapshot()` shows
        self._anchor_epoch = 0  # bumped at every (re-)engage and scale change: re-anchor
        self.reason = "waiting for the operator to engage"
        self.operator_connected = False
        self._last_input_ns = 0  # newest valid (tracked-hand) frame, read from the socket at
        # The longest gap the operator's own frames showed (their timestamps) in a batch the
        # server read late: a silence that fell while the server could not listen.
        self._sender_gap_ns = 0
        # How far the server has listened (server/hearing.py); None: this process's clock.
        self.heard_ns: Callable[[], int | None] = lambda: None
        # Asked at every engage: a reason the robot cannot move now (a fault), or None.
        self.engage_blocker: Callable[[], SessionError | None] = lambda: None
        # Called (outside the lock) at every e-stop: stop the motion on the robot itself.
        self.on_estop: list[Callable[[], None]] = []
        # Told each e-stop's latency [ms]: request → every `on_estop` returned (telemetry).
        self.on_estopped: Callable[[float], None] | None = None
        # Held while a command goes to the robot and while the e-stop halts it: a command the
        # control loop computed before an e-stop can never reach the robot after the halt.
        self._motion = threading.Lock()

    # -- read ----------------------------------------------------------------------------------------
    @property
    def state(self) -> TeleopState:
        return self._state

    @property
    def scale(self) -> float:
        return self._scale

    @property
    def anchor_epoch(self) -> int:
        return self._anchor_epoch

    def snapshot(self) -> dict[str, object]:
        return self.versioned()[1]

    def versioned(self) -> tuple[int, dict[str, object]]:
        """(a counter bumped at every change, the snapshot): the newer of two copies wins."""
        with self._lock:
            return self._version, {
                "state": self._state.value,
                "scale": self._scale,
                "operator_connected": self.operator_connected,
                "reason": self.reason,
            }

    # -- transitions -----------------------------------------------------------------------------
    def _set(self, state: TeleopState, reason: str) -> None:
        self._state = state
        self.reason = reason
        self._version += 1

    def engage(self, now_ns: int | None = None) -> TeleopState:
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._lock:
            if self._state is TeleopState.ESTOPPED:
                raise SessionError(
                    "estopped", "the e-stop is active: clear it first (POST /api/estop/clear)"
                )
            if self._state is TeleopState.ENGAGED:
                return self._state
            blocked = self.engage_blocker()
            if blocked is not None:
                raise blocked
            if not self.operator_connected or self.silence_ns(now) > self.stale_after_ns:
                raise SessionError(
                    "no_input",
                    "no tracked hand or controller from the operator in the last "
                    f"{self.stale_after_ns / 1e6:.0f} ms: open the page, enter XR and show your "
                    "hands (or hold the controllers)",
                )
            self._anchor_epoch += 1
            self._sender_gap_ns = 0
            self._set(TeleopState.ENGAGED, "engaged")
            return self._state

    def pause(self, reason: str = "paused by request") -> TeleopState:
        with self._lock:
            if self._state is TeleopState.ENGAGED:
                self._set(TeleopState.PAUSED, reason)
            return self._state

    def estop(self, reason: str = "e-stop", t_request_ns: int | None = None) -> TeleopState:
        """E-stop now; `t_request_ns` (monotonic) is when it was asked, for the latency."""
        t0 = time.monotonic_ns() if t_request_ns is None else t_request_ns
        with self._lock:
            self._set(TeleopState.ESTOPPED, reason)
        with self._motion:  # waits for a command in flight, then halts after it
            for stop_motion in self.on_estop:
                stop_motion()
        if self.on_estopped is not None:
            self.on_estopped((time.monotonic_ns() - t0) / 1e6)
        return TeleopState.ESTOPPED

    def send_if(self, states: Collection[TeleopState], send: Callable[[], None]) -> bool:
        """Call `send` (one robot command) only if the session is in one of `states` now.

        The state is re-read under the motion lock the e-stop also takes, so the check and the
        send are one step as far as an e-stop is concerned. Returns whether it was sent.
        """
        with self._motion:
            if self._state not in states:
                return False
            send()
            return True

    def clear_estop(self) -> TeleopState:
        with self._lock:
            if self._state is TeleopState.ESTOPPED:
                self._set(TeleopState.IDLE, "e-stop cleared")
            return self._state

    def set_scale(self, scale: float) -> float:
        if not (MIN_SCALE <= scale <= MAX_SCALE):
            raise SessionError(
                "bad_value", f"scale must be between {MIN_SCALE} and {MAX_SCALE}; got {scale}", 422
            )
        with self._lock:
            if scale != self._scale:
                self._scale = scale
                self._version += 1
                self._anchor_epoch += 1  # re-anchor so the target does not jump
            return self._scale

    # -- inputs from the socket and the control loop --------------------------------------------------
    def operator_changed(self, connected: bool) -> None:
        with self._lock:
            self.operator_connected = connected
            self._version += 1
            if not connected and self._state is TeleopState.ENGAGED:
                self._set(TeleopState.PAUSED, "operator disconnected")

    def input_seen(self, t_ns: int, sender_gap_ns: int = 0) -> None:
        """A frame with the driving hand tracked was read from the socket at `t_ns`; the
        operator's own timestamps showed a gap of `sender_gap_ns` before it (socket thread)."""
        self._last_input_ns = max(self._last_input_ns, t_ns)
        if sender_gap_ns > self.stale_after_ns and self._state is TeleopState.ENGAGED:
            self._sender_gap_ns = max(self._sender_gap_ns, sender_gap_ns)

    def silence_ns(self, now_ns: int) -> int:
        """How long the server has listened without a tracked frame: up to `now_ns`, or up to
        where it could hear (`heard_ns`) when its event loop was behind."""
        heard = self.heard_ns()
        until = now_ns if heard is None else min(now_ns, heard)
        return max(0, until - self._last_input_ns)

    def watchdog(self, now_ns: int, hand_tracked: bool) -> None:
        """Pause when the engaged operator's hand is lost or input went stale (control loop)."""
        if self._state is not TeleopState.ENGAGED:
            return
        with self._lock:
            if self._state is not TeleopState.ENGAGED:
                return
            silence = self.silence_ns(now_ns)
            if silence > self.stale_after_ns:
                self._set(
                    TeleopState.PAUSED,
                    f"input stale: no tracked hand or controller for {silence / 1e6:.0f} ms "
                    f"(the limit is {self.stale_after_ns / 1e6:.0f} ms)",
                )
            elif self._sender_gap_ns:
                self._set(
                    TeleopState.PAUSED,
                    "input stale: the operator's frames stopped for "
                    f"{self._sender_gap_ns / 1e6:.0f} ms by their own timestamps (read late, "
                    "in one batch, by a busy server)",
                )
            elif now_ns - self._last_input_ns > max(
                DEAF_LIMIT_NS, self.stale_after_ns + DEAF_MARGIN_NS
            ):
                self._set(
                    TeleopState.PAUSED,
                    "input stale: the server could not read the operator's socket for "
                    f"{(now_ns - self._last_input_ns) / 1e6:.0f} ms (frozen or overloaded: "
                    "see the server log)",
                )
            elif not hand_tracked:
                self._set(
                    TeleopState.PAUSED, "tracking lost: no hand or controller on a driving side"
                )
