"""Success checks of our own scenes (robots/scene_tasks.py), read through `RobotState.task`."""

from __future__ import annotations

import numpy as np

from robots.registry import get_setup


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
