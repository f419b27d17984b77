"""A synthetic test-pattern camera (`--synthetic-cameras`): tests and benchmarks, no GL needed."""

from __future__ import annotations

import threading
import time

import numpy as np
import numpy.typing as npt

from server.cameras.base import CameraFrame, Stereo, ThreadCamera
from server.worker import Pacer

# A synthetic stereo pair marks each eye: the middle of the left half red, of the right half blue
# (the browser test checks each eye's view samples its own half).
LEFT_MARK = (230, 20, 20)
RIGHT_MARK = (20, 20, 230)
SYNTHETIC_STEREO = Stereo(baseline_m=0.063, hfov_deg=60.0)


class SyntheticCamera(ThreadCamera):
    """Thread `camera-<name>`: a moving colour pattern at `fps`; `stereo`: two eyes side by side
    (the frame is `width` wide), the middle half of each eye's image filled with its mark."""

    kind = "synthetic"

    def __init__(
        self,
        name: str,
        *,
        width: int = 320,
        height: int = 240,
        fps: float = 30.0,
        stereo: bool = False,
    ):
        super().__init__(name, width=width, height=height, fps=fps, join_timeout_s=2.0)
        self.stereo = SYNTHETIC_STEREO if stereo else None
        y, x = np.mgrid[0:height, 0:width]
        self._base = np.stack(
            [x * 255 // max(1, width - 1), y * 255 // max(1, height - 1), (x + y) % 256], axis=-1
        ).astype(np.uint8)
        self.frames = 0

    def render(self, k: int) -> npt.NDArray[np.uint8]:
        rgb = np.roll(self._base, 4 * k, axis=1)
        bar = (2 * k) % self.height
        rgb[bar : bar + 8] = 255
        if self.stereo is not None:
            eye = self.width // 2
            h = self.height
            for k, mark in enumerate((LEFT_MARK, RIGHT_MARK)):
                x0 = k * eye
                rgb[h // 4 : 3 * h // 4, x0 + eye // 4 : x0 + 3 * eye // 4] = mark
        return rgb

    def _run(self, stop: threading.Event) -> None:
        pacer = Pacer(self.fps, stop)
        while not stop.is_set():
            t = time.monotonic_ns()
            self.slot.put(CameraFrame(self.render(self.frames), t))
            self.stats.frame(t)
            self.frames += 1
            pacer.wait()
