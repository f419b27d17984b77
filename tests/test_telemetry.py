"""GET /api/telemetry's window (`since_tick`, `since_frame`): percentiles over the newer samples only."""

from __future__ import annotations

from typing import Any

from server.telemetry import Telemetry


def test_since_narrows_the_rings_to_the_newer_samples() -> None:
    tel = Telemetry(size=25)
    for _ in range(20):
        tel.tick(50.0, 1.0, missed=True)  # a slow start-up: outside the window
        tel.frame_commanded((0, 0, 0, 0, 0, 0, 0, 40_000_000))
    before: Any = tel.detail()["control"]
    for _ in range(10):
        tel.tick(11.0, 2.0, missed=False)
        tel.frame_commanded((0, 0, 0, 0, 0, 0, 0, 1_000_000))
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


def test_a_frames_stages_add_up_to_its_pipeline() -> None:
    tel = Telemetry(size=8)
    ms = 1_000_000
    # read, loop hand-off, decoded (untimed: 0), posted, core woke, retargeted, IK, commanded
    tel.frame_commanded((0, 10 * ms, 0, 30 * ms, 40 * ms, 60 * ms, 70 * ms, 100 * ms))
    detail: Any = tel.detail()
    stages = {name: s["max"] for name, s in detail["stages_ms"].items()}
    assert stages == {
        "loop": 10.0,
        "decode": 0.0,
        "post": 20.0,
        "wake": 10.0,
        "retarget": 20.0,
        "ik": 10.0,
        "command": 30.0,
    }
    assert sum(stages.values()) == detail["pipeline_ms"]["max"] == 100.0


def test_a_slow_command_is_the_stage_its_missed_deadlines_are_put_down_to() -> None:
    """A driver whose command blocks 50 ms (a synchronous SDK call over a slow link) on the
    real panda sim and control thread: each commanded tick overruns, and the late tick after it
    names `command`, not the core's wake-up. (On a machine short of CPU another stage of a tick
    can take longer still, and is named for it: hence 80 %, not all.)"""
    import time

    from robots.registry import get_setup
    from server.config import Settings
    from server.control import ReceivedFrame
    from server.core.local import LocalCore
    from server.protocol import decode_frame
    from tests.tools.client import HandStreamer

    robot = get_setup("panda").make_sim()
    plain_command = robot.command
    command_s = 0.050

    def slow_command(command: Any) -> None:
        time.sleep(command_s)
        plain_command(command)

    robot.command = slow_command  # type: ignore[method-assign]
    core = LocalCore(Settings(robot="panda", core="thread"), robot)
    hands = HandStreamer("ws://frames.only")  # its frame builder, no socket
    core.start()
    try:

        def send() -> None:
            now = time.monotonic_ns()
            core.submit_frame(ReceivedFrame(decode_frame(hands.frame()), now, now))

        core.session.operator_changed(True)
        send()
        core.session.engage()
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            hands.set_right(hands.right_wrist + [0.0005, 0.0, 0.0])
            send()
            time.sleep(1 / 90)
        misses = core.telemetry.detail()["control"]["recent_misses"]  # type: ignore[index]
    finally:
        core.stop()
    assert len(misses) >= 8, misses
    by_command = [m for m in misses if m["stage"] == "command"]
    assert len(by_command) >= 0.8 * len(misses), misses
    for m in by_command:
        assert command_s * 1e3 - 0.5 <= m["stage_ms"] <= m["gap_ms"], m
