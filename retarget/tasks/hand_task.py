"""One hand's fingertip, pinch-vector and core-distance rows as one task on shared Jacobians."""

from __future__ import annotations

import math

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from retarget.tasks.core_distance_task import CoreDistanceTask
from retarget.tasks.fingertips_task import FingertipsTask
from retarget.tasks.pinch_vector_task import PinchVectorTask

Array = npt.NDArray[np.float64]

_YZX, _ZXY = np.array([1, 2, 0]), np.array([2, 0, 1])  # index orders of a cross product


class HandTask(mink.Task):
    """The fingertip, pinch-vector and core-distance tasks of one hand as one stacked task whose
    rows share one set of site Jacobians (the IK's largest cost was these tasks' Jacobians, each
    computing the palm's and the tips' again).

    A pinch vector's row is the difference of the two tips' rows (both are palm-frame positions
    with the same palm terms); each core distance needs its two core sites' Jacobians only. The
    residual is the components' own (`FingertipsTask`, `PinchVectorTask`, `CoreDistanceTask`,
    whose Jacobians the tests check against finite differences), rows in that order.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        tips: FingertipsTask,
        thumb_row: int | None,
        pinch_rows: dict[str, int],
        pinch: dict[str, PinchVectorTask],
        cores: dict[str, CoreDistanceTask],
    ) -> None:
        self.k = tips.k
        super().__init__(cost=np.ones(self.k), gain=1.0, lm_damping=tips.lm_damping)
        if any(
            t.lm_damping != tips.lm_damping or t.gain != 1.0
            for t in [*pinch.values(), *cores.values()]
        ):
            raise ValueError("HandTask stacks tasks of one lm_damping and unit gain only")
        self.tips = tips
        self.thumb_row = thumb_row
        self.pinch_rows = pinch_rows
        self.pinch = pinch
        self.cores = cores
        self.active: list[str] = []  # pinching fingers (their vector and core tasks are on)
        nv = model.nv
        n = len(tips._sites)
        self._sites = np.array(tips._sites, dtype=int)
        self._palm = tips._palm
        self._Jtips = np.zeros((n, 3, nv))
        self._jp, self._jr = np.zeros((3, nv)), np.zeros((3, nv))
        self._ja, self._jb = np.zeros((3, nv)), np.zeros((3, nv))

    def _stack(self, configuration: mink.Configuration) -> tuple[Array, Array, Array]:
        """(error, Jacobian, cost) of every active row."""
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._jp, self._jr, self._palm)
        J = self._Jtips
        for i, sid in enumerate(self._sites):
            mujoco.mj_jacSite(m, d, J[i], None, sid)
        R = d.site_xmat[self._palm].reshape(3, 3)
        V = d.site_xpos[self._sites] - d.site_xpos[self._palm]
        jr = self._jr
        # R_pᵀ (J_i − J_p + [v_i]× J_ω,p) for every tip at once.
        cross = V[:, _YZX, None] * jr[_ZXY]
        cross -= V[:, _ZXY, None] * jr[_YZX]
        tip_J = np.matmul(R.T, J - self._jp + cross)
        pos = V @ R
        tip_e = pos - self.tips.targets
        if not self.active or self.thumb_row is None:
            return tip_e.ravel(), tip_J.reshape(-1, tip_J.shape[-1]), self.tips.cost
        errors = [tip_e.ravel()]
        jacobians = [tip_J.reshape(-1, tip_J.shape[-1])]
        costs = [self.tips.cost]
        t = self.thumb_row
        for f in self.active:
            task, i = self.pinch[f], self.pinch_rows[f]
            errors.append(pos[i] - pos[t] - task.target)
            jacobians.append(tip_J[i] - tip_J[t])
            costs.append(task.cost)
        for f in self.active:
            core = self.cores.get(f)
            if core is None:
                continue
            mujoco.mj_jacSite(m, d, self._ja, None, core._a)
            mujoco.mj_jacSite(m, d, self._jb, None, core._b)
            v = d.site_xpos[core._b] - d.site_xpos[core._a]
            dist = math.sqrt(float(v @ v))
            errors.append(np.array([dist - core.distance]))
            jacobians.append(((v / max(dist, 1e-9)) @ (self._jb - self._ja))[None, :])
            costs.append(core.cost)
        return np.concatenate(errors), np.vstack(jacobians), np.concatenate(costs)

    def compute_error(self, configuration: mink.Configuration) -> Array:
        return self._stack(configuration)[0]

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        return self._stack(configuration)[1]

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[Array, Array, float]:
        e, J, cost = self._stack(configuration)
        weighted_error = -cost * e
        return (
            cost[:, None] * J,
            weighted_error,
            self.lm_damping * float(weighted_error @ weighted_error),
        )
