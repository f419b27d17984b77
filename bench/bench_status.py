"""Many watchers cost one status: GET /api/status answer time with 0 and 100 idle sockets.

A fresh server (sim Panda, no dashboard, no cameras) per row; N authenticated `/ws` sockets that
only read what they are sent (one asyncio loop in this process); then 300 `GET /api/status`
10 ms apart. The status is built once per 100 ms and shared (server/runtime.py), so the row with
100 sockets should answer as fast as the one without: target p99 < 100 ms (issue 27; the probe
saw 5-13 % of requests over 100 ms and 746 ms worst when each socket built its own). Also the
server's `status_builds` per second over the requests (10 per second: one per period).
"""

from __future__ import annotations

import asyncio
import contextlib
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from tests.tools.launch import start_server

REQUESTS = 300
SOCKETS = (0, 100)


def _row(sockets: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp), timeout_s=120)
        stop = threading.Event()
        ready = threading.Event()

        async def watch() -> None:
            from websockets.asyncio.client import connect
            from websockets.exceptions import ConnectionClosed

            conns = [await connect(server.ws_url) for _ in range(sockets)]
            ready.set()

            async def drain(conn: Any) -> None:
                with contextlib.suppress(ConnectionClosed):
                    async for _ in conn:
                        pass

            tasks = [asyncio.create_task(drain(c)) for c in conns]
            while not stop.is_set():
                await asyncio.sleep(0.05)
            for c in conns:
                await c.close()
            await asyncio.gather(*tasks, return_exceptions=True)

        watchers = threading.Thread(target=lambda: asyncio.run(watch()), daemon=True)
        watchers.start()
        try:
            ready.wait(120)
            time.sleep(2.0)
            times = []
            with httpx.Client(base_url=server.base_url, timeout=30) as client:
                builds0 = client.get("/api/status").json()["server"]["status_builds"]
                t0 = time.monotonic()
                for _ in range(REQUESTS):
                    t = time.perf_counter()
                    client.get("/api/status").raise_for_status()
                    times.append((time.perf_counter() - t) * 1e3)
                    time.sleep(0.01)
                wall = time.monotonic() - t0
                builds = client.get("/api/status").json()["server"]["status_builds"] - builds0
        finally:
            stop.set()
            watchers.join(timeout=10)
            server.stop()
    ms = np.asarray(times)
    return {
        "sockets": sockets,
        "requests": REQUESTS,
        "status_ms": {
            "p50": round(float(np.percentile(ms, 50)), 2),
            "p99": round(float(np.percentile(ms, 99)), 2),
            "max": round(float(ms.max()), 2),
        },
        "over_100_ms": int((ms > 100).sum()),
        "builds_per_s": round(builds / wall, 1),
    }


def run() -> dict[str, Any]:
    return {f"sockets_{n}": _row(n) for n in SOCKETS}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
