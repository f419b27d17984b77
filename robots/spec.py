"""Small, import-light types that describe a robot setup (shared with `retarget/`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ArmSpec:
    """One arm: its joints, end-effector frame and gripper."""

    name: str  # "right" for a single arm; "left"/"right" for two
    joint_names: tuple[str, ...]
    ee_site: str  # site in both the scene and the kinematic model
    home_q: tuple[float, ...]
    gripper: str | None = None  # gripper name (same as the arm's) or None
    max_joint_velocity: float = 2.0  # [rad/s] used as the IK velocity limit
    hand: str = "right"  # which operator hand drives this arm


@dataclass(frozen=True)
class HandSpec:
    """A multi-fingered hand retargeted from the operator's fingertips (see retarget/dexterous.py).

    `palm_site` follows the WebXR wrist convention (−Z towards the fingers, +Y out of the back of
    the hand, thumb on −X for a right hand) with its origin where the operator's wrist would be, so
    operator fingertips in their wrist frame map onto it by one scale factor.
    """

    name: str  # "right" / "left"
    joint_names: tuple[str, ...]
    home_q: tuple[float, ...]
    palm_site: str
    fingertip_sites: tuple[tuple[str, str], ...]  # (finger, site): "thumb", "index", …
    size_finger: str = "middle"  # whose straight length (palm site → tip) sets the hand size
    hand: str = "right"  # which operator hand drives it
    arm: str | None = None  # the arm it is mounted on (solved in the same IK problem)
    max_joint_velocity: float = 8.0  # [rad/s]
    # Body-name groups the IK keeps from crossing through each other (thumb vs fingers).
    self_collision_pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = ()
    self_collision_distance: float = 0.002  # [m]
    # How many bodies of each finger, from the tip, the thumb–finger collision limits cover.
    guard_bodies: int = 3
    # A pinching pair's tip-task cost drops to 1 − pinch_relax × closeness: how much more the
    # pads meeting matters than where they meet.
    pinch_relax: float = 0.8
    # Pad site → pad site [m] when the two tips' collision geometry is `self_collision_distance`
    # apart (the pinch vector's target at contact).
    pad_contact_distance: float = 0.004
    # (finger, its flexion joints): what "open" and "closed" are measured on (tests, benchmarks).
    flexion_joints: tuple[tuple[str, tuple[str, ...]], ...] = ()
    # Finger side-to-side joints: a firmer posture prior (towards home) keeps them from
    # splaying or twisting to reach a fingertip target the flexion joints cannot.
    abduction_joints: tuple[str, ...] = ()
    abduction_posture_cost: float = 0.05
    # (joint, target [rad], cost at rest, cost while the operator's thumb opposes a finger):
    # posture-prior overrides, ramped between the two costs (FingerTargets.opposition). The
    # Allegro thumb's rotation joint needs one: at the weak default prior the fingertip targets
    # rotate it to its lower limit, from where the thumb cannot reach the ring (gap stuck at
    # 9 mm); a full-time firm prior cost fingertip accuracy in curl/point poses.
    posture_overrides: tuple[tuple[str, float, float, float], ...] = ()
    # Gain of the thumb–finger collision limits (fraction of the gap closable per tick).
    collision_gain: float = 0.85
    # [m] per IK step: a guarded thumb–finger pair found interpenetrating must come apart by
    # collision_gain × its depth this step, at most this much (0: it may only not go deeper, to
    # first order, as in mink). LEAP 5 mm. Off for the Allegro: at 5 mm its held fist → index
    # pinch comes out of 0.84 mm of overlap, but the simulated thumb–index pinch
    # (tests/test_setups.py) then ends with the tip sites 24 mm apart instead of 15 (side on).
    collision_recovery: float = 0.0
    # [m] per IK step: a guarded thumb–finger pair within `self_collision_distance` must come
    # back out by collision_gain × the shortfall, at most this much (0: it may only not close
    # further, to first order). A first-order row does not see a distance whose closest points
    # jump: the Allegro's near-parallel tip capsules (a large operator's index pinch, the tips
    # side by side) closed 0.5–0.7 mm in steps whose row said 0 and stayed 0.3–0.6 mm inside.
    # Off for the Allegro: at 0.5 mm the pose family's pinches end 2.0–2.7 mm apart, never
    # inside (0.35–0.43 mm without), but the simulated thumb–index pinch (tests/test_setups.py)
    # of `franka-allegro` and `kinova-allegro` then ends with the tip sites 25.5 mm apart
    # instead of < 16 (side on), as the collision recovery did. Never for the always-on pairs:
    # a held fist's thumb on the index's proximal box alternated 44 mrad a step across the kink.
    collision_restore: float = 0.0
    # Halve an IK step that drives a guarded thumb–finger pair > 0.5 mm into each other (see
    # ArmIK._integrate_guarded). Off for LEAP: its thumb slides past the index's boxes in a
    # fist → pinch and the halved steps took 2 s to settle instead of < 1 s.
    collision_backtrack: bool = False
    # Velocity damping of the hand joints (mink.DampingTask cost) while the operator's targets
    # are still (no fingertip target moved > 0.1 mm since the last tick); None: the IK's
    # moving-hand damping throughout. A held pose then converges in a few ticks instead of
    # creeping on for a second (the damping slows convergence only; the pose it settles in is
    # the same). Off for LEAP: its pinches then end 1.1–1.4 mm inside each other.
    held_damping_cost: float | None = None
    # Fingertip targets from the operator's bones each scaled to its robot segment (MCP → PIP
    # → DIP → pad, fingers with three `flexion_joints`) instead of the finger's base → tip
    # vector scaled as a whole: the robot's tip goes where it would be at the operator's own
    # bend angles. For a hand whose segments are proportioned unlike a human's (LEAP: 53 / 36 /
    # 46 mm) the whole-finger scaling reached the scaled fist tips at 55 % of its flexion range;
    # per segment, at the operator's 3.7 rad of a fist (60 %).
    segment_scaling: bool = False
    # Last flexion joint ≈ ratio × the one before (0 cost: off); see JointCouplingTask.
    dip_pip_ratio: float = 0.67
    coupling_cost: float = 0.05

    @property
    def fingers(self) -> tuple[str, ...]:
        return tuple(f for f, _ in self.fingertip_sites)


Mapping = Literal["ik", "stretch", "cartesian"]


@dataclass(frozen=True)
class RobotSpec:
    """A named setup: what the control loop, retargeting and status need to know."""

    setup: str
    description: str
    arms: tuple[ArmSpec, ...]
    control_rate_hz: float
    # Builds the robot-only MjModel used for IK (no floor, table or free objects).
    kinematic_model: Callable[[], mujoco.MjModel] = field(repr=False, compare=False)
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.5)
    cameras: tuple[str, ...] = ()
    hands: tuple[HandSpec, ...] = ()
    # "ik": end-effector targets through mink; "stretch": the paper's direct joint mapping;
    # "cartesian": no IK, the backend takes the end-effector targets (LIBERO's OSC_POSE).
    mapping: Mapping = "ik"
    # Groups of geoms (geom or body names in the kinematic model) kept apart by a mink
    # CollisionAvoidanceLimit.
    collision_pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = ()
    collision_min_distance: float = 0.03  # [m]
    # Per entry of `collision_pairs`: the distance kept between that pair's geoms [m] (None, or
    # fewer entries than pairs: `collision_min_distance`). Lets fingers come closer to each other
    # and to the table than the links do (xarm7-bimanual).
    collision_margins: tuple[float | None, ...] = ()
    # An arm's posture prior while it lags its target (ArmIK `lagging_posture_cost`): None keeps
    # the IK's one posture cost. xarm7-bimanual: arms crossing and coming back otherwise lock.
    lagging_posture_cost: float | None = None
    # What stands in for what, how the operator maps onto it (shown by `xrteach robots`, docs).
    notes: str = ""
    # The backend reports a task with a success check (`RobotState.task`): episodes record it
    # per frame (`next.success`) and end, kept, shortly after it first passes.
    task_success: bool = False
    # How episodes store `observation.state` / `action`: "joints" (positions + gripper
    # closures, joint targets) or "libero" (LeRobot's LIBERO datasets: 8-D end-effector state,
    # 7-D OSC_POSE delta action; robots/libero/dataset.py).
    dataset_layout: Literal["joints", "libero"] = "joints"

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Arm joints (in arm order), then hand joints: the order of `RobotState.q`."""
        arm = tuple(j for arm in self.arms for j in arm.joint_names)
        return arm + tuple(j for hand in self.hands for j in hand.joint_names)

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        return tuple(j for arm in self.arms for j in arm.joint_names)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @property
    def gripper_names(self) -> tuple[str, ...]:
        return tuple(arm.gripper for arm in self.arms if arm.gripper is not None)

    def arm(self, name: str) -> ArmSpec:
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise KeyError(
            f"setup {self.setup!r} has no arm {name!r}; arms: {[a.name for a in self.arms]}"
        )


@dataclass(frozen=True)
class EndEffectorPose:
    position: Array  # (3,) [m] in the robot base frame
    wxyz: Array  # (4,)


@dataclass(frozen=True)
class TaskState:
    """The task a simulation checks (LIBERO's benchmark tasks): its episode and success."""

    name: str  # "libero_90/0"
    language: str  # the instruction ("close the top drawer of the cabinet")
    episode: int  # counts resets (1 = the first episode since start)
    step: int  # the backend's steps since the episode began (LIBERO: control; sim: physics)
    success: bool  # the task's success check passed in this episode (it stays True)
    success_step: int = -1  # the step it first passed, -1 before
    init_state: int = -1  # the benchmark init state the episode started from (LIBERO), else -1
    # The seed the episode's start was drawn from (robots/scene_tasks.py `place_objects`;
    # LIBERO: the init state is the seed modulo their count); -1: the objects started where the
    # scene puts them (no --seed given).
    seed: int = -1
    # The action the backend applied at `step` (LIBERO: the 7-D OSC delta and gripper), if any.
    applied_action: Array | None = None
    # Poses of the scene's objects and fixtures [m, world frame]: for scripted operators.
    objects: dict[str, EndEffectorPose] = field(default_factory=dict)
    # Per object, the bodies in contact with it now (sorted names): why a check that counts
    # contacts (a pinch by exactly thumb and one finger) has not passed yet.
    touching: dict[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class RobotState:
    """A snapshot of the robot, taken by the backend's own thread."""

    t_ns: int  # time.monotonic_ns() when measured (this machine's clock)
    q: Array  # positions of `RobotSpec.joint_names` [rad or m]
    end_effectors: dict[str, EndEffectorPose]  # FK of the measured joints
    grippers: dict[str, float]  # measured closure, 0 open … 1 closed
    sim_time: float = 0.0  # [s] the simulation's clock; 0 for real robots
    # Velocities of `joint_names` [rad/s or m/s]; empty where the backend cannot measure them.
    dq: Array = field(default_factory=lambda: np.zeros(0))
    # The robot's own timestamp of this measurement [s] (libfranka's, the SDK's, sim time).
    robot_time_s: float = 0.0
    # Gripper widths [m] where the gripper reports one (Franka, xArm), per gripper.
    gripper_widths: dict[str, float] = field(default_factory=dict)
    # Fingertip positions [m] in the robot base frame, per hand and finger.
    fingertips: dict[str, dict[str, Array]] = field(default_factory=dict)
    # The task and its success check, where the backend has one (LIBERO).
    task: TaskState | None = None


@dataclass(frozen=True)
class RobotCommand:
    """Joint targets for every arm (order of `ArmSpec.joint_names`) and gripper closures."""

    arm_q: dict[str, Array]
    grippers: dict[str, float]
    hand_q: dict[str, Array] = field(default_factory=dict)  # order of `HandSpec.joint_names`
    # The end-effector targets the joints were solved for (drivers that stream Cartesian poses
    # use these; every backend must accept joint targets).
    ee_targets: dict[str, EndEffectorPose] = field(default_factory=dict)
    t_ns: int = 0  # time.monotonic_ns() when the control loop issued it
