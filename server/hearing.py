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
    """`[heard up to, newest beat]` in monotonic ns; 0 before the second beat.

    A socket whose reading is paused (uvicorn reads no more while its handler has messages
    queued: server/ws.py `ReadStampedProtocol`) holds `heard` back at its last read, if it is
    the operator's: after a stall the loop works through a batch one message per turn, and the
    frames behind it wait in the kernel, unheard, however often the loop beats meanwhile.
    """

    BYTES = 16

    def __init__(self, buffer: memoryview | None = None) -> None:
        self._t = np.ndarray((2,), np.int64, buffer if buffer is not None else bytearray(16))
        self._holds: dict[int, int] = {}  # reader → its last read, while its reading is paused
        self.operator_reader: int | None = None  # the lease holder's socket (server/ws.py)

    def hold(self, reader: int, read_ns: int) -> None:
        """`reader` reads no more for now: nothing after `read_ns` has been heard from it."""
        self._holds[reader] = read_ns
        if reader == self.operator_reader:
            self._t[0] = min(int(self._t[0]), read_ns)

    def release(self, reader: int) -> None:
        self._holds.pop(reader, None)

    def beat(self, now_ns: int) -> None:
        """The event loop is running at `now_ns`: what arrived before the last beat was read
        (short of what the operator's socket holds back)."""
        held = self._holds.get(self.operator_reader) if self.operator_reader is not None else None
        previous = int(self._t[1])
        self._t[0] = previous if held is None else min(previous, held)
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
