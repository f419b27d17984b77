"""How far the server has listened: the event loop's heartbeat, for the stale-input watchdog.

A silence is judged on what the server could have heard. When the event loop itself is stalled
(a busy machine, a thread that keeps the GIL, a frozen process), the operator's frames wait in
the kernel's socket buffer and are read late, in a burst: the operator was not silent, the server
was deaf. So the watchdog counts a silence only up to `Hearing.heard_ns()`, the newest time
before which everything that reached the server's sockets has been read and handed on: the time
of the heartbeat before the newest one (the loop has run a full iteration since then, reading every
socket that was readable at it). docs/safety.md, "stale input", has the whole rule.

One writer (the heartbeat task on the event loop) and any number of readers, in any process:
the two int64 may live in the shared block of the core process (server/core/process.py).
"""

from __future__ import annotations

import asyncio
import time

import numpy as np

HEARTBEAT_S = 0.004  # a silence is seen at most two beats late


class Hearing:
    """`[heard up to, newest beat]` in monotonic ns; 0 before the second beat."""

    BYTES = 16

    def __init__(self, buffer: memoryview | None = None) -> None:
        self._t = np.ndarray((2,), np.int64, buffer if buffer is not None else bytearray(16))

    def beat(self, now_ns: int) -> None:
        """The event loop is running at `now_ns`: what arrived before the last beat was read."""
        self._t[0] = self._t[1]
        self._t[1] = now_ns

    def heard_ns(self) -> int | None:
        """Every byte that reached the server before this has been read; None: no heartbeat
        runs (a core without a server, or one not yet started), so the reader's clock counts."""
        heard = int(self._t[0])
        return heard or None

    async def run(self) -> None:
        """The heartbeat, on the server's event loop, until cancelled."""
        while True:
            self.beat(time.monotonic_ns())
            await asyncio.sleep(HEARTBEAT_S)
