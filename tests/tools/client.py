"""Test-side socket helpers; the scripted operator itself is server/demos/operator.py."""

from __future__ import annotations

import json
import time
from typing import Any

from websockets.sync.client import ClientConnection

from server.demos.operator import HandStreamer

__all__ = ["HandStreamer", "recv_json"]


def recv_json(
    ws: ClientConnection, want: str | None = None, timeout: float = 3.0
) -> dict[str, Any]:
    """The next JSON message (of type `want`, if given); server → client binary messages
    (the twin's poses) are skipped. Raises TimeoutError when none comes in `timeout` [s]."""
    deadline = time.monotonic() + timeout
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(f"no {want or 'JSON'} message within {timeout} s")
        raw = ws.recv(timeout=remaining)
        if isinstance(raw, str):
            message: dict[str, Any] = json.loads(raw)
            if want is None or message.get("type") == want:
                return message
