"""One named daemon thread with a stop event: what every server thread (but the control loop) is.

A `Worker` runs `target(stop)` on thread `name` until `stop` (a `threading.Event`) is set or the
target returns. An exception that ends the target is logged with the thread's name and kept in
`error`, so a thread never dies silently. Each `start()` hands the target a fresh event, so a
thread that outlived its `join` timeout still sees its own stop and ends.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import threading
import time
from collections.abc import Callable

from robots.realtime import (
    make_realtime,
    name_native_thread,
    name_new_threads,
    name_python_threads,
    name_this_thread,
    real_time_allowed,
    start_thread,
)

log = logging.getLogger(__name__)

__all__ = [
    "OBSERVER_NICE",
    "Pacer",
    "Worker",
    "freeze_heap",
    "lower_priority",
    "make_realtime",
    "name_native_thread",
    "name_new_threads",
    "name_python_threads",
    "name_this_thread",
    "real_time_allowed",
    "start_thread",
]

# Observers (recording writers, the twin, the dashboard, video encoders) run this much nicer
# than the server's event loop, so the loop that takes the operator's frames and e-stops gets
# the CPU first when the machine is busy (docs/architecture.md).
OBSERVER_NICE = 5


def lower_priority(nice: int) -> None:
    """Make the calling thread (and threads it starts) nicer (Linux: nice is per thread).

    Never less nice than it is: a server started under `nice -n 19` keeps its observers there.
    """
    with contextlib.suppress(AttributeError, OSError):  # not Linux / not allowed: as it is
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, max(nice, os.getpriority(os.PRIO_PROCESS, tid)))


def pool_thread_started(nice: int) -> None:
    """A thread pool's initializer: the thread's Python name in the OS too (`executor_0`), and
    nicer than the event loop (`lower_priority`)."""
    name_native_thread(threading.current_thread())
    lower_priority(nice)


class Worker:
    """Thread `name` running `target(stop)`; `stop()` sets the event and joins (up to `join_timeout_s`)."""

    def __init__(
        self,
        name: str,
        target: Callable[[threading.Event], object],
        *,
        join_timeout_s: float | None = 3.0,
        nice: int = 0,
    ) -> None:
        self.name = name
        self.nice = nice  # > 0: the thread runs at this niceness (`lower_priority`)
        self.join_timeout_s = join_timeout_s  # [s]; None waits for the thread however long
        self.error: BaseException | None = None  # what ended the target, when it raised
        self._target = target
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def stopping(self) -> threading.Event:
        """The running thread's stop event (set by `request_stop`)."""
        return self._stopping

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start the thread; nothing happens while one started by this worker still runs."""
        if self._thread is not None and self._thread.is_alive() and not self._stopping.is_set():
            return
        self._stopping = threading.Event()
        self.error = None
        self._thread = start_thread(self._run, self.name, self._stopping)

    def request_stop(self) -> None:
        """Ask the thread to end (sets its stop event); returns at once."""
        self._stopping.set()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread (up to `timeout` [s], default `join_timeout_s`); True when it ended.

        Called from the worker's own thread it returns at once (a thread cannot join itself).
        """
        thread = self._thread
        if thread is None:
            return True
        if thread is threading.current_thread():
            return False
        thread.join(self.join_timeout_s if timeout is None else timeout)
        if thread.is_alive():
            log.warning("thread %s did not end within its join timeout", self.name)
            return False
        if self._thread is thread:
            self._thread = None
        return True

    def stop(self, timeout: float | None = None) -> bool:
        """`request_stop()` then `join(timeout)`; True when the thread ended."""
        self.request_stop()
        return self.join(timeout)

    def _run(self, stopping: threading.Event) -> None:
        if self.nice:
            lower_priority(self.nice)
        try:
            self._target(stopping)
        except Exception as exc:  # logged and kept: the owner reports it, the server goes on
            self.error = exc
            log.exception("thread %s stopped by an error", self.name)


class Pacer:
    """Paces a loop at `rate_hz` on the monotonic clock, without drift.

    Each `wait()` sleeps until the next period (on `stop`, when given, so a stop ends the sleep);
    a loop that is already late starts its schedule afresh from now instead of catching up.
    """

    def __init__(self, rate_hz: float, stop: threading.Event | None = None) -> None:
        self.period = 1.0 / rate_hz  # [s]
        self._stop = stop
        self._next = time.monotonic()

    def wait(self) -> None:
        self._next += self.period
        delay = self._next - time.monotonic()
        if delay <= 0:
            self._next = time.monotonic()
        elif self._stop is not None:
            self._stop.wait(delay)
        else:
            time.sleep(delay)


def freeze_heap() -> tuple[int, float, float]:
    """Put every object alive now (the models, the IK, the libraries: ~100 000) out of the
    garbage collector's reach, so that a full collection, which holds the GIL and so stops every
    other thread of the process (the control thread in the core, the event loop in the server),
    scans only what was made since. Called once when start-up is done. Returns (objects frozen,
    a full collection before [ms], after [ms]); docs/architecture.md "Scheduling"."""
    gc.collect()  # the start-up's garbage first: what is left is what a full collection scans
    t0 = time.perf_counter()
    gc.collect()
    before_ms = (time.perf_counter() - t0) * 1e3
    gc.freeze()
    t0 = time.perf_counter()
    gc.collect()
    return gc.get_freeze_count(), before_ms, (time.perf_counter() - t0) * 1e3
