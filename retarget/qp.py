"""The differential-IK quadratic program of `mink.solve_ik`, built for a 1 ms budget.

Same problem, same solver (DAQP), fewer rows and fewer Python calls:

- the joint range (`mink.ConfigurationLimit`) and velocity (`mink.VelocityLimit`) limits are box
  bounds on Δq, which DAQP takes as simple bounds, instead of 4·nv general inequality rows;
- the posture and damping tasks, whose Jacobian is the identity, go straight onto the Hessian's
  diagonal instead of through an nv × nv weighted Jacobian;
- DAQP is called directly (no `qpsolvers.Problem`, no per-call limit check).

Every other task and limit is taken as mink builds it (`compute_qp_residual`,
`compute_qp_inequalities`), so the QP — and its unique minimiser — are mink's
(`tests/test_ik_qp.py` compares the two).
"""

from __future__ import annotations

from collections.abc import Sequence

import daqp
import mink
import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
INF = 1e30  # DAQP's "no bound"


def supported(model: mujoco.MjModel) -> bool:
    """The box form needs Δq = q₂ − q₁ per coordinate: hinge and slide joints only."""
    return bool(
        model.nq == model.nv
        and np.isin(
            model.jnt_type, (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        ).all()
    )


class FastQP:
    """Solves mink's IK QP for one model with a `ConfigurationLimit` (gain, range) and a
    `VelocityLimit` given as box bounds; use from one thread."""

    def __init__(
        self,
        model: mujoco.MjModel,
        configuration_limit: mink.ConfigurationLimit,
        velocity_limit: mink.VelocityLimit,
    ) -> None:
        if not supported(model):
            raise ValueError("FastQP supports models with hinge and slide joints only")
        nv = model.nv
        self.nv = nv
        idx = np.asarray(configuration_limit.indices, dtype=int)
        self._range_idx = idx
        self._lower = np.asarray(configuration_limit.lower)[idx]
        self._upper = np.asarray(configuration_limit.upper)[idx]
        self._range_gain = float(configuration_limit.gain)
        self._vel_idx = np.asarray(velocity_limit.indices, dtype=int)
        self._vel = np.asarray(velocity_limit.limit, dtype=np.float64)
        # Full-length bounds: ±INF where a joint has no range or no velocity limit.
        g = self._range_gain
        self._lo = np.full(nv, -INF / g)
        self._hi = np.full(nv, INF / g)
        self._lo[idx], self._hi[idx] = self._lower, self._upper
        self._vmax = np.full(nv, INF)
        self._vmax[self._vel_idx] = self._vel
        self._H = np.zeros((nv, nv))
        self._c = np.zeros(nv)
        self._diag = np.zeros(nv)

    def bounds(self, q: Array, dt: float) -> tuple[Array, Array]:
        """(lower, upper) box on Δq: the range limit's gain·(q_min − q) … gain·(q_max − q)
        intersected with ±v_max·dt."""
        g, vmax = self._range_gain, self._vmax * dt
        lb = np.maximum(g * (self._lo - q), -vmax)
        ub = np.minimum(g * (self._hi - q), vmax)
        return lb, ub

    def solve(
        self,
        configuration: mink.Configuration,
        tasks: Sequence[mink.Task],
        limits: Sequence[mink.Limit],
        dt: float,
        damping: float,
    ) -> Array:
        """The velocity v = Δq/dt minimising Σ‖W(JΔq + αe)‖² + damping‖Δq‖² within the limits
        (`limits` excludes the two box limits); raises `mink.NoSolutionFound`."""
        nv = self.nv
        q = configuration.q
        diag = self._diag
        diag[:] = damping
        c = self._c
        c[:] = 0.0
        jacobians: list[Array] = []
        errors: list[Array] = []
        for task in tasks:
            # Exact types (a subclass may change the error or Jacobian: the generic path).
            kind = type(task)
            if kind is mink.DampingTask:  # J = I, e = 0
                diag += task.cost * task.cost
            elif kind is mink.PostureTask and task.target_q is not None:  # type: ignore[attr-defined]
                w = task.cost * task.cost
                e = q - task.target_q  # type: ignore[attr-defined]  # q ⊖ q*: hinge, slide
                diag += w
                c += task.gain * w * e
                if task.lm_damping:
                    diag += task.lm_damping * float(w @ (task.gain * e) ** 2)
            else:
                wj, we, mu = task.compute_qp_residual(configuration)
                jacobians.append(wj)
                errors.append(we)
                diag += mu
        if jacobians:
            W = jacobians[0] if len(jacobians) == 1 else np.vstack(jacobians)
            H = W.T @ W
            c -= (errors[0] if len(errors) == 1 else np.concatenate(errors)) @ W
        else:
            H = self._H
            H[:] = 0.0
        H.flat[:: nv + 1] += diag
        lb, ub = self.bounds(q, dt)
        G_rows: list[Array] = []
        h_rows: list[Array] = []
        for limit in limits:
            ineq = limit.compute_qp_inequalities(configuration, dt)
            if not ineq.inactive:
                assert ineq.G is not None and ineq.h is not None
                G_rows.append(ineq.G)
                h_rows.append(ineq.h)
        if G_rows:
            A = G_rows[0] if len(G_rows) == 1 else np.vstack(G_rows)
            h = h_rows[0] if len(h_rows) == 1 else np.concatenate(h_rows)
            bupper = np.concatenate((ub, h))
            blower = np.concatenate((lb, np.full(h.shape[0], -INF)))
        else:
            A = np.zeros((0, nv))
            bupper, blower = ub, lb
        sense = np.zeros(bupper.shape[0], dtype=np.intc)  # every row an inequality
        x, _, exitflag, _ = daqp.solve(H, c, A, bupper, blower, sense)
        if exitflag <= 0:
            raise mink.NoSolutionFound("daqp")
        return np.asarray(x) / dt
