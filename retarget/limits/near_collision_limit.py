"""mink's collision limit with a per-step bound and rows only for the pairs that can bind."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt
from mink.limits.collision_avoidance_limit import compute_contact_normal_jacobian

Array = npt.NDArray[np.float64]


def collision_step_bound(
    dist: float, min_dist: float, gain: float, recovery: float, restore: float = 0.0
) -> float:
    """A collision row's h [m] (`NearCollisionLimit`, `HandCollisions`): the pair may close by
    gain·(d − d_min) this step beyond d_min, not at all within it, and, found inside each other
    (d < 0) with `recovery` > 0, must come apart by min(gain·depth, recovery). With `restore`
    > 0 a pair within d_min must come back out by min(gain·(d_min − d), restore): it settles at
    d_min even where its distance has kinks the first-order row does not see (the Allegro's
    near-parallel tip capsules, whose closest points jump from one end to the other)."""
    if dist > min_dist:
        return gain * (dist - min_dist)
    h = max(gain * (dist - min_dist), -restore) if restore > 0.0 else 0.0
    if dist < 0.0 and recovery > 0.0:
        h = min(h, max(gain * dist, -recovery))
    return h


class NearCollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's collision limit, giving the QP rows only for the geom pairs within detection
    distance (mink passes one row per pair, with h = inf for the far ones: most of a guarded
    thumb–finger limit's rows, and QP time).

    The bound is a distance per step (`collision_step_bound`), where mink's is
    gain·(d − d_min)/dt: with the step Δq the unknown, that let a pair close ~3.5× its gap in one step at 270 steps/s, so the
    rows bound only within ~0.8 mm of d_min and a thumb swinging at its velocity limit went
    through a fingertip between two steps (LEAP: 0.94 mm; kinova-allegro 0.30 mm, and 7.8 mm
    before the Allegro's step-halving backtrack).

    `recovery` [m per step] (HandSpec.collision_recovery): a pair found interpenetrating is asked
    apart by gain × its depth this step, at most `recovery`; 0: it may not go deeper (to first
    order), as in mink. `restore` [m per step] (HandSpec.collision_restore): a pair within d_min
    is asked back out to it (`collision_step_bound`)."""

    def __init__(
        self, *args: object, recovery: float = 0.0, restore: float = 0.0, **kwargs: object
    ) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.recovery = recovery
        self.restore = restore

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        model, data = self.model, configuration.data
        distmax = self.collision_detection_distance
        rows: list[Array] = []
        bounds: list[float] = []
        for geom1, geom2 in self.geom_id_pairs:
            dist = mujoco.mj_geomDistance(model, data, geom1, geom2, distmax, self._fromto)
            if abs(dist - distmax) < 1e-12:
                continue
            row = compute_contact_normal_jacobian(
                model, data, geom1, geom2, self._fromto, self._normal, self._jac1, self._jac2
            )
            h = collision_step_bound(
                dist,
                self.minimum_distance_from_collisions,
                self.gain,
                self.recovery,
                self.restore,
            )
            bounds.append(h + self.bound_relaxation)
            rows.append((-1.0 if dist >= 0 else 1.0) * row)
        if not rows:
            return mink.Constraint()
        return mink.Constraint(G=np.array(rows), h=np.array(bounds))
