"""The thumb-tip → finger-tip vector in the palm frame (DexPilot's pinch task)."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class PinchVectorTask(mink.Task):
    """The thumb-tip → finger-tip vector, expressed in the palm-site frame, tracks a target [m].

    e = R_wpᵀ (p_f − p_t) − v*; with ω the palm's world angular velocity,
    de = R_wpᵀ (J_f − J_t + [p_f − p_t]× J_ω,palm) dq, so arm motion that carries the whole hand
    leaves the error unchanged.
    """

    k = 3

    def __init__(
        self, model: mujoco.MjModel, thumb_site: str, finger_site: str, palm_site: str
    ) -> None:
        super().__init__(cost=np.zeros(self.k), gain=1.0, lm_damping=1e-3)
        self._thumb = int(model.site(thumb_site).id)
        self._finger = int(model.site(finger_site).id)
        self._palm = int(model.site(palm_site).id)
        nv = model.nv
        self._jt, self._jf = np.zeros((3, nv)), np.zeros((3, nv))
        self._jp, self._jr = np.zeros((3, nv)), np.zeros((3, nv))
        self.target = np.zeros(3)

    def set_target(self, vector: Array, cost: float) -> None:
        self.target = np.asarray(vector, dtype=np.float64)
        self.cost[:] = cost

    def compute_error(self, configuration: mink.Configuration) -> Array:
        d = configuration.data
        R = d.site_xmat[self._palm].reshape(3, 3)
        v = d.site_xpos[self._finger] - d.site_xpos[self._thumb]
        return np.asarray(R.T @ v - self.target)

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._jt, None, self._thumb)
        mujoco.mj_jacSite(m, d, self._jf, None, self._finger)
        mujoco.mj_jacSite(m, d, None, self._jr, self._palm)
        R = d.site_xmat[self._palm].reshape(3, 3)
        v = d.site_xpos[self._finger] - d.site_xpos[self._thumb]
        skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        return np.asarray(R.T @ (self._jf - self._jt + skew @ self._jr))
