"""Latest-value slot: the hand-off between threads that never queues."""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds only the newest value; readers can wait for one newer than what they last saw."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: T | None = None
        self._version = 0

    def put(self, value: T) -> None:
        with self._cond:
            self._value = value
            self._version += 1
            self._cond.notify_all()

    def get(self) -> tuple[T | None, int]:
        """(newest value, its version); version 0 means nothing was ever put."""
        with self._cond:
            return self._value, self._version

    def wake(self) -> None:
        """Wake waiting readers without a new value (used at shutdown)."""
        with self._cond:
            self._cond.notify_all()

    def wait_newer(self, version: int, timeout: float) -> tuple[T | None, int]:
        """Block until a value newer than `version` arrives or `timeout` [s] passes."""
        with self._cond:
            if self._version == version and timeout > 0:
                self._cond.wait(timeout)
            return self._value, self._version
