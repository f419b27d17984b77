"""The `libero` setup: a LIBERO benchmark task (robosuite Panda, OSC_POSE) in a worker process.

Nothing here imports LIBERO: it runs in `.venv-libero` (mujoco < 4), driven over wire.py.
docs/libero.md describes the setup, the mapping, the worker protocol and the data.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco

from robots.spec import ArmSpec, RobotSpec

__all__ = ["HOME_Q", "JOINTS", "SPEC", "make_robot"]

JOINTS = tuple(f"robot0_joint{i}" for i in range(1, 8))
# robosuite's Panda init_qpos (LIBERO's init states start near it); homing is `reset`.
HOME_Q = (0.0, -0.161, 0.0, -2.443, 0.0, 2.227, 0.785)


def _no_kinematic_model() -> mujoco.MjModel:
    raise RuntimeError(
        "the libero setup has no kinematic model: the worker's OSC_POSE controller does the "
        "inverse kinematics (mapping 'cartesian'); its scene is `robot.sim.model`"
    )


SPEC = RobotSpec(
    setup="libero",
    description="a LIBERO benchmark task: robosuite Panda under OSC_POSE in its own process",
    arms=(
        ArmSpec(
            name="right",
            joint_names=JOINTS,
            ee_site="gripper0_grip_site",
            home_q=HOME_Q,
            gripper="right",
            hand="right",
        ),
    ),
    control_rate_hz=20.0,
    kinematic_model=_no_kinematic_model,
    # World frame of LIBERO's scenes (robot base near x = −0.66, table top at z ≈ 0.90).
    workspace_min=(-0.45, -0.45, 0.90),
    workspace_max=(0.30, 0.45, 1.45),
    cameras=("scene", "wrist"),  # LIBERO's agentview and robot0_eye_in_hand
    mapping="cartesian",
    task_success=True,
    dataset_layout="libero",
    notes="the clutched hand mapping gives pose targets; the worker turns them into OSC deltas",
)


def chosen_task(options: Mapping[str, Any]) -> Any:
    """The LiberoTask `--task` names (or its older spelling `--libero-task`; `--task` wins),
    else the default; raises UnknownTask."""
    from robots.libero.tasks import DEFAULT_TASK, resolve_task

    return resolve_task(str(options.get("task") or options.get("libero_task") or DEFAULT_TASK))


def make_robot(options: Mapping[str, Any]) -> Any:
    """The LIBERO robot for `--task` (the worker is launched now: its model is needed early)."""
    from robots.base import RobotUnavailable
    from robots.libero.driver import LiberoRobot
    from robots.libero.tasks import UnknownTask

    try:
        task = chosen_task(options)
    except UnknownTask as exc:
        raise RobotUnavailable(str(exc)) from None
    return LiberoRobot(SPEC, task, seed=int(options.get("seed", 0) or 0))
