"""Success checks of our own scenes (robots/scene_tasks.py), read through `RobotState.task`."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from robots import allegro
from robots.registry import UnknownTask, get_setup
from robots.spec import RobotCommand
from tests.conftest import RunningServer, start_server
from tests.setup_helpers import (
    SCRIPTED,
    check_success_episode,
    control_state,
    engage,
    mover,
    ramp,
    start_operator,
    start_recording,
    wait_for,
    wait_success_and_commit,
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


# The scripted operators of panda/cube_in_bowl and allegro/cube_flipped (over /ws, from seeded
# starts) are the package's demonstrators: tests/test_demos.py runs them. The peg's is here
# (its seeded demonstrator is not finished, docs/policy.md).


# The pinch of the synthetic hand as the dexterous retargeter gives it on the floating Allegro,
# the operator's wrist rolled 90° (thumb side down, palm facing right): measured over /ws,
# relative to the palm site. Pinch 0.5 pre-shapes (thumb tip at (0.109, -0.015, -0.044), index
# tip at (0.198, -0.036, -0.060), 9.3 cm apart); closing, the index comes to the thumb (0.8:
# 2.4 cm apart around (0.112, -0.034, -0.046)), then the pair moves on, together, to where the
# operator's scaled pinch point is (≥ 0.85: 0.7 cm apart around (0.08, -0.11, -0.053)), 8 cm
# towards the palm side: the pinch drags the peg 9–10 cm along the table before it lifts it.
# The peg goes 2.6 cm in front of the thumb tip, 2 cm to the palm side of it, its middle 4.5 cm
# below the palm site (the thumb pad level with it, the index pad 1.5 cm below).
PEG_FROM_PALM = np.array([0.135, -0.035, -0.045])


def test_scripted_operator_pinches_the_peg_and_lifts_it(tmp_path: Path) -> None:
    """allegro/peg_lift over /ws: the operator rolls the wrist, pre-shapes a thumb–index pinch
    around the peg (path from `robot.task.objects`), pinches (the dexterous retargeter drives
    thumb and index; the peg slides along the smooth table with the closing pinch instead of
    tipping over) and lifts; the server reports success and the episode is kept.

    The scripted grasp succeeds in ~9 of 10 runs (33 of 37 measured; a failure lifts the peg
    with a third contact, so no success): the test gives it two attempts, each on a fresh
    server, so it fails when the grasp is broken, not one run in ten (docs/robots.md)."""
    try:
        _peg_attempt(tmp_path / "first")
    except AssertionError as first:
        print(f"peg_lift: first attempt failed, one more: {first}")
        _peg_attempt(tmp_path / "second")


def _peg_attempt(tmp_path: Path) -> None:
    tmp_path.mkdir()
    server = start_server(tmp_path, "--robot", "allegro", "--task", "allegro/peg_lift", *SCRIPTED)
    streamer = start_operator(server)
    try:
        task = server.status()["robot"]["task"]
        assert task["name"] == "allegro/peg_lift" and not task["success"], task
        peg = np.array(task["objects"]["peg"])
        start_recording(server, "pinch the peg and lift it")
        time.sleep(1.1)  # the first second of tracking measures the operator's hand
        engage(server)
        for i in range(1, 46):  # roll the wrist over 0.5 s
            a = (np.pi / 2) * i / 45
            streamer.set_right(wxyz=(np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)))
            time.sleep(1 / 90)
        ramp(streamer, 0.4, pinch=0.5)
        assert wait_for(
            lambda: np.allclose(_ee_wxyz(server), [0.707, 0.0, -0.707, 0.0], atol=0.02)
        ), (_ee_wxyz(server), control_state(server))
        go = mover(server, streamer, tolerance=0.006)
        palm = peg - PEG_FROM_PALM
        go(palm + [0.0, 0.0, 0.08])
        go(palm, speed=0.08)
        assert not server.status()["robot"]["task"]["success"]
        ramp(streamer, 0.6, pinch=1.0)
        time.sleep(0.5)
        go(palm + [0.0, 0.0, 0.1], speed=0.1)
        # Up with the hand (9 cm of its 10 in the runs measured; a peg tipped over lies 1.8 cm
        # lower on the table).
        lifted = np.array(server.status()["robot"]["task"]["objects"]["peg"])
        assert lifted[2] > peg[2] + 0.06, (lifted, peg)
        wait_success_and_commit(server)
    finally:
        streamer.stop()
        server.stop()
    check_success_episode(tmp_path / "dataset")


def _ee_wxyz(server: RunningServer, arm: str = "right") -> np.ndarray:
    return np.array(server.status()["robot"]["end_effectors"][arm]["wxyz"])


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


def test_allegro_peg_lift_is_a_task_to_choose_and_needs_a_pinch() -> None:
    """`--task` picks by name, short name or language; the default stays the flip. Sim-level:
    the peg standing, or 10 cm up touched by nothing, is not pinched up."""
    setup = get_setup("allegro")
    assert [t.name for t in setup.tasks] == ["allegro/cube_flipped", "allegro/peg_lift"]
    assert setup.task("") is setup.tasks[0]
    for text in ("allegro/peg_lift", "peg_lift", "Pinch the peg  and lift it"):
        assert setup.task(text) is setup.tasks[1], text
    with pytest.raises(UnknownTask, match="allegro/cube_flipped, allegro/peg_lift"):
        setup.task("allegro/juggle")
    sim = setup.sim_for("peg_lift")
    task = sim.state().task
    assert task is not None and task.name == "allegro/peg_lift"
    assert task.language == "pinch the peg and lift it" and set(task.objects) == {"peg", "cube"}
    sim.step(100)
    standing = sim.state().task
    assert standing is not None and not standing.success
    # What touches each object is in the state (and the status): the peg stands on the table.
    assert standing.touching["peg"] == ("table",), standing.touching
    m, d = sim.model, sim.data
    peg = int(m.jnt_qposadr[m.body("peg").jntadr[0]])
    with sim._lock:  # 10 cm up, in the air: up, but not held
        d.qpos[peg + 2] += 0.1
        mujoco.mj_forward(m, d)
    sim.step(1)
    up = sim.state().task
    assert d.xpos[m.body("peg").id][2] > 0.3 and up is not None and not up.success
    assert up.touching["peg"] == ()


def test_allegro_peg_slides_on_the_smooth_table_and_keeps_its_grip() -> None:
    """Sim-level: the peg–table contact has the scene's low friction (an explicit pair), the
    peg's own friction (its grip on the fingers) is unchanged; pushed at its middle, the peg
    slides upright instead of tipping over (the closing pinch drags it like this)."""
    sim = get_setup("allegro").sim_for("peg_lift")
    m, d = sim.model, sim.data
    peg_geom, table = m.geom("peg").id, m.geom("table").id
    pairs = [k for k in range(m.npair) if {m.pair_geom1[k], m.pair_geom2[k]} == {peg_geom, table}]
    assert len(pairs) == 1 and m.pair_friction[pairs[0], 0] == allegro.PEG_TABLE_FRICTION
    assert m.geom_friction[peg_geom, 0] == 1.5
    b = m.body("peg").id
    sim.step(200)
    start = d.xpos[b].copy()
    with sim._lock:  # 0.08 N towards the table's middle at the peg's centre, 0.2 s (at the
        # first friction, 1.5, the same push tipped it over: 0.08 × 0.03 > 0.196 N × 0.012 m)
        d.xfrc_applied[b, 0] = -0.08
    for _ in range(20):
        sim.step(5)
    with sim._lock:
        d.xfrc_applied[b, :] = 0.0
    for _ in range(50):  # 1 s to stop
        sim.step(10)
    moved = d.xpos[b] - start
    assert moved[0] < -0.02 and abs(moved[2]) < 0.002, moved  # slid, at its standing height
    assert d.xmat[b][8] > 0.99, d.xmat[b]  # upright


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
