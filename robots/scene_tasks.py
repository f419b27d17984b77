"""Named tasks with success checks for our own MuJoCo scenes (LIBERO's come from the benchmark).

A check reads the simulation's `data` (after `mj_step`, positions and velocities are current) and
says whether the task is done; `MujocoSim` runs it after every physics chunk and reports it in
`RobotState.task` (latched per episode: a reset starts a new one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

Check = Callable[[mujoco.MjModel, mujoco.MjData], bool]


@dataclass(frozen=True)
class SceneTask:
    name: str  # "panda/cube_in_bowl"
    language: str  # the instruction, the dataset's task
    check: Check
    objects: tuple[str, ...] = ()  # bodies whose poses `RobotState.task.objects` reports


def cube_in_bowl(
    cube: str = "cube", bowl: str = "bowl", radius: float = 0.06, max_height: float = 0.06
) -> Check:
    """The cube rests inside the bowl: centre within `radius` of the bowl's axis, at most
    `max_height` above its base, and (nearly) still — so a cube carried over it does not count."""

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        c, b = model.body(cube).id, model.body(bowl).id
        d = data.xpos[c] - data.xpos[b]
        if float(np.hypot(d[0], d[1])) > radius or not 0.0 < float(d[2]) < max_height:
            return False
        dof = int(model.jnt_dofadr[model.body_jntadr[c]])
        return float(np.linalg.norm(data.qvel[dof : dof + 3])) < 0.05

    return check
