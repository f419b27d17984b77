"""The hand's mink tasks, one per module (as `mink/tasks/`); `retarget.finger_tasks` assembles them."""

from retarget.tasks.core_distance_task import CoreDistanceTask
from retarget.tasks.fingertips_task import FingertipsTask
from retarget.tasks.hand_task import HandTask
from retarget.tasks.joint_coupling_task import JointCouplingTask
from retarget.tasks.pinch_vector_task import PinchVectorTask

__all__ = [
    "CoreDistanceTask",
    "FingertipsTask",
    "HandTask",
    "JointCouplingTask",
    "PinchVectorTask",
]
