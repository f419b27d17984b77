"""Small, import-light types that describe a robot setup (shared with `retarget/`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ArmSpec:
    """One arm: its joints, end-effector frame and gripper."""

    name: str  # "right" for a single arm; "left"/"right" for two
    joint_names: tuple[str, ...]
    ee_site: str  # site in both the scene and the kinematic model
    home_q: tuple[float, ...]
    gripper: str | None = None  # gripper name (same as the arm's) or None
    max_joint_velocity: float = 2.0  # [rad/s] used as the IK velocity limit
    hand: str = "right"  # which operator hand drives this arm


@dataclass(frozen=True)
class RobotSpec:
    """A named setup: what the control loop, retargeting and status need to know."""

    setup: str
    description: str
    arms: tuple[ArmSpec, ...]
    control_rate_hz: float
    # Builds the robot-only MjModel used for IK (no floor, table or free objects).
    kinematic_model: Callable[[], mujoco.MjModel] = field(repr=False, compare=False)
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.5)
    cameras: tuple[str, ...] = ()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j for arm in self.arms for j in arm.joint_names)

    @property
    def gripper_names(self) -> tuple[str, ...]:
        return tuple(arm.gripper for arm in self.arms if arm.gripper is not None)

    def arm(self, name: str) -> ArmSpec:
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise KeyError(
            f"setup {self.setup!r} has no arm {name!r}; arms: {[a.name for a in self.arms]}"
        )


@dataclass(frozen=True)
class EndEffectorPose:
    position: Array  # (3,) [m] in the robot base frame
    wxyz: Array  # (4,)


@dataclass(frozen=True)
class RobotState:
    """A snapshot of the robot, taken by the backend's own thread."""

    t_ns: int  # time.monotonic_ns() when measured
    q: Array  # positions of `RobotSpec.joint_names` [rad or m]
    end_effectors: dict[str, EndEffectorPose]
    grippers: dict[str, float]  # 0 open … 1 closed
    sim_time: float = 0.0  # [s], 0 for real robots


@dataclass(frozen=True)
class RobotCommand:
    """Joint targets for every arm (order of `ArmSpec.joint_names`) and gripper closures."""

    arm_q: dict[str, Array]
    grippers: dict[str, float]
