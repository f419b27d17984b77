"""One hand's collision limits (always-on and guarded thumb–finger pairs) as one mink limit."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt
from mink.limits.collision_avoidance_limit import compute_contact_normal_jacobian

from retarget.limits.near_collision_limit import NearCollisionLimit, collision_step_bound

Array = npt.NDArray[np.float64]


class HandCollisions(mink.Limit):
    """One hand's collision limits as one limit: the always-on pairs and the guarded thumb–finger
    pairs of this tick, each pair as `NearCollisionLimit` builds its row. The distances are
    measured once per configuration and shared with the IK's backtracking check
    (`FingertipTasks.guard_distance`), which measures the configuration the next QP starts from."""

    def __init__(
        self,
        model: mujoco.MjModel,
        fixed: list[NearCollisionLimit],
        guarded: dict[str, NearCollisionLimit],
    ) -> None:
        self.model = model
        every = [*fixed, *guarded.values()]
        if (
            every
            and len(
                {
                    (
                        x.gain,
                        x.minimum_distance_from_collisions,
                        x.collision_detection_distance,
                        x.bound_relaxation,
                    )
                    for x in every
                }
            )
            > 1
        ):
            raise ValueError("HandCollisions joins limits of one gain and distances only")
        if len({x.recovery for x in guarded.values()}) > 1 or any(x.recovery for x in fixed):
            raise ValueError("HandCollisions: one recovery for the guarded pairs, none for fixed")
        if len({x.restore for x in guarded.values()}) > 1 or any(x.restore for x in fixed):
            raise ValueError("HandCollisions: one restore for the guarded pairs, none for fixed")
        # [m] per step for the guarded pairs (HandSpec.collision_recovery).
        self.recovery = next(iter(guarded.values())).recovery if guarded else 0.0
        # [m] per step for the guarded pairs (HandSpec.collision_restore).
        self.restore = next(iter(guarded.values())).restore if guarded else 0.0
        first = every[0] if every else None
        self.gain = first.gain if first else 0.85
        self.min_dist = first.minimum_distance_from_collisions if first else 0.0
        self.distmax = first.collision_detection_distance if first else 0.0
        self.relaxation = first.bound_relaxation if first else 0.0
        self._fixed = [tuple(p) for x in fixed for p in x.geom_id_pairs]
        self._groups = {f: [tuple(p) for p in x.geom_id_pairs] for f, x in guarded.items()}
        self.pairs: list[tuple[int, int]] = []  # this tick's pairs: fixed, then guarded
        self._g = np.zeros((0, 2), dtype=int)
        self._rsum = np.zeros(0)
        self._n_fixed = len(self._fixed)
        self._q: Array | None = None
        self._dist = np.zeros(0)
        self._fromto = np.zeros((0, 6))
        self._normal = np.zeros(3)
        self._jac1, self._jac2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def set_guarded(self, fingers: frozenset[str]) -> None:
        pairs = [*self._fixed, *(p for f in sorted(fingers) for p in self._groups[f])]
        if pairs != self.pairs:
            self.pairs = pairs
            self._g = np.array(pairs, dtype=int).reshape(-1, 2)
            self._rsum = (
                self.model.geom_rbound[self._g[:, 0]] + self.model.geom_rbound[self._g[:, 1]]
            )
            self._q = None  # the cached distances are of other pairs

    def measure(self, configuration: mink.Configuration) -> tuple[Array, Array]:
        """(distance, fromto) of every pair this tick, at this configuration (cached)."""
        d = configuration.data
        if self._q is not None and np.array_equal(self._q, d.qpos):
            return self._dist, self._fromto
        n = len(self.pairs)
        dist, fromto = np.full(n, self.distmax), np.zeros((n, 6))
        m, distmax = self.model, self.distmax
        # Bounding spheres farther apart than the detection distance: at distmax, as
        # mj_geomDistance would say, without calling it (most pairs, most ticks).
        g1s, g2s = self._g[:n, 0], self._g[:n, 1]
        gap = np.linalg.norm(d.geom_xpos[g1s] - d.geom_xpos[g2s], axis=1) - self._rsum[:n]
        for i in np.flatnonzero(gap <= distmax):
            g1, g2 = self.pairs[i]
            dist[i] = mujoco.mj_geomDistance(m, d, g1, g2, distmax, fromto[i])
        self._q, self._dist, self._fromto = d.qpos.copy(), dist, fromto
        return dist, fromto

    def guarded_distance(self, configuration: mink.Configuration) -> float:
        """The smallest distance [m] over the guarded pairs, at most the detection distance
        (inf when no pair is guarded)."""
        if len(self.pairs) == self._n_fixed:
            return np.inf
        return float(self.measure(configuration)[0][self._n_fixed :].min())

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        if not self.pairs:
            return mink.Constraint()
        m, d = self.model, configuration.data
        dist, fromto = self.measure(configuration)
        near = np.flatnonzero(np.abs(dist - self.distmax) >= 1e-12)
        if near.size == 0:
            return mink.Constraint()
        rows = np.empty((near.size, m.nv))
        bounds = np.empty(near.size)
        for r, i in enumerate(near):
            g1, g2 = self.pairs[i]
            row = compute_contact_normal_jacobian(
                m, d, g1, g2, fromto[i], self._normal, self._jac1, self._jac2
            )
            di = float(dist[i])
            # As NearCollisionLimit: −n·J Δq ≤ gain·(d − d_min) (n·J reversed when inside).
            rows[r] = -row if di >= 0 else row
            if i >= self._n_fixed:  # recovery and restore: guarded pairs only
                bounds[r] = collision_step_bound(
                    di, self.min_dist, self.gain, self.recovery, self.restore
                )
            else:
                bounds[r] = collision_step_bound(di, self.min_dist, self.gain, 0.0)
        return mink.Constraint(G=rows, h=bounds + self.relaxation)
