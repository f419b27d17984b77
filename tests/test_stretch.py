"""`stretch`: the paper's mapping — forward → arm, up → lift, lateral → base, wrist → wrist, pinch."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from retarget.transforms import quat_from_axis_angle
from tests.conftest import RunningServer, start_server, stop_server
from tests.setup_helpers import (
    FORWARD,
    LEFT,
    LOADED_MACHINE,
    UP,
    ee,
    engage,
    q,
    start_operator,
    wait_for,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(tmp_path_factory.mktemp("stretch"), "--robot", "stretch", *LOADED_MACHINE)
    yield srv
    stop_server(srv)


@pytest.mark.parametrize(
    ("hand_delta", "coordinate"),
    [(FORWARD, "extend"), (UP, "joint_lift"), (LEFT, "base_translate")],
    ids=["forward-extends-arm", "up-lifts", "left-drives-base"],
)
def test_hand_translation_drives_one_stretch_joint(
    server: RunningServer, hand_delta: np.ndarray, coordinate: str
) -> None:
    op = start_operator(server)
    try:
        engage(server)
        q0, p0 = q(server), ee(server)
        op.move_right(hand_delta * 0.08, 0.8)
        time.sleep(1.5)
        q1 = q(server)
        assert abs(q1[coordinate] - q0[coordinate] - 0.08) < 0.015, (coordinate, q0, q1)
        others = [k for k in ("extend", "joint_lift", "base_translate") if k != coordinate]
        assert all(abs(q1[k] - q0[k]) < 0.01 for k in others), (q0, q1)
        moved = ee(server) - p0
        assert 0.065 < np.linalg.norm(moved) < 0.095, moved  # the gripper moved the same 8 cm
    finally:
        op.stop()


def test_wrist_rotation_turns_the_wrist_and_pinch_closes_the_gripper(server: RunningServer) -> None:
    op = start_operator(server)
    try:
        engage(server)
        q0 = q(server)
        op.set_right(wxyz=quat_from_axis_angle([0.0, 1.0, 0.0], 0.4))  # yaw left about up
        time.sleep(1.5)
        q1 = q(server)
        assert abs(abs(q1["joint_wrist_yaw"] - q0["joint_wrist_yaw"]) - 0.4) < 0.08, (q0, q1)
        assert abs(q1["joint_wrist_roll"] - q0["joint_wrist_roll"]) < 0.05
        op.set_right(pinch=1.0)
        grip = lambda: server.status()["robot"]["grippers"]["right"]  # noqa: E731
        assert wait_for(lambda: grip() > 0.7, timeout=4.0), grip()
    finally:
        op.stop()
