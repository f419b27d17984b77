"""The control loop thread: newest hand frame → session → retarget → IK → robot command."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from retarget.arm import ClutchedArmMapper
from retarget.dexterous import DexterousRetargeter, FingerTargets, HandGeometry
from retarget.filters import OneEuroFilter
from retarget.gripper import PinchGripper
from retarget.hand import pinch_distance, wrist_pose
from retarget.ik import ArmIK, IKFailed
from retarget.safety import JumpGuard, limit_pose_step
from retarget.stretch import StretchMapper
from retarget.transforms import quat_to_mat, yaw_about_y
from robots.base import Robot
from robots.spec import RobotCommand
from server.config import Settings
from server.protocol import HandFrame
from server.session import Session, TeleopState
from server.slots import LatestSlot
from server.telemetry import Telemetry

log = logging.getLogger(__name__)

MAX_FRAME_RATE_FACTOR = 4


@dataclass(frozen=True)
class ReceivedFrame:
    """A validated frame with the server's monotonic timestamps [ns]."""

    frame: HandFrame
    t_recv_ns: int
    t_decoded_ns: int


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
        frames: LatestSlot[ReceivedFrame],
        telemetry: Telemetry,
        settings: Settings,
    ) -> None:
        self.robot = robot
        self.session = session
        self.frames = frames
        self.telemetry = telemetry
        spec = robot.spec
        self.period_s = 1.0 / spec.control_rate_hz
        kinematic = spec.kinematic_model()
        self.stretch: StretchMapper | None = None
        self.ik: ArmIK | None = None
        if spec.mapping == "stretch":
            self.stretch = StretchMapper(spec, kinematic, dt=self.period_s)
        else:
            self.ik = ArmIK(
                kinematic,
                spec.arms,
                dt=self.period_s,
                hands=spec.hands,
                collision_pairs=spec.collision_pairs,
                collision_min_distance=spec.collision_min_distance,
            )
        self.dexterous = {
            hand.name: DexterousRetargeter(hand, HandGeometry.measure(kinematic, hand))
            for hand in spec.hands
        }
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
        self._robot_resets = self._resets()
        self._closures = {arm.gripper: 0.0 for arm in spec.arms if arm.gripper}
        self._anchored_epoch = -1
        self._last_version = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.targets: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.last_error: str | None = None
        # The newest command handed to the robot (None before the first one, or after a reset).
        self.last_command: RobotCommand | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.frames.wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _resets(self) -> int:
        return int(getattr(self.robot, "resets", 0))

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
        if self.ik is not None:
            self.ik.sync(arm_q, hand_q)
        if self.stretch is not None:
            self.stretch.sync(state.q)
        frame = received.frame
        head_yaw = yaw_about_y(quat_to_mat(frame.head[3:7])) if frame.head_valid else 0.0
        for arm in spec.arms:
            joints = frame.hand(arm.hand)
            assert joints is not None
            p_hand, R_hand = wrist_pose(joints)
            if self.ik is not None:
                p_ee, R_ee = self.ik.ee_pose(arm.name)
            else:
                ee = state.end_effectors[arm.name]
                p_ee, R_ee = ee.position, quat_to_mat(ee.wxyz)
            mapper = self.mappers[arm.name]
            mapper.scale = self.session.scale
            mapper.set_anchor(p_hand, R_hand, p_ee, R_ee, head_yaw)
            if self.stretch is not None:
                self.stretch.set_anchor(p_hand, R_hand, mapper.rotation_base_from_xr(head_yaw))
            if self.filters is not None:
                self.filters[arm.name].reset()
            self.targets[arm.name] = (p_ee, R_ee)
        self._anchored_epoch = self.session.anchor_epoch
        self._last_command_ns = 0

    def step(self, received: ReceivedFrame | None, is_new: bool, now_ns: int) -> bool:
        """Run one tick; returns True when the robot was commanded."""
        spec = self.robot.spec
        frame = received.frame if received is not None else None
        tracked = frame is not None and all(frame.hand(a.hand) is not None for a in spec.arms)
        resets = self._resets()
        if resets != self._robot_resets:  # the sim went unstable and reset itself to home
            self._robot_resets = resets
            self.session.pause("the simulation became unstable and was reset to home")
            self.last_error = str(getattr(self.robot, "last_error", "robot reset"))
        self.session.watchdog(now_ns, tracked)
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
            joints = frame.hand(arm.hand)
            assert joints is not None
            ok, settled = self.jump_guards[arm.name].check(joints[0, :3], t_s)
            usable &= ok
            if settled:  # the wrist jumped and has settled somewhere else: clutch in there
                self._anchored_epoch = -1
        if not usable:
            return False  # hold while a jumped wrist settles
        if self._anchored_epoch != self.session.anchor_epoch:
            self._anchor(received)
        dt = self.period_s
        if self._last_command_ns:
            dt = min(2 * self.period_s, max(0.0, (now_ns - self._last_command_ns) / 1e9))
        targets = {}
        for arm in spec.arms:
            joints = frame.hand(arm.hand)
            assert joints is not None
            p_hand, R_hand = wrist_pose(joints)
            p, R = self.mappers[arm.name].target_in_base(p_hand, R_hand)
            if self.filters is not None:
                p = self.filters[arm.name](p, t_s)
            p_prev, R_prev = self.targets[arm.name]
            p, R = limit_pose_step(
                p_prev,
                R_prev,
                p,
                R,
                max_speed=self.max_ee_speed,
                max_angular_speed=self.max_ee_angular_speed,
                dt=dt,
            )
            targets[arm.name] = (p, R)
            if arm.gripper is not None:
                self._closures[arm.gripper] = self.grippers[arm.name].update(pinch_distance(joints))
        hand_targets: dict[str, FingerTargets] = {}
        for hand in spec.hands:
            hand_joints = frame.hand(hand.hand)
            assert hand_joints is not None
            hand_targets[hand.name] = self.dexterous[hand.name].targets(hand_joints)
        t_retargeted = time.monotonic_ns()
        hand_q = {}
        try:
            if self.stretch is not None:
                arm = spec.arms[0]
                joints = frame.hand(arm.hand)
                assert joints is not None
                arm_q = self.stretch.solve(joints, self.mappers[arm.name].scale)
            else:
                assert self.ik is not None
                arm_q = self.ik.solve(targets, hand_targets)
                hand_q = self.ik.hand_q()
        except IKFailed as exc:
            self.telemetry.ik_failed()
            self.last_error = str(exc)
            return False  # hold: the robot keeps its last command
        t_ik = time.monotonic_ns()
        self.targets = targets
        self._last_command_ns = now_ns
        command = RobotCommand(arm_q=arm_q, grippers=dict(self._closures), hand_q=hand_q)
        self.last_command = command  # read by the recorder (latest value, never blocks)
        self.robot.command(command)
        t_cmd = time.monotonic_ns()
        self.telemetry.frame_commanded(
            received.t_recv_ns, received.t_decoded_ns, t_retargeted, t_ik, t_cmd
        )
        return True

    def _run(self) -> None:
        period_ns = int(self.period_s * 1e9)
        # New frames are handled at most 4× the control rate (a flood must not eat the CPU); the
        # watchdog ticks in between do not count, or a frame landing just after one would wait.
        min_gap_ns = period_ns // MAX_FRAME_RATE_FACTOR
        last_tick = last_frame_tick = time.monotonic_ns()
        next_deadline = last_tick + period_ns
        while not self._stop.is_set():
            timeout = max(0.0, (next_deadline - time.monotonic_ns()) / 1e9)
            received, version = self.frames.wait_newer(self._last_version, timeout)
            now = time.monotonic_ns()
            is_new = version != self._last_version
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
            try:
                self.step(received, is_new, now)
            except Exception as exc:  # a bug must hold the robot, not kill the loop
                log.exception("control tick failed; the robot holds")
                self.last_error = f"control tick failed: {exc}"
                self.session.pause("internal error in the control loop (see server log)")
            done = time.monotonic_ns()
            self.telemetry.tick((now - last_tick) / 1e6, (done - now) / 1e6, missed)
            last_tick = now
            next_deadline = now + period_ns
