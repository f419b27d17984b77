"""Distance between two fingertip cores, so pinching pads face each other."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class CoreDistanceTask(mink.Task):
    """Distance between two fingertip cores (capsule axes) tracks `2·radius` while pinching.

    With the pad sites brought together by `PinchVectorTask`, this makes the pads face each other
    instead of the fingers crossing through one another. e = |c_f − c_t| − d*.
    """

    k = 1

    def __init__(self, model: mujoco.MjModel, thumb_core: str, finger_core: str, distance: float):
        super().__init__(cost=np.zeros(self.k), gain=1.0, lm_damping=1e-3)
        self._a = int(model.site(thumb_core).id)
        self._b = int(model.site(finger_core).id)
        self.distance = distance
        self._ja, self._jb = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def set_cost(self, cost: float) -> None:
        self.cost[:] = cost

    def _vector(self, configuration: mink.Configuration) -> Array:
        d = configuration.data
        return np.asarray(d.site_xpos[self._b] - d.site_xpos[self._a])

    def compute_error(self, configuration: mink.Configuration) -> Array:
        return np.array([np.linalg.norm(self._vector(configuration)) - self.distance])

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        m, d = configuration.model, configuration.data
        mujoco.mj_jacSite(m, d, self._ja, None, self._a)
        mujoco.mj_jacSite(m, d, self._jb, None, self._b)
        v = self._vector(configuration)
        u = v / max(float(np.linalg.norm(v)), 1e-9)
        return np.asarray(u @ (self._jb - self._ja))[None, :]
