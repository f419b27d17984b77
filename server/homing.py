"""The Home motion: a planned, speed-limited joint trajectory to the setup's home configuration.

On hardware a teleporting reset does not exist, so "home" is a motion like any other: the control
loop samples this plan each tick and streams it through `Robot.command()`. The profile is a cosine
blend (zero velocity at both ends); its duration makes the fastest joint peak at `max_speed`.
"""

from __future__ import annotations

import numpy as np

from robots.spec import Array, RobotSpec

MIN_DURATION_S = 0.5


def home_q(spec: RobotSpec) -> Array:
    """Home of every coordinate in `spec.joint_names` order (arms, then hands)."""
    arm = [q for a in spec.arms for q in a.home_q]
    hand = [q for h in spec.hands for q in h.home_q]
    return np.array(arm + hand, dtype=float)


class HomingPlan:
    """q(t) from `q_start` to `q_goal` [rad or m]; the fastest joint peaks at `max_speed` [/s]."""

    def __init__(self, q_start: Array, q_goal: Array, max_speed: float, t0_ns: int) -> None:
        self.q_start = np.asarray(q_start, dtype=float).copy()
        self.q_goal = np.asarray(q_goal, dtype=float).copy()
        span = float(np.max(np.abs(self.q_goal - self.q_start), initial=0.0))
        # Peak speed of a cosine blend over T is (π/2)·span/T.
        self.duration_s = max(MIN_DURATION_S, 0.5 * np.pi * span / max_speed)
        self.t0_ns = t0_ns

    def at(self, now_ns: int) -> tuple[Array, bool]:
        """The configuration at `now_ns` and whether the motion is over."""
        s = min(1.0, max(0.0, (now_ns - self.t0_ns) / 1e9 / self.duration_s))
        blend = 0.5 * (1.0 - np.cos(np.pi * s))
        return self.q_start + blend * (self.q_goal - self.q_start), s >= 1.0
