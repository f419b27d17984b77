"""The control loop thread: newest hand frame → session → retarget → IK → robot command."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from retarget.arm import ClutchedArmMapper
from retarget.controller import SynergyHands
from retarget.dexterous import DexterousRetargeter, FingerTargets, HandGeometry
from retarget.filters import OneEuroFilter
from retarget.gripper import PinchGripper
from retarget.hand import pinch_distance
from retarget.ik import IKFailed
from retarget.safety import JumpGuard, limit_pose_step
from retarget.transforms import quat_to_mat, yaw_about_y
from robots.base import Robot, RobotHealth
from robots.spec import Array, EndEffectorPose, RobotCommand, RobotState
from server.config import Settings
from server.homing import HomingPlan, home_q
from server.inputs import (
    InputSelector,
    JointLimitMonitor,
    SideInput,
    controller_closure,
)
from server.mapping import Retargeter, make_retargeter
from server.protocol import ReceivedFrame
from server.session import Session, TeleopState
from server.slots import LatestSlot
from server.telemetry import Telemetry
from server.worker import make_realtime, start_thread

log = logging.getLogger(__name__)

MAX_FRAME_RATE_FACTOR = 4


class FrameSource(Protocol):
    """Where the loop takes the newest frame: a `LatestSlot` or the core's shared slot."""

    def get(self) -> tuple[ReceivedFrame | None, int]: ...

    def wait_newer(self, version: int, timeout: float) -> tuple[ReceivedFrame | None, int]: ...

    def wake(self) -> None: ...


@dataclass(frozen=True)
class ControlSnapshot:
    """What the control loop publishes once per tick; every observer reads only this.

    Status, twin, dashboard and recorder take the newest one from `ControlLoop.published`
    (a latest-value slot): they never read the loop's working attributes or wait for it.
    """

    t_ns: int  # time.monotonic_ns() of the tick
    tick: int
    state: RobotState  # the robot's newest measurement at the tick
    health: RobotHealth
    targets: Mapping[str, tuple[Array, Array]]  # end-effector (position, rotation matrix) per arm
    command: RobotCommand | None  # the newest command handed to the robot (None: none since home)
    last_error: str | None
    homing: bool  # a Home motion is being streamed
    # Per operator side: what drove it at this tick (server/inputs.py), and its status summary.
    inputs: Mapping[str, SideInput] = field(default_factory=dict)
    input_summary: Mapping[str, Mapping[str, object]] = field(default_factory=dict)


class SnapshotSource(Protocol):
    """Anything that hands out the newest `ControlSnapshot` (the loop, or the core process)."""

    def snapshot(self) -> ControlSnapshot: ...


def _wxyz(R: Array) -> Array:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


class ControlLoop:
    """Thread `control-loop`: runs at the setup's rate, woken early by each new frame.

    A new frame is processed as soon as it arrives (so the pipeline latency is the work, not the
    wait for a tick), but never more often than four times the control rate; with no new frame the loop
    still ticks at its rate for the watchdog. The robot is commanded only while engaged.
    """

    def __init__(
        self,
        robot: Robot,
        session: Session,
        frames: FrameSource,
        telemetry: Telemetry,
        settings: Settings,
    ) -> None:
        self.robot = robot
        self.session = session
        self.frames = frames
        self.telemetry = telemetry
        spec = robot.spec
        self.period_s = 1.0 / spec.control_rate_hz
        self.scheduling = "normal"  # how the loop's thread is scheduled (`make_realtime`)
        # "cartesian" (LIBERO): no kinematic model, no IK; the backend takes the EE targets.
        kinematic = spec.kinematic_model() if spec.mapping != "cartesian" else None
        # Targets → joint targets: arm IK, the Stretch's own mapping, or none (server/mapping.py).
        self.retargeter: Retargeter = make_retargeter(spec, kinematic, self.period_s)
        self.dexterous = {
            hand.name: DexterousRetargeter(hand, HandGeometry.measure(kinematic, hand))
            for hand in spec.hands
            if kinematic is not None
        }
        # Hand or controller per operator side, hold-to-move clutch (server/inputs.py).
        self.inputs = InputSelector(
            tuple(sorted({a.hand for a in spec.arms} | {h.hand for h in spec.hands})),
            hold_to_move=settings.controller_clutch == "hold",
        )
        self.synergy = SynergyHands(
            spec.hands, {h.name: self.dexterous[h.name].geometry for h in spec.hands}
        )
        sim = robot.sim  # "cartesian": the robot's own scene has the joint ranges, if any
        self.joint_limits = JointLimitMonitor(
            spec, kinematic if kinematic is not None else (sim.model if sim is not None else None)
        )
        self._sides: dict[str, SideInput] = self.inputs.current
        self._side_epochs: dict[str, int] = {}  # per arm: the input epoch it is anchored to
        self.mappers = {
            arm.name: ClutchedArmMapper(
                scale=session.scale,
                facing_operator=settings.facing_operator,
                workspace_min=spec.workspace_min,
                workspace_max=spec.workspace_max,
            )
            for arm in spec.arms
        }
        self.grippers = {
            arm.name: PinchGripper(settings.gripper_mode) for arm in spec.arms if arm.gripper
        }
        self.filters = {arm.name: OneEuroFilter() for arm in spec.arms} if settings.filter else None
        self.jump_guards = {arm.name: JumpGuard() for arm in spec.arms}
        self.max_ee_speed = settings.max_ee_speed
        self.max_ee_angular_speed = settings.max_ee_angular_speed
        self._last_command_ns = 0
        self.home_speed = settings.home_speed
        self._homing: HomingPlan | None = None
        self._home_requested = threading.Event()
        self._tick = 0
        self._closures = {arm.gripper: 0.0 for arm in spec.arms if arm.gripper}
        self._anchored_epoch = -1
        self._last_version = 0
        # The commanding tick's retarget, IK and command end times (the deadline attribution).
        self._stamps: tuple[int, int, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.targets: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.last_error: str | None = None
        # The newest command handed to the robot (None before the first one, or after a reset).
        self.last_command: RobotCommand | None = None
        self._health = robot.health()
        self._faults_seen = self._health.faults
        self.published: LatestSlot[ControlSnapshot] = LatestSlot()
        # Called with every published snapshot in the control thread (the core process copies
        # it into shared memory there); must be quick and must not raise.
        self.on_publish: Callable[[ControlSnapshot], None] | None = None

    # -- what observers read ----------------------------------------------------------------------
    def publish(self, now_ns: int) -> ControlSnapshot:
        snapshot = ControlSnapshot(
            t_ns=now_ns,
            tick=self._tick,
            state=self.robot.state(),
            health=self._health,
            targets=self.targets,
            command=self.last_command,
            last_error=self.last_error,
            homing=self._homing is not None,
            inputs=self._sides,
            input_summary=self.inputs.summary(),
        )
        self.published.put(snapshot)
        if self.on_publish is not None:
            self.on_publish(snapshot)
        return snapshot

    def snapshot(self) -> ControlSnapshot:
        """The newest published snapshot (one is made now if the loop has not ticked yet)."""
        snapshot, _ = self.published.get()
        return snapshot if snapshot is not None else self.publish(time.monotonic_ns())

    def forget_command(self) -> None:
        """The robot was put home outside the command path (sim reset): no old command stands."""
        self.last_command = None
        self.targets = {}

    def request_home(self) -> None:
        """Start the Home motion at the next tick (the caller paused the session)."""
        self._home_requested.set()
        self.frames.wake()

    def start(self, rt_priority: int = 0) -> None:
        """Start the loop's thread; `rt_priority` > 0 puts it under SCHED_FIFO where allowed."""
        self._stop.clear()
        self._health = self.robot.health()
        self._faults_seen = self._health.faults
        self.publish(time.monotonic_ns())
        self._thread = start_thread(self._run, "control-loop")
        assert self._thread.native_id is not None  # set once started
        self.scheduling = make_realtime(rt_priority, self._thread.native_id)

    def stop(self) -> None:
        self._stop.set()
        self.frames.wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    # -- one tick -----------------------------------------------------------------------------------
    def _anchor(self, received: ReceivedFrame) -> None:
        """Clutch in at the measured robot state and the current hand pose."""
        state = self.robot.state()
        spec = self.robot.spec
        arm_q, hand_q = {}, {}
        offset = 0
        for arm in spec.arms:
            n = len(arm.joint_names)
            arm_q[arm.name] = state.q[offset : offset + n]
            offset += n
        for hand in spec.hands:
            n = len(hand.joint_names)
            hand_q[hand.name] = state.q[offset : offset + n]
            offset += n
        self.retargeter.sync(state, arm_q, hand_q)
        frame = received.frame
        head_yaw = yaw_about_y(quat_to_mat(frame.head[3:7])) if frame.head_valid else 0.0
        for arm in spec.arms:
            side = self._sides[arm.hand]
            assert side.position is not None and side.rotation is not None
            p_hand, R_hand = side.position, side.rotation
            self._side_epochs[arm.name] = side.epoch
            p_ee, R_ee = self.retargeter.ee_pose(arm.name, state)
            mapper = self.mappers[arm.name]
            mapper.scale = self.session.scale
            mapper.set_anchor(p_hand, R_hand, p_ee, R_ee, head_yaw)
            self.retargeter.anchor(p_hand, R_hand, mapper.rotation_base_from_xr(head_yaw))
            if self.filters is not None:
                self.filters[arm.name].reset()
            self.targets[arm.name] = (p_ee, R_ee)
        self._anchored_epoch = self.session.anchor_epoch
        self._last_command_ns = 0

    def _reanchor_side(self, arm_name: str, side: SideInput) -> None:
        """One arm's input switched (hand ↔ controller) or its grip closed again: clutch in at
        its current target, so the end effector does not move at the switch."""
        assert side.position is not None and side.rotation is not None
        p_ee, R_ee = self.targets[arm_name]
        self.mappers[arm_name].reanchor(side.position, side.rotation, p_ee, R_ee)
        self.retargeter.reanchor(side.position, side.rotation)
        if self.filters is not None:
            self.filters[arm_name].reset()
        self._side_epochs[arm_name] = side.epoch

    def step(self, received: ReceivedFrame | None, is_new: bool, now_ns: int) -> bool:
        """Run one tick; returns True when the robot was commanded."""
        spec = self.robot.spec
        frame = received.frame if received is not None else None
        if is_new or frame is None:
            self._sides = self.inputs.update(frame)
        sides = self._sides
        tracked = frame is not None and all(sides[a.hand].tracked for a in spec.arms)
        if not self._robot_ok():
            return False
        self.session.watchdog(now_ns, tracked)
        if self._home_requested.is_set() or self._homing is not None:
            return self._home_tick(now_ns)
        if frame is not None and is_new:
            for hand in spec.hands:  # the first second of tracking measures the hand size
                hand_joints = frame.hand(hand.hand)
                if hand_joints is not None:
                    self.dexterous[hand.name].observe(hand_joints, now_ns / 1e9)
        if self.session.state is not TeleopState.ENGAGED or not is_new or not tracked:
            return False
        assert received is not None and frame is not None
        t_s = received.t_recv_ns / 1e9
        if self._anchored_epoch != self.session.anchor_epoch:
            for guard in self.jump_guards.values():
                guard.reset()  # a new clutch-in: where the hand was while paused is no jump
        usable = True
        for arm in spec.arms:
            side = sides[arm.hand]
            assert side.position is not None
            if self._side_epochs.get(arm.name) != side.epoch:
                self.jump_guards[arm.name].reset()  # a new input or re-grip is no jump
            guard = self.jump_guards[arm.name]
            jumps = guard.jumps
            ok, settled = guard.check(side.position, t_s)
            if guard.jumps != jumps:
                self.telemetry.wrist_jumped()
            usable &= ok
            if settled:  # the wrist jumped and has settled somewhere else: clutch in there
                self._anchored_epoch = -1
        if not usable:
            return False  # hold while a jumped wrist settles
        if self._anchored_epoch != self.session.anchor_epoch:
            self._anchor(received)
        for arm in spec.arms:
            if self._side_epochs.get(arm.name) != sides[arm.hand].epoch:
                self._reanchor_side(arm.name, sides[arm.hand])
        dt = self.period_s
        if self._last_command_ns:
            dt = min(2 * self.period_s, max(0.0, (now_ns - self._last_command_ns) / 1e9))
        targets = {}
        for arm in spec.arms:
            side = sides[arm.hand]
            p_prev, R_prev = self.targets[arm.name]
            if not side.clutched:  # hold-to-move: grip released, this arm holds
                targets[arm.name] = (p_prev, R_prev)
            else:
                assert side.position is not None and side.rotation is not None
                p, R = self.mappers[arm.name].target_in_base(side.position, side.rotation)
                if self.filters is not None:
                    p = self.filters[arm.name](p, t_s)
                targets[arm.name] = limit_pose_step(
                    p_prev,
                    R_prev,
                    p,
                    R,
                    max_speed=self.max_ee_speed,
                    max_angular_speed=self.max_ee_angular_speed,
                    dt=dt,
                )
            if arm.gripper is not None:  # the trigger of a controller, else the pinch
                closure = controller_closure(side)
                if closure is None and side.joints is not None:
                    closure = self.grippers[arm.name].update(pinch_distance(side.joints))
                if closure is not None:
                    self._closures[arm.gripper] = closure
        hand_targets: dict[str, FingerTargets] = {}
        for hand in spec.hands:
            side = sides[hand.hand]
            if side.controller is not None:  # trigger → power grasp
                hand_targets[hand.name] = self.synergy.targets(hand.name, side.controller.trigger)
            elif side.joints is not None:
                hand_targets[hand.name] = self.dexterous[hand.name].targets(side.joints)
        t_retargeted = time.monotonic_ns()
        try:
            scale = self.mappers[spec.arms[0].name].scale
            arm_q, hand_q = self.retargeter.solve(targets, hand_targets, sides, scale)
        except IKFailed as exc:
            self.telemetry.ik_failed()
            self.last_error = str(exc)
            return False  # hold: the robot keeps its last command
        t_ik = time.monotonic_ns()
        for arm in spec.arms:  # for the haptic limit pulse (docs/operator.md, controllers)
            q_arm = arm_q.get(arm.name)
            at_limit = self.mappers[arm.name].clipped or (
                q_arm is not None and self.joint_limits.near_limit(arm.name, q_arm)
            )
            self.inputs.set_limit(arm.hand, bool(at_limit and sides[arm.hand].clutched))
        self.targets = targets
        self._last_command_ns = now_ns
        command = RobotCommand(
            arm_q=arm_q,
            grippers=dict(self._closures),
            hand_q=hand_q,
            ee_targets={
                name: EndEffectorPose(position=p, wxyz=_wxyz(R)) for name, (p, R) in targets.items()
            },
            t_ns=now_ns,
        )
        if not self.session.send_if((TeleopState.ENGAGED,), lambda: self.robot.command(command)):
            return False  # paused or e-stopped while this tick computed: nothing is sent
        self.last_command = command  # read by the recorder (latest value, never blocks)
        t_cmd = time.monotonic_ns()
        self._stamps = (t_retargeted, t_ik, t_cmd)
        r = received
        self.telemetry.frame_commanded(
            (r.t_recv_ns, r.t_woke_ns, r.t_decoded_ns, r.t_posted_ns, now_ns)
            + (t_retargeted, t_ik, t_cmd)
        )
        return True

    def _parts(self, start: int, stepped: int, done: int) -> dict[str, float]:
        """How long each part of the tick that started at `start` took [ms] (MISS_STAGES)."""
        if self._stamps is None:
            return {"step": (stepped - start) / 1e6, "publish": (done - stepped) / 1e6}
        t_retargeted, t_ik, t_cmd = self._stamps
        return {
            "retarget": (t_retargeted - start) / 1e6,
            "ik": (t_ik - t_retargeted) / 1e6,
            "command": (t_cmd - t_ik) / 1e6,
            "step": (stepped - t_cmd) / 1e6,
            "publish": (done - stepped) / 1e6,
        }

    def _robot_ok(self) -> bool:
        """Read the robot's health; a new fault pauses teleop and stops homing. False: hold."""
        health = self._health = self.robot.health()
        if health.faults != self._faults_seen:
            self._faults_seen = health.faults
            what = health.fault_text or health.last_error or "robot fault"
            self.session.pause(f"robot fault: {what}")
            self.last_error = what
            self._abort_homing()
        if not health.ok:
            what = health.fault_text or health.last_error or "not connected"
            self.session.pause(f"robot fault: {what}")
            self._abort_homing()
            return False
        return True

    def _abort_homing(self) -> None:
        self._home_requested.clear()
        self._homing = None

    def _home_tick(self, now_ns: int) -> bool:
        """Stream one sample of the Home motion; engage or e-stop ends it."""
        if self.session.state in (TeleopState.ENGAGED, TeleopState.ESTOPPED):
            self._abort_homing()
            return False
        if self._home_requested.is_set():
            self._home_requested.clear()
            q_now = self.robot.state().q
            self._homing = HomingPlan(q_now, home_q(self.robot.spec), self.home_speed, now_ns)
        assert self._homing is not None
        q, done = self._homing.at(now_ns)
        spec = self.robot.spec
        arm_q: dict[str, Array] = {}
        hand_q: dict[str, Array] = {}
        offset = 0
        for arm in spec.arms:
            n = len(arm.joint_names)
            arm_q[arm.name] = q[offset : offset + n]
            offset += n
        for hand in spec.hands:
            n = len(hand.joint_names)
            hand_q[hand.name] = q[offset : offset + n]
            offset += n
        command = RobotCommand(
            arm_q=arm_q, grippers=dict(self._closures), hand_q=hand_q, t_ns=now_ns
        )
        if not self.session.send_if(
            (TeleopState.IDLE, TeleopState.PAUSED), lambda: self.robot.command(command)
        ):
            self._abort_homing()  # engaged or e-stopped since the check above
            return False
        self.last_command = command
        self.targets = {}
        if done:
            self._homing = None
            log.info("home motion done")
        return True

    def _run(self) -> None:
        period_ns = int(self.period_s * 1e9)
        # New frames are handled at most 4× the control rate (a flood must not eat the CPU); the
        # watchdog ticks in between do not count, or a frame landing just after one would wait.
        min_gap_ns = period_ns // MAX_FRAME_RATE_FACTOR
        last_tick = last_frame_tick = done = time.monotonic_ns()
        next_deadline = last_tick + period_ns
        parts: dict[str, float] = {}  # the tick before: how long each of its parts took [ms]
        while not self._stop.is_set():
            try:
                timeout = max(0.0, (next_deadline - time.monotonic_ns()) / 1e9)
                received, version = self.frames.wait_newer(self._last_version, timeout)
                now = time.monotonic_ns()
                is_new = version != self._last_version
                # When this tick should have started: its deadline, or its frame's post (after the
                # tick before, and after the flood throttle): later than that, it woke late.
                due = next_deadline
                if is_new and received is not None and received.t_posted_ns:
                    due = min(due, max(received.t_posted_ns, last_frame_tick + min_gap_ns))
                if is_new and now - last_frame_tick < min_gap_ns:
                    time.sleep((min_gap_ns - (now - last_frame_tick)) / 1e9)
                    received, version = self.frames.get()
                    now = time.monotonic_ns()
                if is_new:
                    last_frame_tick = now
                if self._stop.is_set():
                    break
                self._last_version = version
                missed = now > next_deadline + period_ns // 2  # tick came > 1.5 periods apart
                overran = ("wake", 0.0)
                if missed:
                    parts["wake"] = max(0, now - max(due, done)) / 1e6
                    overran = max(parts.items(), key=lambda kv: kv[1])
                self._stamps = None
                try:
                    self.step(received, is_new, now)
                except Exception as exc:  # a bug must hold the robot, not kill the loop
                    log.exception("control tick failed; the robot holds")
                    self.last_error = f"control tick failed: {exc}"
                    self.session.pause("internal error in the control loop (see server log)")
                stepped = time.monotonic_ns()
                self._tick += 1
                self.publish(now)
                done = time.monotonic_ns()
                self.telemetry.tick(
                    (now - last_tick) / 1e6, (done - now) / 1e6, missed, now, overran
                )
                parts = self._parts(now, stepped, done)
                last_tick = now
                next_deadline = now + period_ns
            except Exception as exc:  # outside the step (frames, publishing): same rule
                log.exception("control loop error; the robot holds")
                self.last_error = f"control loop error: {exc}"
                self.session.pause("internal error in the control loop (see server log)")
                self._stop.wait(self.period_s)
                next_deadline = time.monotonic_ns() + period_ns
