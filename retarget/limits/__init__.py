"""The hand's mink limits, one per module (as `mink/limits/`)."""

from retarget.limits.hand_collisions import HandCollisions
from retarget.limits.near_collision_limit import NearCollisionLimit, collision_step_bound

__all__ = ["HandCollisions", "NearCollisionLimit", "collision_step_bound"]
