"""Shared memory between the server and the control core: latest-value slots, no queues.

A `SharedBlock` is a file in /dev/shm mapped by both processes; the server creates it, the
core maps it, and the server unlinks the name once the core is up (the mappings live on, so
nothing is left behind even if both are killed). A `SeqSlot` is one latest-value slot in a block:
a sequence counter (odd while the single writer copies), the length, the bytes. Readers copy and
retry if the counter moved, so a reader never waits for the writer and the writer never waits
at all. `FrameSlot` carries one validated hand frame in a fixed binary layout; `SharedFrames`
is the core's side of it, with the wake-up pipe the server pokes at every frame.
"""

from __future__ import annotations

import contextlib
import dataclasses
import mmap
import os
import select
import struct
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from server.protocol import HandFrame, ReceivedFrame

_HEADER = 16  # int64 sequence, int64 length
_READ_ATTEMPTS = 24  # a reader gives up on a mid-write slot after ~1.6 ms and reads it next time


def shm_dir() -> Path:
    """Where shared blocks live: /dev/shm (RAM) when the system has it."""
    dev = Path("/dev/shm")
    return dev if dev.is_dir() and os.access(dev, os.W_OK) else Path(tempfile.gettempdir())


class SharedBlock:
    """`size` bytes mapped from the file at `path` (created zeroed when `create`)."""

    def __init__(self, path: Path, size: int, *, create: bool) -> None:
        self.path = path
        self.size = size
        flags = os.O_RDWR | (os.O_CREAT | os.O_EXCL if create else 0)
        fd = os.open(path, flags, 0o600)
        try:
            if create:
                os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self.buf = memoryview(self._mm)

    @classmethod
    def create(cls, tag: str, size: int) -> SharedBlock:
        fd, name = tempfile.mkstemp(prefix=f"xrteach-{tag}-", dir=shm_dir())
        os.close(fd)
        os.unlink(name)  # mkstemp only chose a free name; O_EXCL makes it ours
        return cls(Path(name), size, create=True)

    def unlink(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def close(self) -> None:
        self.buf.release()
        with contextlib.suppress(BufferError):  # a numpy view may still point into it
            self._mm.close()


class SeqSlot:
    """One latest-value slot of `capacity` bytes at `offset` of a shared buffer; one writer."""

    def __init__(self, buf: memoryview, offset: int, capacity: int) -> None:
        self._header = np.ndarray((2,), np.int64, buf, offset)
        self._data = buf[offset + _HEADER : offset + _HEADER + capacity]
        self.capacity = capacity

    @staticmethod
    def bytes_needed(capacity: int) -> int:
        return _HEADER + capacity

    def write(self, data: bytes) -> None:
        n = len(data)
        if n > self.capacity:
            raise ValueError(f"{n} bytes do not fit a {self.capacity}-byte slot")
        seq = int(self._header[0])
        self._header[0] = seq + 1  # odd: being written
        self._data[:n] = data
        self._header[1] = n
        self._header[0] = seq + 2

    def version(self) -> int:
        return int(self._header[0]) // 2

    def read(self, last_version: int = -1) -> tuple[bytes | None, int]:
        """(the newest bytes, their version), or (None, `last_version`) when nothing is newer.

        Never waits for long and never raises: a writer caught mid-copy (descheduled by a busy
        machine) gets a few yields, then the reader goes on with what it had and reads the new
        value on its next call. It never spins: the writer may be waiting for this very CPU.
        """
        for attempt in range(_READ_ATTEMPTS):
            seq = int(self._header[0])
            if seq // 2 == last_version:
                return None, last_version
            if seq & 1:  # the writer is mid-copy (a few microseconds, unless it was preempted)
                time.sleep(0 if attempt < 8 else 0.0001)
                continue
            n = min(int(self._header[1]), self.capacity)
            data = bytes(self._data[:n])
            if int(self._header[0]) == seq:
                return (data if seq else None), seq // 2
        return None, last_version


# A frame in the slot: seq, flags, driving, t_recv, t_woke, t_decoded, t_posted, sender gap
# (int64) · t_ms · the poses (float64).
_FRAME_HEAD = struct.Struct("<qqqqqqqqd")
_SECTIONS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("head", (7,)),
    ("left_hand", (25, 7)),
    ("right_hand", (25, 7)),
    ("left_controller", (15,)),
    ("right_controller", (15,)),
)
_FLOATS = sum(int(np.prod(shape)) for _, shape in _SECTIONS)
FRAME_SLOT_BYTES = _FRAME_HEAD.size + 8 * _FLOATS


def pack_frame(received: ReceivedFrame, driving: bool) -> bytes:
    f, r = received.frame, received
    head = _FRAME_HEAD.pack(
        f.seq,
        f.flags,
        int(driving),
        r.t_recv_ns,
        r.t_woke_ns,
        r.t_decoded_ns,
        r.t_posted_ns,
        r.sender_gap_ns,
        f.t_ms,
    )
    floats = np.concatenate(
        [np.asarray(getattr(f, name), np.float64).ravel() for name, _ in _SECTIONS]
    )
    return head + floats.tobytes()


def unpack_frame(data: bytes) -> tuple[ReceivedFrame, bool]:
    seq, flags, driving, t_recv, t_woke, t_decoded, t_posted, gap, t_ms = _FRAME_HEAD.unpack_from(
        data, 0
    )
    floats = np.frombuffer(data, np.float64, _FLOATS, _FRAME_HEAD.size)
    sections = {}
    i = 0
    for name, shape in _SECTIONS:
        n = int(np.prod(shape))
        sections[name] = floats[i : i + n].reshape(shape).copy()
        i += n
    frame = HandFrame(seq=seq, t_ms=t_ms, flags=flags, **sections)
    received = ReceivedFrame(frame, t_recv, t_decoded, t_woke, t_posted, gap)
    return received, bool(driving)


class FramePoster:
    """The server's side: write each accepted frame into the slot, then poke the core awake."""

    def __init__(self, slot: SeqSlot, wake_fd: int) -> None:
        self._slot = slot
        self._wake_fd = wake_fd
        os.set_blocking(wake_fd, False)
        self._lock = threading.Lock()  # one writer at a time (the event loop; tests' threads)

    def post(self, received: ReceivedFrame, driving: bool) -> None:
        posted = dataclasses.replace(received, t_posted_ns=time.monotonic_ns())
        data = pack_frame(posted, driving)
        with self._lock:
            self._slot.write(data)
        # A full pipe (the core is behind: it reads the newest anyway) or a gone core: no wake.
        with contextlib.suppress(BlockingIOError, BrokenPipeError):
            os.write(self._wake_fd, b"\x01")


class SharedFrames:
    """The core's side of the frame slot, shaped like `LatestSlot` for the control loop.

    `on_input(t_recv_ns, sender_gap_ns)` is called once per new frame that tracks a driving hand
    or controller (the session's freshness), whichever thread reads it first.
    """

    def __init__(self, slot: SeqSlot, wake_fd: int, on_input: Callable[[int, int], None]) -> None:
        self._slot = slot
        self._wake_fd = wake_fd
        self._on_input = on_input
        self._local_r, self._local_w = os.pipe()
        os.set_blocking(self._local_w, False)
        self._lock = threading.Lock()
        self._value: ReceivedFrame | None = None
        self._version = 0

    def get(self) -> tuple[ReceivedFrame | None, int]:
        with self._lock:
            data, version = self._slot.read(self._version)
            if data is not None:
                received, driving = unpack_frame(data)
                self._value, self._version = received, version
                if driving:
                    self._on_input(received.t_recv_ns, received.sender_gap_ns)
            return self._value, self._version

    def wait_newer(self, version: int, timeout: float) -> tuple[ReceivedFrame | None, int]:
        value, current = self.get()
        if current != version or timeout <= 0:
            return value, current
        ready, _, _ = select.select([self._wake_fd, self._local_r], [], [], timeout)
        for fd in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(fd, 4096)
        return self.get()

    def wake(self) -> None:
        with contextlib.suppress(BlockingIOError):
            os.write(self._local_w, b"\x01")
