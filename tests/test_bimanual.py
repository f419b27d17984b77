"""`xarm7-bimanual`: each hand drives its own arm; crossing hands never make the arms collide."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import mujoco
import numpy as np
import pytest

from robots import xarm_bimanual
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
    srv = start_server(
        tmp_path_factory.mktemp("bimanual"), "--robot", "xarm7-bimanual", *LOADED_MACHINE
    )
    yield srv
    stop_server(srv)


class ArmDistance:
    """Smallest distance [m] between any collision geoms of the two arms at a joint vector."""

    def __init__(self) -> None:
        self.model = xarm_bimanual.kinematic_model()
        self.data = mujoco.MjData(self.model)
        m = self.model

        def geoms(side: str) -> list[int]:
            return [
                g
                for g in range(m.ngeom)
                if m.body(m.geom_bodyid[g]).name.startswith(f"{side}/")
                and (m.geom_contype[g] or m.geom_conaffinity[g])
                and not m.body(m.geom_bodyid[g]).name.endswith(("link_base", "link1"))
                and xarm_bimanual.GRIPPER_PROXY not in m.geom(g).name
            ]

        self.pairs = [(a, b) for a in geoms("left") for b in geoms("right")]
        self.arms = xarm_bimanual.SPEC.arms

    def __call__(self, joints: dict[str, float]) -> float:
        for arm in self.arms:
            for j in arm.joint_names:
                self.data.qpos[self.model.joint(j).qposadr[0]] = joints[j]
        mujoco.mj_kinematics(self.model, self.data)
        fromto = np.zeros(6)
        d = [
            mujoco.mj_geomDistance(self.model, self.data, a, b, 0.5, fromto) for a, b in self.pairs
        ]
        a, b = self.pairs[int(np.argmin(d))]
        m = self.model
        self.closest = (m.body(m.geom_bodyid[a]).name, m.body(m.geom_bodyid[b]).name)
        return float(min(d))


def test_each_hand_moves_its_own_arm(server: RunningServer) -> None:
    op = start_operator(server, left=True)
    try:
        engage(server)
        l0, r0 = ee(server, "left"), ee(server, "right")
        op.move_both(UP * 0.0, FORWARD * 0.08, 0.8)  # left hand forward, right hand still
        time.sleep(0.8)
        assert np.allclose(ee(server, "left") - l0, [0.08, 0.0, 0.0], atol=0.015)
        assert np.linalg.norm(ee(server, "right") - r0) < 0.005
        l1 = ee(server, "left")
        op.move_both(UP * 0.08, LEFT * 0.0, 0.8)  # right hand up
        time.sleep(0.8)
        assert np.allclose(ee(server, "right") - r0, [0.0, 0.0, 0.08], atol=0.015)
        assert np.linalg.norm(ee(server, "left") - l1) < 0.005
    finally:
        op.stop()


def test_pinch_closes_that_sides_gripper(server: RunningServer) -> None:
    op = start_operator(server, left=True)
    try:
        engage(server)
        op.set_left(pinch=1.0)
        grippers = lambda: server.status()["robot"]["grippers"]  # noqa: E731
        assert wait_for(lambda: grippers()["left"] > 0.8), grippers()
        assert grippers()["right"] < 0.2
    finally:
        op.stop()


def test_crossing_hands_never_make_the_arms_collide(server: RunningServer) -> None:
    distance = ArmDistance()
    op = start_operator(server, left=True)
    samples: list[float] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            samples.append(distance(q(server)))
            time.sleep(0.03)

    try:
        engage(server)
        l0, r0 = ee(server, "left"), ee(server, "right")
        watcher = threading.Thread(target=watch)
        watcher.start()
        # Each hand sweeps 0.6 m across the midline (their straight-line targets meet head on).
        op.move_both(LEFT * 0.6, -LEFT * 0.6, 2.0)  # right hand to the left, left to the right
        time.sleep(0.8)
        op.move_both(-LEFT * 0.6, LEFT * 0.6, 2.0)
        time.sleep(0.5)
        stop.set()
        watcher.join()
        status = server.status()
        assert status["teleop"]["state"] == "engaged", status["teleop"]
        assert min(samples) > 0.0, (min(samples), distance.closest)
        assert len(samples) > 50
        # The arms did move towards each other (this is not a vacuous pass) and came back.
        assert min(samples) < 0.1, min(samples)
        # Back on their own sides (the detour around each other may leave a few cm elsewhere).
        assert wait_for(lambda: abs(ee(server, "left")[1] - l0[1]) < 0.03, timeout=3.0)
        assert wait_for(lambda: abs(ee(server, "right")[1] - r0[1]) < 0.03, timeout=3.0)
    finally:
        stop.set()
        op.stop()
