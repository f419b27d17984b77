"""Server core benchmarks: pipeline latency at 90 Hz, IK solve time, accepted rate under a flood.

Each phase runs a real server on a free loopback port and a scripted operator over /ws; the
numbers come from the server's own monotonic timestamps (GET /api/telemetry).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from retarget.ik import ArmIK
from robots import panda
from tests.tools.client import HandStreamer
from tests.tools.launch import engaged_operator, start_server

CIRCLE_RADIUS_M = 0.08
CIRCLE_PERIOD_S = 4.0


def _circle(streamer: HandStreamer, center: np.ndarray, duration_s: float) -> None:
    """Move the wrist on a vertical circle in front of the operator for `duration_s`."""
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < duration_s:
        a = 2 * np.pi * t / CIRCLE_PERIOD_S
        streamer.set_right(center + CIRCLE_RADIUS_M * np.array([np.cos(a) - 1, np.sin(a), 0.0]))
        time.sleep(1 / 180)


def pipeline_at_90hz(frames: int = 3200) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp))
        try:
            streamer = engaged_operator(server, 90.0)
            center = streamer.right_wrist.copy()
            _circle(streamer, center, frames / 90.0)
            telemetry = server.get("/api/telemetry").json()
            status = server.status()
            streamer.stop()
        finally:
            server.stop()
    return {
        "frames_sent": streamer.sent,
        "frames_commanded": telemetry["control"]["frames_commanded"],
        "pipeline_ms": telemetry["pipeline_ms"],
        "stages_ms": telemetry["stages_ms"],
        "control_period_ms": telemetry["control"]["period_ms"],
        "deadline_misses": telemetry["control"]["deadline_misses"],
        "input_rate_hz": status["input"]["rate_hz"],
    }


def flood(duration_s: float = 6.0) -> dict[str, Any]:
    """A client sends as fast as it can; the loop must keep its 90 Hz deadline."""
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp))
        try:
            streamer = engaged_operator(server, None)
            time.sleep(0.5)
            before = server.get("/api/telemetry").json()["control"]
            accepted0 = server.status()["input"]["frames_accepted"]
            t0 = time.monotonic()
            status_ms = []
            while time.monotonic() - t0 < duration_s:
                s = time.perf_counter()
                server.get("/api/status")
                status_ms.append((time.perf_counter() - s) * 1e3)
                time.sleep(0.2)
            elapsed = time.monotonic() - t0
            accepted1 = server.status()["input"]["frames_accepted"]
            after = server.get("/api/telemetry").json()["control"]
            streamer.stop()
        finally:
            server.stop()
    ticks = after["ticks"] - before["ticks"]
    return {
        "accepted_fps": round((accepted1 - accepted0) / elapsed, 1),
        "control_ticks_per_s": round(ticks / elapsed, 1),
        "deadline_misses": after["deadline_misses"] - before["deadline_misses"],
        "control_period_ms": after["period_ms"],
        "status_response_ms": {
            "p50": round(float(np.percentile(status_ms, 50)), 2),
            "max": round(float(np.max(status_ms)), 2),
        },
    }


def ik_solve(n: int = 3000) -> dict[str, Any]:
    ik = ArmIK(panda.kinematic_model(), panda.SPEC.arms, dt=1 / 90)
    p0, R0 = ik.ee_pose("right")
    times = np.empty(n)
    for i in range(n):
        a = 2 * np.pi * i / (90 * CIRCLE_PERIOD_S)
        target = p0 + CIRCLE_RADIUS_M * np.array([np.cos(a) - 1, np.sin(a), 0.0])
        t = time.perf_counter()
        ik.solve({"right": (target, R0)})
        times[i] = (time.perf_counter() - t) * 1e3
    return {
        "n": n,
        "p50_ms": round(float(np.percentile(times, 50)), 4),
        "p99_ms": round(float(np.percentile(times, 99)), 4),
        "max_ms": round(float(times.max()), 4),
    }


def run() -> dict[str, Any]:
    return {"ik_solve": ik_solve(), "pipeline_90hz": pipeline_at_90hz(), "flood": flood()}
