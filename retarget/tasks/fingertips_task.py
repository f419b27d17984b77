"""Fingertip positions in the palm frame: one stacked task for every tip of a hand."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class FingertipsTask(mink.Task):
    """Every fingertip site's position in the palm-site frame tracks a target [m] (one task).

    e_i = R_pᵀ (p_i − p_p) − t_i; de_i = R_pᵀ (J_i − J_p + [p_i − p_p]× J_ω,p) dq, so motion of
    the whole hand leaves it unchanged. One stacked task instead of a mink.RelativeFrameTask per
    tip: the palm Jacobian is computed once and no SE(3) algebra is done (most of the IK time).
    """

    def __init__(self, model: mujoco.MjModel, sites: list[str], palm_site: str) -> None:
        self.k = 3 * len(sites)
        super().__init__(cost=np.ones(self.k), gain=1.0, lm_damping=1e-3)
        self._sites = [int(model.site(s).id) for s in sites]
        self._palm = int(model.site(palm_site).id)
        nv = model.nv
        self._jp, self._jr, self._ji = np.zeros((3, nv)), np.zeros((3, nv)), np.zeros((3, nv))
        self.targets = np.zeros((len(sites), 3))

    def set_target(self, i: int, position: Array, cost: float) -> None:
        self.targets[i] = position
        self.cost[3 * i : 3 * i + 3] = cost

    def positions(self, configuration: mink.Configuration) -> Array:
        """(n, 3) tip positions in the palm-site frame [m]."""
        d = configuration.data
        R = d.site_xmat[self._palm].reshape(3, 3)
        return np.asarray((d.site_xpos[self._sites] - d.site_xpos[self._palm]) @ R)

    def compute_error(self, configuration: mink.Configuration) -> Array:
        return np.asarray((self.positions(configuration) - self.targets).ravel())

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._jp, self._jr, self._palm)
        R = d.site_xmat[self._palm].reshape(3, 3)
        p0 = d.site_xpos[self._palm]
        rows = []
        for sid in self._sites:
            mujoco.mj_jacSite(m, d, self._ji, None, sid)
            v = d.site_xpos[sid] - p0
            skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
            rows.append(R.T @ (self._ji - self._jp + skew @ self._jr))
        return np.vstack(rows)
