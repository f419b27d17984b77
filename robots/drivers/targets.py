"""The joint-target check every driver makes before anything reaches its robot.

A target that is not one finite number per joint is refused whole (the driver faults and sends
nothing); one beyond the joint limits is clipped to them, and the driver says which joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["JointTarget", "check_joint_target"]


@dataclass(frozen=True)
class JointTarget:
    q: np.ndarray  # [rad] the target, clipped to the limits
    requested: np.ndarray  # [rad] what was asked
    clipped: bool  # some joint was beyond its limit
    worst: int  # the joint clipped the most (0 when none was)


def check_joint_target(q: npt.ArrayLike, lo: np.ndarray, hi: np.ndarray) -> JointTarget | None:
    """`q` clipped to [`lo`, `hi`] [rad], or None when it is not `len(lo)` finite numbers."""
    requested = np.asarray(q, dtype=float)
    if requested.shape != lo.shape or not np.isfinite(requested).all():
        return None
    clipped = np.clip(requested, lo, hi)
    excess = np.abs(clipped - requested)
    return JointTarget(
        q=clipped,
        requested=requested,
        clipped=bool(excess.any()),
        worst=int(np.argmax(excess)),
    )
