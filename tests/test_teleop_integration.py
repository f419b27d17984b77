"""End to end: a real server on a free port, a scripted operator streaming at 90 Hz over /ws."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from tests.conftest import RunningServer
from tests.setup_helpers import ee, wait_for
from tests.tools.client import HandStreamer

FORWARD = np.array([0.0, 0.0, -0.10])  # WebXR −Z: the operator's forward (head yaw 0)
LEFT = np.array([-0.10, 0.0, 0.0])
UP = np.array([0.0, 0.10, 0.0])


def gripper(server: RunningServer) -> float:
    return float(server.status()["robot"]["grippers"]["right"])


def settle() -> None:
    time.sleep(0.8)


@pytest.fixture
def operator(server: RunningServer) -> Iterator[HandStreamer]:
    server.post("/api/estop/clear")
    server.post("/api/sim/reset")
    server.post("/api/teleop/scale", {"scale": 1.0})
    streamer = HandStreamer(server.ws_url).start()
    assert wait_for(lambda: server.status()["teleop"]["operator_connected"])
    yield streamer
    streamer.stop()
    server.post("/api/teleop/pause")


def engage(server: RunningServer) -> None:
    r = server.post("/api/teleop/engage")
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "engaged"


@pytest.mark.parametrize(
    ("hand_delta", "robot_axis"), [(FORWARD, 0), (LEFT, 1), (UP, 2)], ids=["forward", "left", "up"]
)
def test_hand_motion_moves_end_effector_along_robot_axis(
    server: RunningServer, operator: HandStreamer, hand_delta: np.ndarray, robot_axis: int
) -> None:
    engage(server)
    time.sleep(0.3)
    p0 = ee(server)
    operator.move_right(operator.right_wrist + hand_delta - operator.right_wrist, 1.0)
    settle()
    moved = ee(server) - p0
    expected = np.zeros(3)
    expected[robot_axis] = 0.10
    assert np.allclose(moved, expected, atol=0.01), f"moved {moved}, expected {expected}"


def test_pause_holds_end_effector_still_and_resume_continues(
    server: RunningServer, operator: HandStreamer
) -> None:
    engage(server)
    time.sleep(0.3)
    operator.move_right(FORWARD * 0.5, 0.6)
    settle()
    p_paused = ee(server)
    assert server.post("/api/teleop/pause").json()["state"] == "paused"
    operator.move_right(FORWARD, 1.0)  # moves while paused: ignored
    operator.move_right(UP, 0.5)
    settle()
    assert np.linalg.norm(ee(server) - p_paused) < 0.002
    engage(server)  # re-anchors here: the robot continues from where it is, no jump
    time.sleep(0.3)
    assert np.linalg.norm(ee(server) - p_paused) < 0.002
    operator.move_right(FORWARD * 0.5, 0.6)
    settle()
    moved = ee(server) - p_paused
    assert np.allclose(moved, [0.05, 0.0, 0.0], atol=0.01), moved


def test_precision_scale_shrinks_motion(server: RunningServer, operator: HandStreamer) -> None:
    assert server.post("/api/teleop/scale", {"scale": 0.3}).status_code == 200
    engage(server)
    time.sleep(0.3)
    p0 = ee(server)
    operator.move_right(FORWARD, 1.0)
    settle()
    moved = ee(server) - p0
    assert abs(moved[0] - 0.03) < 0.005, moved
    assert np.linalg.norm(moved[1:]) < 0.005, moved


def test_pinch_closes_gripper_and_release_opens_it(
    server: RunningServer, operator: HandStreamer
) -> None:
    engage(server)
    time.sleep(0.3)
    assert gripper(server) < 0.1
    operator.set_right(pinch=1.0)
    assert wait_for(lambda: gripper(server) > 0.8), gripper(server)
    operator.set_right(pinch=0.0)
    assert wait_for(lambda: gripper(server) < 0.2), gripper(server)


def test_lost_hand_pauses_and_robot_holds(server: RunningServer, operator: HandStreamer) -> None:
    engage(server)
    time.sleep(0.3)
    operator.set_right(tracked=False)
    assert wait_for(lambda: server.status()["teleop"]["state"] == "paused", timeout=1.0)
    assert "tracking lost" in server.status()["teleop"]["reason"]
    p = ee(server)
    operator.set_right(tracked=True)
    operator.move_right(FORWARD, 0.5)
    settle()
    assert np.linalg.norm(ee(server) - p) < 0.002


def test_a_leaping_wrist_is_held_counted_and_does_not_move_the_arm(
    server: RunningServer, operator: HandStreamer
) -> None:
    engage(server)
    time.sleep(0.3)
    jumps0 = server.status()["control"]["wrist_jumps"]
    p = ee(server)
    operator.set_right(operator.right_wrist + 3 * FORWARD)  # 30 cm in one frame: a glitch
    settle()
    status = server.status()
    assert status["control"]["wrist_jumps"] == jumps0 + 1
    assert status["teleop"]["state"] == "engaged"  # held, re-anchored where it settled
    assert np.linalg.norm(ee(server) - p) < 0.005  # the arm did not follow the leap
    operator.move_right(FORWARD, 0.5)  # and drives on from there
    settle()
    assert np.linalg.norm(ee(server) - p) == pytest.approx(0.10, abs=0.015)


def test_disconnect_pauses(server: RunningServer, operator: HandStreamer) -> None:
    engage(server)
    time.sleep(0.2)
    operator.stop()
    assert wait_for(lambda: server.status()["teleop"]["state"] == "paused", timeout=2.0)
    status = server.status()
    assert status["teleop"]["operator_connected"] is False


def test_status_reports_input_rate_and_pipeline_latency(
    server: RunningServer, operator: HandStreamer
) -> None:
    engage(server)
    time.sleep(1.5)
    status = server.status()
    assert 70.0 <= status["input"]["rate_hz"] <= 100.0, status["input"]
    assert status["teleop"]["precision_scale"] == 0.3  # --precision-scale, for the HUD toggle
    lat = status["latency_ms"]
    assert 0.0 < lat["pipeline_p50"] <= lat["pipeline_p99"] < 50.0, lat


def test_every_teleop_reply_says_what_its_call_did(
    server: RunningServer, operator: HandStreamer
) -> None:
    """Each reply's `reason` describes the call it answers, not the state an earlier one left."""

    def reply(path: str, body: object | None = None) -> tuple[str, str]:
        r = server.post(path, body)
        assert r.status_code == 200, r.text
        return r.json()["state"], r.json()["reason"]

    calls: list[tuple[str, object | None, str, str]] = [
        ("/api/estop", None, "estopped", "e-stopped (e-stop from the REST API)"),
        ("/api/estop", {"reason": "gripper slipped"}, "estopped", "e-stopped (gripper slipped)"),
        ("/api/estop/clear", None, "idle", "e-stop cleared"),
        ("/api/estop/clear", None, "idle", "clear e-stop: nothing to do, the session is idle"),
        ("/api/sim/reset", None, "idle", "simulation reset: robot and objects are home"),
        ("/api/teleop/scale", {"scale": 0.3}, "idle", "scale set to 0.3"),
        ("/api/teleop/pause", None, "idle", "pause: nothing to do, the session is idle"),
        ("/api/teleop/engage", None, "engaged", "engaged: the robot follows"),
        ("/api/teleop/engage", None, "engaged", "already engaged"),
        ("/api/teleop/scale", {"scale": 1.0}, "engaged", "scale set to 1 (re-anchored)"),
        ("/api/teleop/pause", None, "paused", "paused: the robot holds"),
        ("/api/teleop/engage", None, "engaged", "engaged: the robot follows"),
        ("/api/sim/reset", None, "paused", "simulation reset: robot and objects are home, paused"),
        ("/api/robot/recover", {"confirm": True}, "paused", "recovered: engage to move"),
        ("/api/robot/home", {"confirm": True}, "paused", "moving home"),
    ]
    for path, body, state, said in calls:
        got_state, reason = reply(path, body)
        assert (got_state, reason.startswith(said)) == (state, True), (path, body, reason)
