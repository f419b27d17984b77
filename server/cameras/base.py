"""The one camera interface (`Camera`), the frame it publishes (`CameraFrame`) and its stats.

Every camera (synthetic, sim, OpenCV; LIBERO's are sim cameras of its scene) publishes
`CameraFrame`s (RGB, capture time) into a `LatestSlot`; readers (the recorder, the WebRTC tracks,
the dashboard) take the newest frame and never wait in a queue. See docs/video.md.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from server.slots import LatestSlot
from server.worker import Worker

__all__ = ["STALE_AFTER_NS", "Camera", "CameraFrame", "CameraStats", "Stereo", "ThreadCamera"]

STALE_AFTER_NS = 1_000_000_000  # no frame for this long while wanted: "no signal"


@dataclass(frozen=True)
class CameraFrame:
    rgb: npt.NDArray[np.uint8]  # (height, width, 3), not written to after it is published
    t_capture_ns: int  # time.monotonic_ns() when captured


@dataclass(frozen=True)
class Stereo:
    """A stereo camera: each frame is the left eye's image | the right eye's, side by side, both
    of one instant (one capture time), each `width // 2` wide (docs/video.md, "Stereo")."""

    baseline_m: float  # distance between the two eyes' optical centres [m]
    hfov_deg: float  # horizontal field of view of one eye [deg]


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


class Camera(Protocol):
    """What the recorder, the video tracks and the runtime use of any camera."""

    name: str
    width: int  # [px]
    height: int  # [px]
    kind: str  # "synthetic", "sim" or "opencv": shown in the status
    stereo: Stereo | None  # None: a mono camera; else its frames are left | right
    slot: LatestSlot[CameraFrame]  # the newest frame; video tracks wait on it
    stats: CameraStats

    def latest(self) -> CameraFrame | None:
        """The newest frame, or None before the first one (marks the camera as read)."""
        ...

    def wanted(self, now: float) -> bool:
        """Whether somebody read it lately (`now` from time.monotonic()); idle cameras may rest."""
        ...

    def start(self) -> None:
        """Start producing frames (its thread); a second call does nothing."""
        ...

    def stop(self) -> None:
        """Stop producing frames and join its thread."""
        ...


class ThreadCamera:
    """A `Camera` with its own thread `camera-<name>` running `_run(stop)`; always wanted."""

    kind = "thread"
    stereo: Stereo | None = None

    def __init__(
        self, name: str, *, width: int, height: int, fps: float, join_timeout_s: float = 3.0
    ) -> None:
        self.name = name
        self.width = width
        self.height = height
        self.fps = fps  # [Hz]
        self.slot: LatestSlot[CameraFrame] = LatestSlot()
        self.stats = CameraStats()
        self._worker = Worker(f"camera-{name}", self._run, join_timeout_s=join_timeout_s)

    def latest(self) -> CameraFrame | None:
        return self.slot.get()[0]

    def wanted(self, now: float) -> bool:
        return True

    def start(self) -> None:
        self._worker.start()

    def stop(self) -> None:
        self._worker.stop()

    def _run(self, stop: threading.Event) -> None:
        """Publish frames into `slot` (and `stats`) until `stop` is set."""
        raise NotImplementedError
