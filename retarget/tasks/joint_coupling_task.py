"""A finger's last flexion joint coupled to the one before (DIP ≈ ⅔ PIP)."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


class JointCouplingTask(mink.Task):
    """Each finger's last flexion joint follows `ratio` × the one before (q_dip ≈ ⅔ q_pip, as in
    human fingers): the fingertip task alone leaves a 3-joint finger free to reach its target with
    a bent PIP and a hyper-extended DIP. e_i = q_a − ratio · q_b; the Jacobian is constant."""

    def __init__(
        self, model: mujoco.MjModel, pairs: list[tuple[str, str]], ratio: float, cost: float
    ):
        self.k = len(pairs)
        super().__init__(cost=np.full(self.k, cost), gain=1.0, lm_damping=0.0)
        self._a = np.array([model.joint(a).qposadr[0] for a, _ in pairs], dtype=int)
        self._b = np.array([model.joint(b).qposadr[0] for _, b in pairs], dtype=int)
        self.ratio = ratio
        self._J = np.zeros((self.k, model.nv))
        for i, (a, b) in enumerate(pairs):
            self._J[i, model.joint(a).dofadr[0]] = 1.0
            self._J[i, model.joint(b).dofadr[0]] = -ratio

    def compute_error(self, configuration: mink.Configuration) -> Array:
        q = configuration.q
        return np.asarray(q[self._a] - self.ratio * q[self._b])

    def compute_jacobian(self, configuration: mink.Configuration) -> Array:
        return self._J
