"""One hand's IK terms assembled from its HandSpec: the tasks (retarget/tasks/) and the
collision limits (retarget/limits/) that `ik.ArmIK` solves, set each tick from `FingerTargets`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from retarget.hand_geometry import finger_bodies
from retarget.limits import HandCollisions, NearCollisionLimit
from retarget.tasks import (
    CoreDistanceTask,
    FingertipsTask,
    HandTask,
    JointCouplingTask,
    PinchVectorTask,
)
from robots.spec import HandSpec

if TYPE_CHECKING:
    from retarget.dexterous import FingerTargets

Array = npt.NDArray[np.float64]

# [m] beyond `self_collision_distance`, how near a thumb–finger geom pair must be to get a QP row.
# A row lets the pair close by gain·(d − d_min) in one step (`collision_step_bound`); a thumb
# at its velocity limit moves its tip ≤ 3 mm a step (8 rad/s, 180–270 steps/s, 0.1 m levers), so
# a pair farther than this cannot reach d_min within the step (the goals are the same at 6 mm).
DETECTION_MARGIN = 0.003


class FingertipTasks:
    """The IK terms of one hand: its stacked `HandTask` (fingertips, pinch vectors, core
    distances), the joint coupling and one `HandCollisions` limit (the thumb–finger pairs)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        hand: HandSpec,
        *,
        tip_cost: float = 1.0,
        collision_gain: float = 0.85,
    ) -> None:
        self.hand = hand
        self.collision_gain = collision_gain
        self.tip_cost = tip_cost
        sites = dict(hand.fingertip_sites)
        self.tip_fingers = [f for f, _ in hand.fingertip_sites]
        self.tips_task = FingertipsTask(
            model, [site for _, site in hand.fingertip_sites], hand.palm_site
        )
        self.pinch_tasks = (
            {
                finger: PinchVectorTask(model, sites["thumb"], site, hand.palm_site)
                for finger, site in hand.fingertip_sites
                if finger != "thumb"
            }
            if "thumb" in sites
            else {}
        )
        self.core_tasks: dict[str, CoreDistanceTask] = {}
        for finger in self.pinch_tasks:
            cores = [sites[f].replace("_site", "_core") for f in ("thumb", finger)]
            if all(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, c) >= 0 for c in cores):
                # Touching capsules (plus the self-collision limit's margin): 2·pad offset would
                # ask the cores into each other, a target the collision limit keeps unreachable,
                # which left the pads stuck ~15 mm apart instead of facing each other.
                # A hand without `_core` sites (LEAP: `*_pad`) gets the task on its pad sites,
                # asking them 2 × the tip mesh's first size + the margin apart (23.7 mm on
                # LEAP) against the pinch vector's 0.5 mm: measured, it is what keeps LEAP's
                # approaches out of each other (without it: 1.3–5 mm deep, held pinches chatter).
                d = sum(_tip_radius(model, c) for c in cores) + hand.self_collision_distance
                self.core_tasks[finger] = CoreDistanceTask(model, cores[0], cores[1], d)
        self.hand_task = HandTask(
            model,
            self.tips_task,
            self.tip_fingers.index("thumb") if "thumb" in sites else None,
            {f: self.tip_fingers.index(f) for f in self.pinch_tasks},
            self.pinch_tasks,
            self.core_tasks,
        )
        # One collision limit per thumb–finger pair (the last `guard_bodies` of each chain),
        # switched on by `FingerTargets.guarded`; `self_collision_pairs` are always on.
        n = hand.guard_bodies
        thumb = finger_bodies(model, hand, "thumb")[:n] if "thumb" in sites else []
        self.guard_limits: dict[str, NearCollisionLimit] = {}
        for finger in self.pinch_tasks:
            pair = (
                _body_geoms(model, thumb),
                _body_geoms(model, finger_bodies(model, hand, finger)[:n]),
            )
            self.guard_limits[finger] = self._limit(
                model, [pair], hand.collision_recovery, hand.collision_restore
            )
        self.fixed_limits = (
            [
                self._limit(
                    model,
                    [
                        (_named_geoms(model, a), _named_geoms(model, b))
                        for a, b in hand.self_collision_pairs
                    ],
                )
            ]
            if hand.self_collision_pairs
            else []
        )
        self.collisions = HandCollisions(model, self.fixed_limits, self.guard_limits)
        self.collisions.set_guarded(frozenset())
        self._guarded: frozenset[str] = frozenset()
        self._pinching: set[str] = set()
        couples = [(js[-1], js[-2]) for _, js in hand.flexion_joints if len(js) >= 3]
        self.coupling = (
            [JointCouplingTask(model, couples, hand.dip_pip_ratio, hand.coupling_cost)]
            if couples and hand.coupling_cost > 0
            else []
        )

    def _limit(
        self,
        model: mujoco.MjModel,
        pairs: list[tuple[list[int], list[int]]],
        recovery: float = 0.0,
        restore: float = 0.0,
    ) -> NearCollisionLimit:
        d = self.hand.self_collision_distance
        return NearCollisionLimit(
            model,
            pairs,
            gain=self.collision_gain,
            minimum_distance_from_collisions=d,
            collision_detection_distance=d + DETECTION_MARGIN,
            recovery=recovery,
            restore=restore,
        )

    @property
    def tasks(self) -> list[mink.Task]:
        return [
            self.tips_task,
            *self.coupling,
            *self.pinch_tasks.values(),
            *self.core_tasks.values(),
        ]

    def active_tasks(self) -> list[mink.Task]:
        """The tasks with a non-zero cost this tick: the tips, and the pinch and core tasks of
        closing pairs, stacked in `hand_task`; the joint coupling."""
        self.hand_task.active = sorted(self._pinching)
        return [self.hand_task, *self.coupling]

    def limits(self) -> list[mink.Limit]:
        return [self.collisions] if self.collisions.pairs else []

    def set_targets(self, targets: FingerTargets) -> None:
        for i, finger in enumerate(self.tip_fingers):
            cost = self.tip_cost * targets.tip_costs.get(finger, 1.0)
            self.tips_task.set_target(i, targets.tips[finger], cost)
        self._pinching = set()
        for finger, pinch in self.pinch_tasks.items():
            v, cost = targets.pinch.get(finger, (np.zeros(3), 0.0))
            pinch.set_target(v, cost)
            if finger in self.core_tasks:
                self.core_tasks[finger].set_cost(cost)
            if cost > 0.0:
                self._pinching.add(finger)
        self._guarded = targets.guarded & set(self.guard_limits)
        self.collisions.set_guarded(self._guarded)

    def hold(self, configuration: mink.Configuration) -> None:
        """Targets = the current fingertips (before the first operator targets arrive)."""
        for i, p in enumerate(self.tips_task.positions(configuration)):
            self.tips_task.set_target(i, p, self.tip_cost)
        for pinch in self.pinch_tasks.values():
            pinch.set_target(np.zeros(3), 0.0)
        for core in self.core_tasks.values():
            core.set_cost(0.0)
        self._pinching = set()

    def guard_distance(self, configuration: mink.Configuration) -> float:
        """The smallest signed distance [m] between the geoms of the guarded thumb–finger pairs
        (the detection distance when none is within it, inf when none is guarded)."""
        return self.collisions.guarded_distance(configuration)

    def tip_positions(self, configuration: mink.Configuration) -> dict[str, Array]:
        """Robot fingertips in the palm-site frame [m]."""
        return dict(zip(self.tip_fingers, self.tips_task.positions(configuration), strict=True))

    def max_tip_error(self, configuration: mink.Configuration) -> float:
        """The largest fingertip position error [m]."""
        e = self.tips_task.compute_error(configuration).reshape(-1, 3)
        return float(np.linalg.norm(e, axis=1).max())


def _body_geoms(model: mujoco.MjModel, bodies: list[int]) -> list[int]:
    """Colliding geoms of the given bodies."""
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] in bodies and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def _named_geoms(model: mujoco.MjModel, names: tuple[str, ...]) -> list[int]:
    """Colliding geoms named, or of the bodies named."""
    ids: list[int] = []
    for name in names:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        ids += [gid] if gid >= 0 else _body_geoms(model, [int(model.body(name).id)])
    return ids


def _tip_radius(model: mujoco.MjModel, site: str) -> float:
    """Radius [m] of the largest colliding geom on a site's body (the fingertip capsule)."""
    body = model.site_bodyid[model.site(site).id]
    return max(
        float(model.geom_size[g][0])
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    )
