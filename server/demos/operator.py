"""A scripted operator's hands: synthetic hand (and controller) frames streamed over `/ws`.

The same binary frames a headset sends (server/protocol.py), so everything behind the socket
(validation, the lease, the jump guard, retargeting, IK, limits) is the operator's path.
Used by `xrteach demos`, the tests and the benchmarks.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from retarget.synthetic_hand import head_pose, synthetic_hand
from server.protocol import encode_frame
from server.worker import Pacer

Array = npt.NDArray[np.float64]


class HandStreamer:
    """Sends one frame per period from its own thread; the caller moves the hands in between.

    `rate_hz=None` sends as fast as the socket takes them (flood benchmark).
    """

    def __init__(
        self,
        url: str,
        *,
        rate_hz: float | None = 90.0,
        right_wrist: npt.ArrayLike = (0.2, 1.2, -0.35),
        head: Array | None = None,
    ) -> None:
        self.url = url
        self.rate_hz = rate_hz
        self._lock = threading.Lock()
        self.right_wrist = np.asarray(right_wrist, dtype=np.float64)
        self.right_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.right_pinch = 0.0
        self.right_tracked = True
        self.left_wrist: Array | None = None
        self.left_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.left_pinch = 0.0
        self.right_curl = 0.0
        self.right_pinch_with = "index"
        self.head = head if head is not None else head_pose()
        # Controllers per side (`set_controller`): None = not held (no controller section).
        self.controllers: dict[str, Array | None] = {"left": None, "right": None}
        self.seq = 0
        self.sent = 0
        self.messages: deque[dict[str, Any]] = deque(maxlen=2000)
        self.close_code: int | None = None
        self.sending = True  # False: keep the socket open but send nothing (stale input)
        self._burst = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ws: ClientConnection | None = None

    # -- pose control (any thread) ----------------------------------------------------------------
    def set_right(
        self,
        wrist: npt.ArrayLike | None = None,
        *,
        wxyz: npt.ArrayLike | None = None,
        pinch: float | None = None,
        tracked: bool | None = None,
        curl: float | None = None,
        pinch_with: str | None = None,
    ) -> None:
        with self._lock:
            if curl is not None:
                self.right_curl = curl
            if pinch_with is not None:
                self.right_pinch_with = pinch_with
            if wrist is not None:
                self.right_wrist = np.asarray(wrist, dtype=np.float64)
            if wxyz is not None:
                self.right_wxyz = np.asarray(wxyz, dtype=np.float64)
            if pinch is not None:
                self.right_pinch = pinch
            if tracked is not None:
                self.right_tracked = tracked

    def set_controller(
        self,
        side: str,
        position: npt.ArrayLike | None = None,
        *,
        wxyz: npt.ArrayLike | None = None,
        trigger: float | None = None,
        squeeze: float | None = None,
        stick: tuple[float, float] | None = None,
        a_x: float | None = None,
        b_y: float | None = None,
        held: bool = True,
    ) -> None:
        """Hold a controller on `side` (its grip pose and gamepad values); `held=False` puts it
        down. Values not given keep their last setting (0 for a new controller)."""
        with self._lock:
            if not held:
                self.controllers[side] = None
                return
            c = self.controllers[side]
            if c is None:
                c = np.zeros(15)
                c[:3] = self.right_wrist if side == "right" else (-0.2, 1.2, -0.35)
                c[3] = 1.0
            else:
                c = c.copy()
            if position is not None:
                c[:3] = np.asarray(position, dtype=np.float64)
            if wxyz is not None:
                c[3:7] = np.asarray(wxyz, dtype=np.float64)
            for index, value in ((7, trigger), (8, squeeze), (11, a_x), (12, b_y)):
                if value is not None:
                    c[index] = value
            if stick is not None:
                c[9:11] = stick
            self.controllers[side] = c

    def move_controller(self, side: str, delta: npt.ArrayLike, duration_s: float) -> None:
        """Move a held controller's grip by `delta` [m] in a straight line (blocking)."""
        c = self.controllers[side]
        assert c is not None, "set_controller() first"
        start = c[:3].copy()
        d = np.asarray(delta, dtype=np.float64)
        n = max(1, int(duration_s * 90.0))
        for i in range(1, n + 1):
            self.set_controller(side, start + d * (i / n))
            time.sleep(duration_s / n)

    def set_left(
        self,
        wrist: npt.ArrayLike | None = None,
        *,
        wxyz: npt.ArrayLike | None = None,
        pinch: float | None = None,
    ) -> None:
        """Track the left hand too (`wrist=None` on a fresh streamer means untracked)."""
        with self._lock:
            if wrist is not None:
                self.left_wrist = np.asarray(wrist, dtype=np.float64)
            if wxyz is not None:
                self.left_wxyz = np.asarray(wxyz, dtype=np.float64)
            if pinch is not None:
                self.left_pinch = pinch

    def move_both(
        self, right_delta: npt.ArrayLike, left_delta: npt.ArrayLike, duration_s: float
    ) -> None:
        """Move both wrists in straight lines over `duration_s` (blocking; left must be tracked)."""
        assert self.left_wrist is not None
        r0, l0 = self.right_wrist.copy(), self.left_wrist.copy()
        dr, dl = np.asarray(right_delta, float), np.asarray(left_delta, float)
        n = max(1, int(duration_s * 90.0))
        for i in range(1, n + 1):
            self.set_right(r0 + dr * (i / n))
            self.set_left(l0 + dl * (i / n))
            time.sleep(duration_s / n)

    def move_right(self, delta: npt.ArrayLike, duration_s: float, steps_hz: float = 90.0) -> None:
        """Move the right wrist by `delta` [m] in a straight line over `duration_s` (blocking)."""
        start = self.right_wrist.copy()
        d = np.asarray(delta, dtype=np.float64)
        n = max(1, int(duration_s * steps_hz))
        for i in range(1, n + 1):
            self.set_right(start + d * (i / n))
            time.sleep(duration_s / n)

    def burst(self, n: int) -> None:
        """Send `n` frames back to back on the next tick (as a stalled client catching up would)."""
        with self._lock:
            self._burst = n

    def frame(self) -> bytes:
        with self._lock:
            self.seq = (self.seq + 1) & 0xFFFFFFFF
            right = (
                synthetic_hand(
                    self.right_wrist,
                    self.right_wxyz,
                    pinch=self.right_pinch,
                    curl=self.right_curl,
                    pinch_with=self.right_pinch_with,
                )
                if self.right_tracked
                else None
            )
            left = (
                synthetic_hand(self.left_wrist, self.left_wxyz, pinch=self.left_pinch, side="left")
                if self.left_wrist is not None
                else None
            )
            return encode_frame(
                seq=self.seq,
                t_ms=time.time() * 1000.0,
                head=self.head,
                left_hand=left,
                right_hand=right,
                left_controller=self.controllers["left"],
                right_controller=self.controllers["right"],
            )

    # -- socket ---------------------------------------------------------------------------------------
    def send_json(self, message: dict[str, Any]) -> None:
        assert self._ws is not None
        self._ws.send(json.dumps(message))

    def start(self) -> HandStreamer:
        self._ws = cast(
            ClientConnection, connect(self.url, open_timeout=10, max_size=2**22).__enter__()
        )
        self._thread = threading.Thread(target=self._run, name="hand-streamer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._ws is not None:
            self._ws.close()

    def __enter__(self) -> HandStreamer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _drain(self) -> None:
        assert self._ws is not None
        while True:
            try:
                raw = self._ws.recv(timeout=0)
            except TimeoutError:
                return
            if isinstance(raw, str):
                self.messages.append(json.loads(raw))

    def _run(self) -> None:
        assert self._ws is not None
        pacer = Pacer(self.rate_hz) if self.rate_hz else None
        try:
            while not self._stop.is_set():
                with self._lock:
                    count, self._burst = max(self._burst, 1 if self.sending else 0), 0
                for _ in range(count):
                    self._ws.send(self.frame())
                    self.sent += 1
                self._drain()
                if pacer is not None:
                    pacer.wait()
        except ConnectionClosed as exc:
            self.close_code = exc.rcvd.code if exc.rcvd is not None else None

    def errors(self) -> list[dict[str, Any]]:
        return [m for m in list(self.messages) if m.get("type") == "error"]
