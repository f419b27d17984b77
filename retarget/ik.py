"""Differential IK with mink: a frame task per end effector, posture, joint and velocity limits."""

from __future__ import annotations

from collections.abc import Sequence

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from retarget.transforms import mat_to_quat
from robots.spec import ArmSpec

Array = npt.NDArray[np.float64]


class IKFailed(RuntimeError):
    """No usable solution this tick; the caller holds the last target."""


class ArmIK:
    """Owns one mink Configuration (use it from one thread only)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        arms: Sequence[ArmSpec],
        *,
        dt: float,
        solver: str = "daqp",
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-2,
        max_iters: int = 3,
        tolerance_m: float = 5e-4,
    ) -> None:
        self.model = model
        self.arms = list(arms)
        self.dt = dt
        self.solver = solver
        self.max_iters = max_iters
        self.tolerance_m = tolerance_m
        self.configuration = mink.Configuration(model)
        self._qadr = {
            arm.name: np.array([model.joint(j).qposadr[0] for j in arm.joint_names], dtype=int)
            for arm in self.arms
        }
        q_home = self.configuration.q.copy()
        for arm in self.arms:
            q_home[self._qadr[arm.name]] = arm.home_q
        self.configuration.update(q_home)
        self.frame_tasks = {
            arm.name: mink.FrameTask(
                frame_name=arm.ee_site,
                frame_type="site",
                position_cost=position_cost,
                orientation_cost=orientation_cost,
                lm_damping=1.0,
            )
            for arm in self.arms
        }
        self.posture_task = mink.PostureTask(model, cost=posture_cost)
        self.posture_task.set_target(q_home)
        velocities = {j: arm.max_joint_velocity for arm in self.arms for j in arm.joint_names}
        # Passing limits= replaces mink's default, so the joint range limit is listed explicitly.
        self.limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, velocities)]
        self.tasks = [*self.frame_tasks.values(), self.posture_task]

    def sync(self, arm_q: dict[str, Array]) -> None:
        """Set the configuration from measured joint positions (at every engage)."""
        q = self.configuration.q.copy()
        for name, values in arm_q.items():
            q[self._qadr[name]] = values
        self.configuration.update(q)

    def arm_q(self) -> dict[str, Array]:
        q = self.configuration.q
        return {name: q[idx].copy() for name, idx in self._qadr.items()}

    def ee_pose(self, arm: str) -> tuple[Array, Array]:
        """(position, rotation matrix) of an arm's end-effector site in the current configuration."""
        spec = next(a for a in self.arms if a.name == arm)
        T = self.configuration.get_transform_frame_to_world(spec.ee_site, "site")
        return T.translation().copy(), T.rotation().as_matrix().copy()

    def solve(self, targets: dict[str, tuple[Array, Array]]) -> dict[str, Array]:
        """Move towards the targets ((position, rotation) per arm) by one control tick."""
        for name, (p, R) in targets.items():
            if not (np.isfinite(p).all() and np.isfinite(R).all()):
                raise IKFailed(f"non-finite target for arm {name!r}")
            T = mink.SE3.from_rotation_and_translation(mink.SO3(wxyz=mat_to_quat(R)), p)
            self.frame_tasks[name].set_target(T)
        q_before = self.configuration.q.copy()
        # The velocity limit bounds the whole tick, so iterations share one dt budget.
        step_dt = self.dt / self.max_iters
        try:
            for _ in range(self.max_iters):
                v = mink.solve_ik(
                    self.configuration,
                    self.tasks,
                    step_dt,
                    self.solver,
                    damping=1e-3,
                    limits=self.limits,
                )
                if not np.isfinite(v).all():
                    raise IKFailed("the IK returned a non-finite velocity")
                self.configuration.integrate_inplace(v, step_dt)
                if all(
                    np.linalg.norm(task.compute_error(self.configuration)[:3]) < self.tolerance_m
                    for task in self.frame_tasks.values()
                ):
                    break
        except mink.NoSolutionFound as exc:
            self.configuration.update(q_before)
            raise IKFailed(f"no IK solution: {exc}") from exc
        except IKFailed:
            self.configuration.update(q_before)
            raise
        return self.arm_q()
