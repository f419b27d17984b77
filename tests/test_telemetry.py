"""GET /api/telemetry's window (`since_tick`, `since_frame`): percentiles over the newer samples only."""

from __future__ import annotations

from typing import Any

from server.telemetry import Telemetry


def test_since_narrows_the_rings_to_the_newer_samples() -> None:
    tel = Telemetry(size=25)
    for _ in range(20):
        tel.tick(50.0, 1.0, missed=True)  # a slow start-up: outside the window
        tel.frame_commanded(0, 0, 0, 0, 40_000_000)
    before: Any = tel.detail()["control"]
    for _ in range(10):
        tel.tick(11.0, 2.0, missed=False)
        tel.frame_commanded(0, 0, 0, 0, 1_000_000)
    window: Any = tel.detail(before["ticks"], before["frames_commanded"])
    assert window["control"]["period_ms"]["n"] == 10
    assert window["control"]["period_ms"]["max"] == 11.0
    assert window["control"]["work_ms"]["p99"] == 2.0
    assert window["pipeline_ms"]["n"] == 10 and window["pipeline_ms"]["max"] == 1.0
    everything: Any = tel.detail()
    assert everything["control"]["period_ms"]["n"] == 25  # the ring holds 25
    assert everything["control"]["period_ms"]["max"] == 50.0
    # A window larger than the ring is the whole ring; one from the future is empty.
    whole: Any = tel.detail(0, 0)
    future: Any = tel.detail(10**6, 10**6)
    assert whole["pipeline_ms"]["n"] == 25 and future["pipeline_ms"]["n"] == 0
