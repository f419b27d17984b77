"""Does the dashboard slow the control loop? Control-loop and pipeline p99 with and without it.

Three phases, each a fresh server (sim Panda) driven by a scripted operator at 90 Hz on a circle:
`off` (--no-dashboard), `idle` (dashboard running, nobody watching) and `watched` (a headless
Chromium tab on the dashboard URL, rendering with SwiftShader, for the whole phase). Numbers are
the server's own (GET /api/telemetry). Note the `watched` phase also pays for the browser's
software rendering on the same machine, which a real dashboard viewer would not.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from tests.tools.dashboard_tab import HeadlessTab, missing
from tests.tools.launch import engaged_operator, start_server

PHASE_S = 12.0
CIRCLE_RADIUS_M = 0.08
CIRCLE_PERIOD_S = 4.0


def _phase(mode: str, duration_s: float) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp), dashboard=mode != "off")
        try:
            tab: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
            if mode == "watched":
                tab = HeadlessTab(server.status()["dashboard"]["url"] + f"?token={server.token}")
            with tab:
                time.sleep(1.0)
                streamer = engaged_operator(server)
                center = streamer.right_wrist.copy()
                t0 = time.monotonic()
                re_engaged = 0
                while (t := time.monotonic() - t0) < duration_s:
                    a = 2 * np.pi * t / CIRCLE_PERIOD_S
                    offset = CIRCLE_RADIUS_M * np.array([np.cos(a) - 1, np.sin(a), 0.0])
                    streamer.set_right(center + offset)
                    time.sleep(1 / 180)
                    check = int(t * 4) != int((t - 1 / 180) * 4)  # 4 Hz: keep it engaged
                    if check and server.status()["teleop"]["state"] != "engaged":
                        re_engaged += 1
                        server.post("/api/teleop/engage")
                telemetry = server.get("/api/telemetry").json()
                status = server.status()
                streamer.stop()
        finally:
            server.stop()
    control = telemetry["control"]
    return {
        "dashboard": status.get("dashboard"),
        "frames_sent": streamer.sent,
        "frames_commanded": control["frames_commanded"],
        "control_period_ms": control["period_ms"],
        "control_work_ms": control["work_ms"],
        "pipeline_ms": telemetry["pipeline_ms"],
        "deadline_misses": control["deadline_misses"],
        "re_engaged": re_engaged,
    }


def run(duration_s: float = PHASE_S) -> dict[str, Any]:
    results: dict[str, Any] = {"phase_s": duration_s}
    for mode in ("off", "idle", "watched"):
        if mode == "watched" and (why := missing()) is not None:
            results[mode] = {"skipped": why}
            continue
        results[mode] = _phase(mode, duration_s)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
