"""Real cameras through OpenCV (optional: `pip install opencv-python-headless`).

Thread `camera-<name>` reads the device as fast as it delivers, so the slot always holds the
freshest frame (OpenCV's own buffer is set to one frame where the backend allows it). A video
file in place of a device is read at `fps` and started again after its end. A device
that fails to open, or stops delivering, gives one log line and the camera shows "no signal";
the thread retries opening it every few seconds.

A side-by-side stereo camera (`stereo`: the UVC stereo modules, ZED-style cameras) is one device
delivering left | right in each frame; it is read the same way at its full width (2 eyes), so
the two eyes of a frame are always of one exposure.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any

import numpy as np

from server.cameras.base import CameraFrame, Stereo, ThreadCamera
from server.cameras.sim import RENDER_NICE
from server.worker import lower_priority

log = logging.getLogger(__name__)

REOPEN_AFTER_S = 3.0


class OpenCVCamera(ThreadCamera):
    kind = "opencv"

    def __init__(
        self,
        name: str,
        device: int | str,
        *,
        width: int,
        height: int,
        fps: float,
        stereo: Stereo | None = None,
    ) -> None:
        """`width` is the frame's: for a stereo camera both eyes (2 × one eye's width)."""
        super().__init__(name, width=width, height=height, fps=fps)
        self.device = device
        self.stereo = stereo

    def _open(self) -> Any:
        import cv2  # optional dependency, imported only when a real camera is configured

        cap = cv2.VideoCapture(self.device)
        if not cap.isOpened():
            cap.release()
            return None
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return cap

    def _run(self, stop: threading.Event) -> None:
        lower_priority(RENDER_NICE)
        try:
            import cv2
        except ImportError:
            reason = "OpenCV is not installed (pip install opencv-python-headless)"
            log.error("camera %s (%s): %s", self.name, self.device, reason)
            self.stats.failed(reason)
            return
        reported = False  # one log line per outage, not one per retry
        while not stop.is_set():
            cap = self._open()
            if cap is None:
                if not reported:
                    log.error("camera %s: cannot open device %r; retrying", self.name, self.device)
                    reported = True
                self.stats.failed(f"cannot open device {self.device!r}")
                stop.wait(REOPEN_AFTER_S)
                continue
            if reported:
                log.info("camera %s: device %r is delivering again", self.name, self.device)
            reported = False
            # A video file stands in for a device (demos, tests): read it at `fps`, not at once.
            paced = isinstance(self.device, str) and os.path.isfile(self.device)
            next_t = time.monotonic()
            try:
                while not stop.is_set():
                    if paced:
                        next_t += 1.0 / self.fps
                        stop.wait(max(0.0, next_t - time.monotonic()))
                    ok, bgr = cap.read()
                    t = time.monotonic_ns()
                    if not ok or bgr is None:
                        log.error("camera %s: device %r stopped delivering", self.name, self.device)
                        reported = True
                        self.stats.failed(f"device {self.device!r} stopped delivering")
                        break
                    if bgr.shape[1] != self.width or bgr.shape[0] != self.height:
                        bgr = cv2.resize(bgr, (self.width, self.height))
                    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
                    self.slot.put(CameraFrame(rgb, t))
                    self.stats.frame(t)
            finally:
                cap.release()
            stop.wait(REOPEN_AFTER_S)
