"""Success checks of our own scenes (robots/scene_tasks.py), read through `RobotState.task`."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from robots.registry import get_setup
from server.recording.check import check_dataset, list_episodes
from server.recording.layout import EPISODES_PATH
from tests.conftest import RunningServer, start_server
from tests.setup_helpers import (
    FORWARD,
    LEFT,
    LOADED_MACHINE,
    UP,
    engage,
    ramp,
    start_operator,
    wait_for,
)


def test_panda_cube_in_the_bowl_succeeds_only_when_it_rests_inside() -> None:
    make_sim = get_setup("panda").make_sim
    assert make_sim is not None
    sim = make_sim()  # not started: the test steps it
    task = sim.state().task
    assert task is not None and task.language == "put the cube in the bowl"
    assert not task.success and task.episode == 1
    m, d = sim.model, sim.data
    cube = int(m.jnt_qposadr[m.body("cube").jntadr[0]])
    bowl = d.xpos[m.body("bowl").id].copy()
    with sim._lock:  # held above the bowl, 20 cm up: not in it
        d.qpos[cube : cube + 3] = bowl + [0.0, 0.0, 0.2]
    sim.step(50)
    assert sim.state().task is not None and not sim.state().task.success  # type: ignore[union-attr]
    with sim._lock:  # dropped into the bowl: it falls, settles, and counts
        d.qpos[cube : cube + 3] = bowl + [0.0, 0.0, 0.06]
        d.qvel[:] = 0.0
    for _ in range(200):
        sim.step(2)
    task = sim.state().task
    assert task is not None and task.success and task.success_step > 0
    np.testing.assert_allclose(task.objects["cube"].position[:2], bowl[:2], atol=0.03)
    sim.reset()  # a new episode: not solved
    task = sim.state().task
    assert task is not None and not task.success and task.episode == 2


def test_scripted_operator_puts_the_cube_in_the_bowl(tmp_path: Path) -> None:
    """Pick and place over /ws, path planned from the object poses in the status."""
    server = start_server(tmp_path, *LOADED_MACHINE)
    streamer = start_operator(server)
    try:
        objects = server.status()["robot"]["task"]["objects"]
        cube, bowl = np.array(objects["cube"]), np.array(objects["bowl"])
        assert (
            server.post("/api/recording/start", {"task": "put the cube in the bowl"}).status_code
            == 200
        )
        engage(server)
        at = _ee(server)

        def go(goal: np.ndarray, speed: float = 0.15) -> None:
            nonlocal at
            streamer.move_right(_xr(goal - at), duration_s=float(np.linalg.norm(goal - at)) / speed)
            at = goal
            assert wait_for(lambda: np.linalg.norm(_ee(server) - goal) < 0.015, timeout=5), (
                f"at {_ee(server)}, wanted {goal}"
            )

        go(np.array([cube[0], cube[1], cube[2] + 0.12]))
        go(np.array([cube[0], cube[1], cube[2] + 0.01]), speed=0.08)
        ramp(streamer, 0.5, pinch=1.0)  # close on the cube
        time.sleep(0.5)
        go(np.array([cube[0], cube[1], cube[2] + 0.15]), speed=0.08)
        go(np.array([bowl[0], bowl[1], cube[2] + 0.15]))
        go(np.array([bowl[0], bowl[1], bowl[2] + 0.09]), speed=0.08)
        ramp(streamer, 0.3, pinch=0.0)  # let go
        assert wait_for(lambda: server.status()["robot"]["task"]["success"], timeout=5), (
            server.status()["robot"]["task"]
        )
        assert wait_for(lambda: not server.status()["recording"]["active"], timeout=5)
        episodes = server.get("/api/episodes").json()["episodes"]
        assert [e["success"] for e in episodes] == [True], episodes
    finally:
        streamer.stop()
        server.stop()
    dataset = tmp_path / "dataset"  # the episode ended itself on success, kept
    assert wait_for(lambda: check_dataset(dataset) == [], timeout=5), check_dataset(dataset)
    success = pq.read_table(next((dataset / "data").rglob("*.parquet")))["next.success"].to_pylist()
    assert success[0] is False and success[-1] is True
    # The episode's success is stored with it in meta/episodes (and listed).
    assert pq.read_table(dataset / EPISODES_PATH)["success"].to_pylist() == [True]
    assert [e["success"] for e in list_episodes(dataset)] == [True]


def _xr(delta_base: np.ndarray) -> np.ndarray:
    return delta_base[0] * FORWARD + delta_base[1] * LEFT + delta_base[2] * UP


def _ee(server: RunningServer) -> np.ndarray:
    return np.array(server.status()["robot"]["end_effectors"]["right"]["position"])
