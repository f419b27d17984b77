"""Differential IK with mink: a frame task per end effector, posture, joint and velocity limits."""

from __future__ import annotations

from collections.abc import Sequence

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from retarget import qp
from retarget.dexterous import FingerTargets
from retarget.finger_tasks import FingertipTasks
from retarget.transforms import mat_to_quat
from robots.spec import ArmSpec, HandSpec

Array = npt.NDArray[np.float64]


# A hand's targets are held (HandSpec.held_damping_cost) once no fingertip target has moved more
# than HELD_M [m] from one tick to the next for HELD_S [s]: far below what deliberate motion moves
# a target in a tick, and longer than the repeated ticks of a tracker slower than the control loop
# (60 Hz tracking, 90 Hz control: one repeat in three), which must not change the damping.
HELD_M = 1e-4
HELD_S = 0.1
# An arm `lagging_posture_cost` is given ramps its posture cost from `posture_cost` up to it as
# its end effector lags its target from LAG_M[0] to LAG_M[1] [m] (docs/robots.md, xarm7-bimanual).
LAG_M = (0.05, 0.15)


class IKFailed(RuntimeError):
    """No usable solution this tick; the caller holds the last target."""


def _geoms(model: mujoco.MjModel, names: Sequence[str]) -> list[int]:
    """Collision geom ids of named geoms, or of the geoms attached to named bodies."""
    ids: list[int] = []
    for name in names:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid >= 0:
            ids.append(gid)
            continue
        ids += [
            int(g)
            for g in mink.get_body_geom_ids(model, model.body(name).id)
            if model.geom_contype[g] or model.geom_conaffinity[g]
        ]
    return ids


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
        stall_rad: float = 1e-4,
        penetration_m: float = 5e-4,
        hands: Sequence[HandSpec] = (),
        hand_posture_cost: float = 2e-3,
        hand_damping_cost: float = 0.1,
        collision_pairs: Sequence[tuple[Sequence[str], Sequence[str]]] = (),
        collision_min_distance: float = 0.03,
        collision_margins: Sequence[float | None] = (),
        lagging_posture_cost: float | None = None,
    ) -> None:
        self.model = model
        self.arms = list(arms)
        self.dt = dt
        self.solver = solver
        self.max_iters = max_iters
        self.tolerance_m = tolerance_m
        self.stall_rad = stall_rad
        self.penetration_m = penetration_m
        self.configuration = mink.Configuration(model)
        self._qadr = {
            arm.name: np.array([model.joint(j).qposadr[0] for j in arm.joint_names], dtype=int)
            for arm in self.arms
        }
        self.hands = list(hands)
        self._hand_qadr = {
            hand.name: np.array([model.joint(j).qposadr[0] for j in hand.joint_names], dtype=int)
            for hand in self.hands
        }
        q_home = self.configuration.q.copy()
        for arm in self.arms:
            q_home[self._qadr[arm.name]] = arm.home_q
        for hand in self.hands:
            q_home[self._hand_qadr[hand.name]] = hand.home_q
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
        posture = np.full(model.nv, posture_cost)
        for hand in self.hands:
            for j in hand.joint_names:
                posture[model.joint(j).dofadr[0]] = hand_posture_cost
            for j in hand.abduction_joints:
                posture[model.joint(j).dofadr[0]] = hand.abduction_posture_cost
        # Posture overrides ramp in with the operator's thumb opposition (FingerTargets).
        q_posture = q_home.copy()
        self._overrides: dict[str, list[tuple[int, float, float]]] = {}
        for hand in self.hands:
            self._overrides[hand.name] = []
            for j, target, rest_cost, opposing_cost in hand.posture_overrides:
                dof = int(model.joint(j).dofadr[0])
                posture[dof] = rest_cost
                self._overrides[hand.name].append((dof, rest_cost, opposing_cost))
                q_posture[model.joint(j).qposadr[0]] = target
        self.posture_task = mink.PostureTask(model, cost=posture)
        # Two arms that crossed can wind round each other and lock there, each held short of its
        # target by the other's collision limits (a local minimum of this one-tick-ahead IK); a
        # stronger pull towards home (each arm's home is on its own side) while an arm lags its
        # target unwinds them, and leaves a tracking arm's accuracy as it was.
        self.lagging_posture_cost = lagging_posture_cost
        self._arm_dofs = {
            arm.name: np.array([model.joint(j).dofadr[0] for j in arm.joint_names], dtype=int)
            for arm in self.arms
        }
        self.posture_cost = posture_cost
        self.posture_task.set_target(q_posture)
        # Velocity damping on the hand joints: a held pose whose targets the hand cannot reach
        # (contact, joint limits) settles instead of alternating between two solutions.
        damping = np.zeros(model.nv)
        for hand in self.hands:
            for j in hand.joint_names:
                damping[model.joint(j).dofadr[0]] = hand_damping_cost
        self.damping_task = mink.DampingTask(model, cost=damping) if self.hands else None
        # While a hand's targets are still, its own `held_damping_cost` (HandSpec).
        self.hand_damping_cost = hand_damping_cost
        self._hand_dofs = {
            hand.name: np.array([model.joint(j).dofadr[0] for j in hand.joint_names], dtype=int)
            for hand in self.hands
        }
        self._last_tips: dict[str, Array] = {}
        self._still_ticks: dict[str, int] = {}
        self._held_ticks = max(1, round(HELD_S / dt))
        velocities = {j: arm.max_joint_velocity for arm in self.arms for j in arm.joint_names}
        velocities.update({j: h.max_joint_velocity for h in self.hands for j in h.joint_names})
        # Passing limits= replaces mink's default, so the joint range limit is listed explicitly.
        range_limit = mink.ConfigurationLimit(model)
        velocity_limit = mink.VelocityLimit(model, velocities)
        self.limits: list[mink.Limit] = [range_limit, velocity_limit]
        # mink's QP with these two limits as box bounds (retarget/qp.py), where the model allows.
        self._qp = (
            qp.FastQP(model, range_limit, velocity_limit)
            if solver == "daqp" and qp.supported(model)
            else None
        )
        # One collision limit per margin: `collision_margins[i]` (None or missing: the common
        # `collision_min_distance`) is the distance kept between the geoms of pair i.
        by_margin: dict[float, list[tuple[list[int], list[int]]]] = {}
        for i, (a, b) in enumerate(collision_pairs):
            margin = collision_margins[i] if i < len(collision_margins) else None
            key = collision_min_distance if margin is None else float(margin)
            by_margin.setdefault(key, []).append((_geoms(model, a), _geoms(model, b)))
        for margin, pairs in by_margin.items():
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    model,
                    pairs,
                    minimum_distance_from_collisions=margin,
                    collision_detection_distance=margin + 0.1,
                )
            )
        self.finger_tasks = {
            hand.name: FingertipTasks(model, hand, collision_gain=hand.collision_gain)
            for hand in self.hands
        }
        for ft in self.finger_tasks.values():
            ft.hold(self.configuration)
        self.tasks = [
            *self.frame_tasks.values(),
            self.posture_task,
            *(t for ft in self.finger_tasks.values() for t in ft.tasks),
        ]

    def sync(self, arm_q: dict[str, Array], hand_q: dict[str, Array] | None = None) -> None:
        """Set the configuration from measured joint positions (at every engage)."""
        q = self.configuration.q.copy()
        for name, values in arm_q.items():
            q[self._qadr[name]] = values
        for name, values in (hand_q or {}).items():
            q[self._hand_qadr[name]] = values
        self.configuration.update(q)
        for ft in self.finger_tasks.values():
            ft.hold(self.configuration)
        self._last_tips.clear()
        self._still_ticks.clear()

    def arm_q(self) -> dict[str, Array]:
        q = self.configuration.q
        return {name: q[idx].copy() for name, idx in self._qadr.items()}

    def hand_q(self) -> dict[str, Array]:
        q = self.configuration.q
        return {name: q[idx].copy() for name, idx in self._hand_qadr.items()}

    def ee_pose(self, arm: str) -> tuple[Array, Array]:
        """(position, rotation matrix) of an arm's end-effector site in the current configuration."""
        spec = next(a for a in self.arms if a.name == arm)
        T = self.configuration.get_transform_frame_to_world(spec.ee_site, "site")
        return T.translation().copy(), T.rotation().as_matrix().copy()

    def _guard_distance(self) -> float:
        return min(
            (
                ft.guard_distance(self.configuration)
                for ft in self.finger_tasks.values()
                if ft.hand.collision_backtrack
            ),
            default=np.inf,
        )

    def _integrate_guarded(self, v: Array, dt: float, before: float) -> float:
        """Integrate v·dt; if that drives a guarded thumb–finger pair into each other (the
        collision limit is linear: a thumb swinging round a fingertip can pass through it in
        one step — 7.8 mm at 60 Hz on the Kinova-Allegro), take half the step, up to 3 times."""
        if before == np.inf:  # nothing guarded near: no pair to step into
            self.configuration.integrate_inplace(v, dt)
            return self._guard_distance()
        q0 = self.configuration.q.copy()
        scale = 1.0
        for _ in range(3):
            self.configuration.integrate_inplace(scale * v, dt)
            after = self._guard_distance()
            if before < 0.0 or after >= min(-self.penetration_m, before - self.penetration_m):
                return after
            self.configuration.update(q0)
            scale *= 0.5
        # Even an eighth of the step goes deeper: the tips slide along each other, which the
        # collision limit already bounds; take the whole step.
        self.configuration.integrate_inplace(v, dt)
        return self._guard_distance()

    def _set_damping(self, hand: str, targets: FingerTargets) -> None:
        """The hand's damping: `HandSpec.held_damping_cost` once its targets are held (no
        fingertip target moved more than `HELD_M` a tick for `HELD_S`), the moving-hand damping
        otherwise. Damping slows convergence only: the pose a held target settles in is the same."""
        held_cost = self.finger_tasks[hand].hand.held_damping_cost
        if held_cost is None or self.damping_task is None:
            return
        tips = np.array([targets.tips[f] for f in sorted(targets.tips)])
        last = self._last_tips.get(hand)
        still = last is not None and float(np.abs(tips - last).max()) < HELD_M
        self._last_tips[hand] = tips
        ticks = self._still_ticks.get(hand, 0) + 1 if still else 0
        self._still_ticks[hand] = ticks
        self.damping_task.cost[self._hand_dofs[hand]] = (
            held_cost if ticks >= self._held_ticks else self.hand_damping_cost
        )

    def solve(
        self,
        targets: dict[str, tuple[Array, Array]],
        hand_targets: dict[str, FingerTargets] | None = None,
    ) -> dict[str, Array]:
        """Move towards the targets ((position, rotation) per arm, fingertips per hand) by one
        control tick; returns the arm joints (`hand_q()` has the hand joints)."""
        for name, ft in (hand_targets or {}).items():
            self.finger_tasks[name].set_targets(ft)
            self._set_damping(name, ft)
            for dof, base, cost in self._overrides[name]:
                self.posture_task.cost[dof] = base + (cost - base) * ft.opposition
        for name, (p, R) in targets.items():
            if not (np.isfinite(p).all() and np.isfinite(R).all()):
                raise IKFailed(f"non-finite target for arm {name!r}")
            if self.lagging_posture_cost is not None:
                lag = float(np.linalg.norm(p - self.ee_pose(name)[0]))
                w = float(np.clip((lag - LAG_M[0]) / (LAG_M[1] - LAG_M[0]), 0.0, 1.0))
                cost = self.posture_cost + w * (self.lagging_posture_cost - self.posture_cost)
                self.posture_task.cost[self._arm_dofs[name]] = cost
            T = mink.SE3.from_rotation_and_translation(mink.SO3(wxyz=mat_to_quat(R)), p)
            self.frame_tasks[name].set_target(T)
        q_before = self.configuration.q.copy()
        # Zero-cost pinch tasks and the collision limits of open thumb–finger pairs are left out.
        tasks: list[mink.Task] = [*self.frame_tasks.values(), self.posture_task]
        if self.damping_task is not None:
            tasks.append(self.damping_task)
        limits = list(self.limits)
        for hand_tasks in self.finger_tasks.values():
            tasks += hand_tasks.active_tasks()
            limits += hand_tasks.limits()
        # The velocity limit bounds the whole tick, so iterations share one dt budget.
        step_dt = self.dt / self.max_iters
        guard = self._guard_distance()  # carried from step to step: one evaluation per step
        try:
            for i in range(self.max_iters):
                v = (
                    # limits[:2] (range, velocity) are the fast QP's box bounds.
                    self._qp.solve(self.configuration, tasks, limits[2:], step_dt, damping=1e-3)
                    if self._qp is not None
                    else mink.solve_ik(
                        self.configuration,
                        tasks,
                        step_dt,
                        self.solver,
                        damping=1e-3,
                        limits=limits,
                    )
                )
                if not np.isfinite(v).all():
                    raise IKFailed("the IK returned a non-finite velocity")
                guard = self._integrate_guarded(v, step_dt, guard)
                if i == self.max_iters - 1:
                    break  # the last step: nothing to decide
                if float(np.abs(v).max()) * step_dt < self.stall_rad:
                    break  # converged as far as the limits allow: more iterations won't move it
                # Fingertips first: rarely all within tolerance, and far cheaper than the SE(3)
                # error of a frame task, which is then not computed.
                if all(
                    ft.max_tip_error(self.configuration) < self.tolerance_m
                    for ft in self.finger_tasks.values()
                ) and all(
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
