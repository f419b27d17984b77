"""A synthetic test-pattern camera (`--synthetic-cameras`): tests and benchmarks, no GL needed."""

from __future__ import annotations

import threading
import time

import numpy as np
import numpy.typing as npt

from server.cameras.base import CameraFrame, ThreadCamera
from server.worker import Pacer


class SyntheticCamera(ThreadCamera):
    """Thread `camera-<name>`: a moving colour pattern at `fps`."""

    kind = "synthetic"

    def __init__(self, name: str, *, width: int = 320, height: int = 240, fps: float = 30.0):
        super().__init__(name, width=width, height=height, fps=fps, join_timeout_s=2.0)
        y, x = np.mgrid[0:height, 0:width]
        self._base = np.stack(
            [x * 255 // max(1, width - 1), y * 255 // max(1, height - 1), (x + y) % 256], axis=-1
        ).astype(np.uint8)
        self.frames = 0

    def render(self, k: int) -> npt.NDArray[np.uint8]:
        rgb = np.roll(self._base, 4 * k, axis=1)
        bar = (2 * k) % self.height
        rgb[bar : bar + 8] = 255
        return rgb

    def _run(self, stop: threading.Event) -> None:
        pacer = Pacer(self.fps, stop)
        while not stop.is_set():
            t = time.monotonic_ns()
            self.slot.put(CameraFrame(self.render(self.frames), t))
            self.stats.frame(t)
            self.frames += 1
            pacer.wait()
