"""Every setup's server starts, lists its shape, and follows a scripted operator (hands: fingers)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from tests.conftest import RunningServer, start_server, stop_server
from tests.setup_helpers import (
    FORWARD,
    LEFT,
    LOADED_MACHINE,
    UP,
    ee,
    engage,
    ramp,
    start_operator,
    tips,
    wait_for,
)

HAND_SETUPS = ["franka-allegro", "allegro", "kinova-allegro", "xarm7-leap"]


@pytest.fixture(scope="module", params=HAND_SETUPS)
def hand_server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[RunningServer]:
    srv = start_server(
        tmp_path_factory.mktemp(request.param), "--robot", request.param, *LOADED_MACHINE
    )
    yield srv
    stop_server(srv)


def _closure(tip_positions: dict[str, np.ndarray], palm: np.ndarray) -> float:
    """Mean fingertip (index…ring) distance to the palm site [m]."""
    return float(
        np.mean([np.linalg.norm(tip_positions[f] - palm) for f in ("index", "middle", "ring")])
    )


def test_status_reports_hand_joints_and_fingertips(hand_server: RunningServer) -> None:
    robot = hand_server.status()["robot"]
    assert len(robot["joint_names"]) in (22, 23)  # 6 or 7 arm/wrist joints + 16 Allegro joints
    assert set(robot["fingertips"]["right"]) == {"thumb", "index", "middle", "ring"}
    assert set(robot["end_effectors"]) == {"right"}


def test_wrist_motion_moves_the_hand_along_robot_axes(hand_server: RunningServer) -> None:
    op = start_operator(hand_server)
    try:
        engage(hand_server)
        for delta, axis in ((FORWARD, 0), (LEFT, 1), (UP, 2)):
            p0 = ee(hand_server)
            op.move_right(delta * 0.08, 0.8)
            time.sleep(0.8)
            moved = ee(hand_server) - p0
            expected = np.zeros(3)
            expected[axis] = 0.08
            assert np.allclose(moved, expected, atol=0.015), (delta, moved)
    finally:
        op.stop()


def test_curling_fingers_closes_the_robot_hand(hand_server: RunningServer) -> None:
    op = start_operator(hand_server)
    try:
        time.sleep(1.1)  # the first second of tracking measures the hand size
        engage(hand_server)
        time.sleep(0.5)
        palm = ee(hand_server)
        open_d = _closure(tips(hand_server), palm)
        ramp(op, 0.8, curl=1.0)
        closure = lambda: _closure(tips(hand_server), ee(hand_server))  # noqa: E731
        wait_for(lambda: closure() < open_d - 0.04, timeout=4.0)  # slower on a loaded machine
        closed_d = closure()
        assert closed_d < open_d - 0.04, (open_d, closed_d, hand_server.status()["teleop"])
        ramp(op, 0.8, curl=0.0)
        assert wait_for(lambda: closure() > closed_d + 0.03, timeout=4.0), closure()
    finally:
        op.stop()


def test_thumb_index_pinch_brings_robot_tips_together(hand_server: RunningServer) -> None:
    op = start_operator(hand_server)
    try:
        time.sleep(1.1)
        engage(hand_server)
        t = tips(hand_server)
        assert np.linalg.norm(t["thumb"] - t["index"]) > 0.04
        ramp(op, 0.8, pinch=1.0)

        def gap() -> float:
            t = tips(hand_server)
            return float(np.linalg.norm(t["thumb"] - t["index"]))

        # Tip sites, not surfaces: with the pads touching (collision gap 0–2 mm, asserted on the
        # kinematics in test_dexterous.py) the Allegro's tip sites stay 15.0–15.2 mm apart in
        # the simulation, since the retargeter no longer drives the pads into each other.
        assert wait_for(lambda: gap() < 0.016, timeout=4.0), gap()
    finally:
        op.stop()
