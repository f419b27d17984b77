"""Success checks of our own scenes (robots/scene_tasks.py), read through `RobotState.task`."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
import pyarrow.parquet as pq

from robots.registry import get_setup
from robots.spec import RobotCommand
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
        # (the commit runs after the recording stopped)
        assert wait_for(lambda: server.get("/api/episodes").json()["episodes"], timeout=5)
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


def test_allegro_cube_flipped_by_a_push_counts_a_nudge_does_not() -> None:
    """Sim-level scripted motion: a short torque about x rolls the 6 cm cube over (physics);
    a weaker one only rocks it, and a cube held up tilted is not flipped."""
    make_sim = get_setup("allegro").make_sim
    assert make_sim is not None

    def push(torque: float) -> tuple[bool, float]:
        sim = make_sim()
        m, d = sim.model, sim.data
        c = m.body("cube").id
        sim.step(200)
        with sim._lock:
            d.xfrc_applied[c, 3] = torque
        for _ in range(10):  # 0.1 s
            sim.step(5)
        with sim._lock:
            d.xfrc_applied[c, :] = 0.0
        for _ in range(100):  # 2 s to settle
            sim.step(10)
        task = sim.state().task
        assert task is not None and task.name == "allegro/cube_flipped"
        return task.success, float(d.xmat[c][8])

    flipped, up = push(0.03)
    assert flipped and up < 0.5, up
    flipped, up = push(0.02)
    assert not flipped and up > 0.99, up
    sim = make_sim()
    m, d = sim.model, sim.data
    cube = int(m.jnt_qposadr[m.body("cube").jntadr[0]])
    with sim._lock:  # on its side, but 10 cm up: not resting on another face
        d.qpos[cube + 2] += 0.1
        d.qpos[cube + 3 : cube + 7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
        mujoco.mj_forward(m, d)
    assert sim.state().task is not None and not sim.state().task.success  # type: ignore[union-attr]


def test_xarm_bimanual_handover_needs_left_then_right() -> None:
    """Sim-level: each gripper closes on the cube and holds it up by friction (physics); the cube
    goes from one gripper to the other by placement (no arm motion). Left then right succeeds;
    right then left does not; a reset starts a new, unsolved episode."""
    setup = get_setup("xarm7-bimanual")
    assert setup.make_sim is not None
    home = {a.name: np.array(a.home_q) for a in setup.spec.arms}

    def run(order: tuple[str, str]) -> list[bool]:
        sim = setup.make_sim()  # type: ignore[misc]
        m, d = sim.model, sim.data
        jnt = m.body("cube").jntadr[0]
        adr, dof = int(m.jnt_qposadr[jnt]), int(m.jnt_dofadr[jnt])
        sim.command(RobotCommand(arm_q=home, grippers={"left": 0.0, "right": 0.0}))
        sim.step(100)
        out = []
        for side in order:
            fingers = [d.xpos[m.body(f"{side}/{f}_finger").id] for f in ("left", "right")]
            at = (fingers[0] + fingers[1]) / 2 + [0.0, 0.0, -0.05]  # between the pads
            sim.command(RobotCommand(arm_q=home, grippers={s: float(s == side) for s in home}))
            for _ in range(60):  # held there while the gripper closes
                with sim._lock:
                    d.qpos[adr : adr + 3] = at
                    d.qpos[adr + 3 : adr + 7] = [1.0, 0.0, 0.0, 0.0]
                    d.qvel[dof : dof + 6] = 0.0
                sim.step(10)
            for _ in range(50):  # let go: the gripper alone holds it
                sim.step(10)
            assert d.xpos[m.body("cube").id][2] > at[2] - 0.02, "the gripper dropped the cube"
            task = sim.state().task
            assert task is not None
            out.append(task.success)
        sim.reset()
        task = sim.state().task
        assert task is not None and not task.success
        return out

    assert run(("left", "right")) == [False, True]
    assert run(("right", "left")) == [False, False]
