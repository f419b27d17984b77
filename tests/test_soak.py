"""Soak: a bounded run at 90 Hz with a viewer connected and recording on.

`XRTEACH_SOAK_S` sets the length (20 s in `make test`; `make soak` runs 10 minutes). Memory must
stay within a bound, the accepted input rate must not drift, and the log must hold no error.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from tests.tools.client import HandStreamer
from tests.tools.launch import start_server

SOAK_S = float(os.environ.get("XRTEACH_SOAK_S", "20"))
RSS_GROWTH_LIMIT_MB = 60.0


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def test_soak_memory_rate_and_log_stay_clean(tmp_path: Path) -> None:
    server = start_server(tmp_path)
    stop = threading.Event()
    viewer_messages = [0]

    def viewer() -> None:  # a second page: receives status, never drives
        with connect(server.ws_url) as ws:
            while not stop.is_set():
                try:
                    raw = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(raw, str) and json.loads(raw).get("type") == "status":
                    viewer_messages[0] += 1

    try:
        with HandStreamer(server.ws_url) as op:
            deadline = time.monotonic() + 10
            while server.post("/api/teleop/engage").status_code != 200:
                assert time.monotonic() < deadline
                time.sleep(0.1)
            viewer_thread = threading.Thread(target=viewer, daemon=True)
            viewer_thread.start()
            assert server.post("/api/recording/start", {"task": "soak"}).status_code == 200
            center = op.right_wrist.copy()
            t0 = time.monotonic()
            rates, rss = [], []
            next_sample = t0 + 2.0
            while (t := time.monotonic() - t0) < SOAK_S:
                a = 2 * np.pi * t / 4.0
                op.set_right(center + 0.06 * np.array([np.cos(a) - 1, np.sin(a), 0.0]))
                if time.monotonic() >= next_sample:
                    rates.append(server.status()["input"]["rate_hz"])
                    rss.append(rss_mb(server.process.pid))
                    next_sample += 2.0
                time.sleep(1 / 120)
            stopped = server.post("/api/recording/stop", {"keep": True})
            assert stopped.status_code == 200, stopped.text
            status = server.status()
        stop.set()
        viewer_thread.join(timeout=5)
    finally:
        server.stop()
    assert status["teleop"]["state"] == "engaged", status["teleop"]
    assert viewer_messages[0] >= 5 * SOAK_S  # status at 10 Hz (a margin for a busy machine)
    # Memory: after warm-up (first sample) the server may not keep growing.
    assert max(rss) - rss[0] < RSS_GROWTH_LIMIT_MB, rss
    # Rate: no drift between the first and the last third of the run.
    third = max(1, len(rates) // 3)
    first, last = np.mean(rates[:third]), np.mean(rates[-third:])
    assert abs(first - last) < 15.0, rates
    assert min(rates) > 45.0, rates
    log = server.log()
    assert "Traceback" not in log and " ERROR " not in log, log[-3000:]
    assert status["control"]["ik_failures"] == 0
