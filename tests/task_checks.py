"""Shared checks of the hand tasks and limits (retarget/tasks/, retarget/limits/): a real Allegro
with its floating wrist, configurations inside the joint ranges, Jacobians by finite differences."""

from __future__ import annotations

from collections.abc import Callable

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from robots import allegro

Array = npt.NDArray[np.float64]
EPS = 1e-6  # [rad] or [m] per finite-difference column


def allegro_model() -> mujoco.MjModel:
    """The Allegro on its six wrist joints (the palm moves too, so palm-frame terms are tested)."""
    return allegro.kinematic_model()


def random_configuration(model: mujoco.MjModel, seed: int) -> mink.Configuration:
    """A configuration with every joint drawn inside its range (the hand's curled part-way)."""
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range.T
    limited = model.jnt_limited.astype(bool)
    q = rng.uniform(-0.3, 0.3, size=model.nq)
    q[limited] = rng.uniform(lo[limited], hi[limited]) * 0.8 + 0.1 * (lo + hi)[limited]
    cfg = mink.Configuration(model)
    cfg.update(q)
    return cfg


def numeric_jacobian(f: Callable[[mink.Configuration], Array], cfg: mink.Configuration) -> Array:
    """Central differences of f along each velocity coordinate, at cfg (left as it was)."""
    q0 = cfg.q.copy()
    cols = []
    for i in range(cfg.model.nv):
        dq = np.zeros(cfg.model.nv)
        dq[i] = EPS
        cfg.update(cfg.integrate(dq, 1.0))
        plus = np.atleast_1d(f(cfg)).copy()
        cfg.update(q0)
        cfg.update(cfg.integrate(-dq, 1.0))
        minus = np.atleast_1d(f(cfg)).copy()
        cfg.update(q0)
        cols.append((plus - minus) / (2 * EPS))
    return np.column_stack(cols)


def wrist_dofs(model: mujoco.MjModel) -> list[int]:
    """Velocity indices of the six wrist joints: motion of the whole hand."""
    return [int(model.joint(j).dofadr[0]) for j in allegro.WRIST_JOINTS]


def site(finger: str, kind: str = "site") -> str:
    """An Allegro fingertip's pad site (`kind="site"`) or capsule-axis core site (`"core"`)."""
    return dict(allegro.FINGERTIP_SITES)[finger].replace("_site", f"_{kind}")
