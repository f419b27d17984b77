"""What every camera shares: the `CameraSource` interface (server.recording.cameras) and stats.

A camera publishes `CameraFrame`s (RGB, capture time) into a `LatestSlot`; readers (the recorder,
the WebRTC tracks) take the newest frame and never wait in a queue.
"""

from __future__ import annotations

import threading
import time
from typing import Any

STALE_AFTER_NS = 1_000_000_000  # no frame for this long while wanted: "no signal"


class CameraStats:
    """Frame rate over the last second, frame count, and a failure reason (thread-safe enough)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.frames = 0
        self.last_ns = 0
        self.error: str | None = None
        self._window_start = time.monotonic_ns()
        self._window_frames = 0
        self.fps = 0.0

    def frame(self, t_ns: int) -> None:
        with self._lock:
            self.frames += 1
            self.last_ns = t_ns
            self.error = None
            self._window_frames += 1
            elapsed = t_ns - self._window_start
            if elapsed >= 1_000_000_000:
                self.fps = self._window_frames * 1e9 / elapsed
                self._window_start = t_ns
                self._window_frames = 0

    def failed(self, reason: str) -> None:
        with self._lock:
            self.error = reason

    def summary(self, *, wanted: bool = True) -> dict[str, Any]:
        now = time.monotonic_ns()
        with self._lock:
            stale = now - self.last_ns > STALE_AFTER_NS
            if self.error is not None:
                state = "no_signal"
            elif not wanted:
                state = "idle"
            elif stale:
                state = "no_signal" if self.frames else "starting"
            else:
                state = "ok"
            return {
                "state": state,
                "fps": 0.0 if stale else round(self.fps, 1),
                "frames": self.frames,
                "error": self.error,
            }
