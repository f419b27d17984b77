"""MuJoCo simulation backend: physics stepped in its own thread at the model's timestep."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from robots.base import RobotHealth, SimAccess
from robots.realtime import start_thread
from robots.scene_tasks import SceneTask, place_objects, touching_names
from robots.spec import EndEffectorPose, RobotCommand, RobotSpec, RobotState, TaskState

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GripperDriver:
    """How one gripper maps closure (0 open … 1 closed) to its actuator and back."""

    actuator: str
    to_ctrl: Callable[[float], float]
    joint: str
    from_q: Callable[[float], float]


class SimulationUnstable(RuntimeError):
    """The physics state became non-finite; the sim resets to home."""


class MujocoSim:
    """A `Robot` backed by a MuJoCo scene. Thread `sim-physics` owns `data`; others use copies.

    It is its own `SimAccess` (`sim`): the model, `qpos` copies and the teleporting reset.
    """

    backend = "sim"

    def __init__(
        self,
        spec: RobotSpec,
        model: mujoco.MjModel,
        grippers: dict[str, GripperDriver],
        *,
        realtime: bool = True,
        task: SceneTask | None = None,
        seed: int | None = None,
    ) -> None:
        self.spec = spec
        self.model = model
        self.data = mujoco.MjData(model)
        # The scene's task and its success check (robots/scene_tasks.py), per episode.
        self.task = task
        self._episode = 0
        # The seed the task's objects were placed from this episode (None: where the scene puts
        # them); a reset without one takes the next (so a fresh server at `--seed S` starts S,
        # S+1, … like LIBERO's init states).
        self.seed = seed
        self._success_time = -1.0  # sim time of the first pass this episode, −1 before
        self._realtime = realtime
        self._grippers = grippers
        # `_lock`: `data` (the physics thread holds it for a whole chunk of steps). The control
        # thread never waits for that: commands go into `_ctrl` under `_ctrl_lock` (copied in at
        # each chunk's start, like a real controller's setpoint), and `state()` /
        # `qpos_snapshot()` return what the last chunk published. Order: `_lock`, then
        # `_ctrl_lock`.
        self._lock = threading.Lock()
        self._ctrl_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.resets = 0  # the sim reset itself home after going unstable (health().faults)
        self.last_error: str | None = None
        self.sim: SimAccess | None = self

        def qadr(name: str) -> int:
            return int(model.joint(name).qposadr[0])

        # A coordinate is a joint, or a fixed tendon (Stretch's telescoping arm: one actuator
        # drives four coupled slides); `_coordinates` reads them all from `data`.
        self._coord_kind = []
        self._coord_index = []
        for name in spec.joint_names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                self._coord_kind.append(0)
                self._coord_index.append(int(model.jnt_qposadr[jid]))
                continue
            tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, name)
            if tid < 0:
                raise ValueError(f"setup {spec.setup!r}: no joint or tendon named {name!r}")
            self._coord_kind.append(1)
            self._coord_index.append(tid)
        self._joint_qadr = np.array(
            [i for k, i in zip(self._coord_kind, self._coord_index, strict=True) if k == 0],
            dtype=int,
        )
        self._all_joints = all(k == 0 for k in self._coord_kind)
        # Velocities: a joint's dof, or the tendon's own velocity.
        self._coord_vel = [
            int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])
            if k == 0
            else i
            for name, k, i in zip(
                spec.joint_names, self._coord_kind, self._coord_index, strict=True
            )
        ]
        self._arm_actuators: dict[str, np.ndarray] = {}
        for arm in spec.arms:
            ids = [self._actuator_for_joint(j) for j in arm.joint_names]
            self._arm_actuators[arm.name] = np.array(ids, dtype=int)
        self._hand_actuators = {
            hand.name: np.array([self._actuator_for_joint(j) for j in hand.joint_names], dtype=int)
            for hand in spec.hands
        }
        self._tip_site_ids = {
            hand.name: {f: int(model.site(site).id) for f, site in hand.fingertip_sites}
            for hand in spec.hands
        }
        self._gripper_ids = {
            name: (int(model.actuator(g.actuator).id), qadr(g.joint))
            for name, g in grippers.items()
        }
        self._ee_site_ids = {arm.name: int(model.site(arm.ee_site).id) for arm in spec.arms}
        self._ctrl = np.zeros(model.nu)
        self._state: RobotState | None = None
        self._qpos = np.zeros(model.nq)  # `data.qpos` as of the last publish
        self._bad_warnings = 0
        self._home()

    def _actuator_for_joint(self, joint: str) -> int:
        """The actuator driving a joint (or a tendon of that name)."""
        m = self.model
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
        trn, oid = (mujoco.mjtTrn.mjTRN_JOINT, jid)
        if jid < 0:
            trn = mujoco.mjtTrn.mjTRN_TENDON
            oid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, joint)
        for i in range(m.nu):
            if m.actuator_trntype[i] == trn and m.actuator_trnid[i, 0] == oid:
                return i
        raise ValueError(f"no actuator drives {joint!r} in setup {self.spec.setup!r}")

    def _set_coordinate(self, name: str, value: float) -> None:
        """Put one coordinate at `value` (a fixed tendon: its joints share the length equally)."""
        m = self.model
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            self.data.qpos[m.jnt_qposadr[jid]] = value
            return
        tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, name)
        adr, num = int(m.tendon_adr[tid]), int(m.tendon_num[tid])
        coefs = m.wrap_prm[adr : adr + num]
        for k in range(num):
            joint_id = int(m.wrap_objid[adr + k])
            self.data.qpos[m.jnt_qposadr[joint_id]] = value / (num * coefs[k])

    def _velocities(self) -> np.ndarray:
        d = self.data
        return np.array(
            [
                d.qvel[i] if k == 0 else d.ten_velocity[i]
                for k, i in zip(self._coord_kind, self._coord_vel, strict=True)
            ]
        )

    def _coordinates(self) -> np.ndarray:
        d = self.data
        if self._all_joints:
            return d.qpos[self._joint_qadr].copy()
        return np.array(
            [
                d.qpos[i] if k == 0 else d.ten_length[i]
                for k, i in zip(self._coord_kind, self._coord_index, strict=True)
            ]
        )

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = start_thread(self._run, "sim-physics")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def reset(self, seed: int | None = None) -> None:
        """Robot home, the task's objects where `seed` places them (None: the next seed, or where
        the scene puts them when no seed was ever given)."""
        with self._lock:
            if seed is not None:
                self.seed = seed
            elif self.seed is not None:
                self.seed += 1
            self._home()

    def halt(self) -> None:
        """Hold where the robot is now: the measured joints become the targets."""
        with self._lock, self._ctrl_lock:
            q = self._coordinates()
            offset = 0
            for arm in self.spec.arms:
                n = len(arm.joint_names)
                self._ctrl[self._arm_actuators[arm.name]] = q[offset : offset + n]
                offset += n
            for hand in self.spec.hands:
                n = len(hand.joint_names)
                self._ctrl[self._hand_actuators[hand.name]] = q[offset : offset + n]
                offset += n

    def health(self) -> RobotHealth:
        # A sim is always connected; an unstable step resets it home by itself (counted).
        return RobotHealth(connected=True, faults=self.resets, last_error=self.last_error)

    def recover(self) -> None:
        """Nothing to clear: the sim recovers from instability itself."""

    def _home(self) -> None:
        """Home configuration, objects where `self.seed` places them, grippers open (caller
        holds the lock)."""
        mujoco.mj_resetData(self.model, self.data)  # also zeroes MuJoCo's warning counters
        if self.task is not None and self.seed is not None:
            place_objects(self.model, self.data, self.task, self.seed)
        self._episode += 1
        self._success_time = -1.0
        self._bad_warnings = 0
        with self._ctrl_lock:
            for arm in self.spec.arms:
                for j, q in zip(arm.joint_names, arm.home_q, strict=True):
                    self._set_coordinate(j, q)
                self._ctrl[self._arm_actuators[arm.name]] = arm.home_q
            for hand in self.spec.hands:
                for j, q in zip(hand.joint_names, hand.home_q, strict=True):
                    self._set_coordinate(j, q)
                self._ctrl[self._hand_actuators[hand.name]] = hand.home_q
            for name, g in self._grippers.items():
                self._ctrl[self._gripper_ids[name][0]] = g.to_ctrl(0.0)
            self.data.ctrl[:] = self._ctrl
        mujoco.mj_forward(self.model, self.data)
        self._publish()

    # -- the Robot API ------------------------------------------------------------------------------
    def state(self) -> RobotState:
        state = self._state  # published whole by the physics thread: no lock, no wait
        assert state is not None
        return state

    def qpos_snapshot(self) -> np.ndarray:
        """A copy of the whole `qpos` as of the last step (the dashboard's own kinematics)."""
        return self._qpos.copy()

    def command(self, command: RobotCommand) -> None:
        with self._ctrl_lock:
            for arm, q in command.arm_q.items():
                self._ctrl[self._arm_actuators[arm]] = q
            for hand, q in command.hand_q.items():
                self._ctrl[self._hand_actuators[hand]] = q
            for name, closure in command.grippers.items():
                actuator_id, _ = self._gripper_ids[name]
                self._ctrl[actuator_id] = self._grippers[name].to_ctrl(closure)

    # -- physics thread -----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance `n` physics steps now (the thread calls this; tests may too when not started)."""
        with self._lock:
            with self._ctrl_lock:
                self.data.ctrl[:] = self._ctrl
            t_before = self.data.time
            mujoco.mj_step(self.model, self.data, nstep=n)
            # MuJoCo resets the data itself when it meets a bad value (and warns); a non-finite
            # state can also survive a step. Either way: home, counted, with a clear error.
            warnings = self._bad_state_warnings()
            if (
                warnings != self._bad_warnings
                or not np.isfinite(self.data.qpos).all()
                or not np.isfinite(self.data.qvel).all()
            ):
                self._bad_warnings = warnings
                self.resets += 1
                self.last_error = (
                    f"simulation became unstable at t={t_before:.3f} s (NaN or huge state); "
                    "reset to home"
                )
                log.error(self.last_error)
                self._home()
                return
            self._publish()

    def _bad_state_warnings(self) -> int:
        w = self.data.warning
        return sum(
            int(w[k].number)
            for k in (
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQACC,
            )
        )

    def _publish(self) -> None:
        d = self.data
        ees = {}
        for arm, sid in self._ee_site_ids.items():
            R = d.site_xmat[sid].reshape(3, 3)
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, R.reshape(9))
            ees[arm] = EndEffectorPose(position=d.site_xpos[sid].copy(), wxyz=q)
        grippers = {
            name: self._grippers[name].from_q(float(d.qpos[qadr]))
            for name, (_, qadr) in self._gripper_ids.items()
        }
        tips = {
            hand: {f: d.site_xpos[sid].copy() for f, sid in sites.items()}
            for hand, sites in self._tip_site_ids.items()
        }
        self._qpos = d.qpos.copy()
        self._state = RobotState(
            t_ns=time.monotonic_ns(),
            q=self._coordinates(),
            end_effectors=ees,
            grippers=grippers,
            sim_time=float(d.time),
            fingertips=tips,
            robot_time_s=float(d.time),
            dq=self._velocities(),
            task=self._task_state(),
        )

    def _task_state(self) -> TaskState | None:
        task = self.task
        if task is None:
            return None
        d = self.data
        if self._success_time < 0 and task.check(self.model, d):
            self._success_time = float(d.time)
        dt = float(self.model.opt.timestep)
        return TaskState(
            name=task.name,
            language=task.language,
            episode=self._episode,
            seed=-1 if self.seed is None else self.seed,
            step=round(d.time / dt),
            success=self._success_time >= 0,
            success_step=round(self._success_time / dt) if self._success_time >= 0 else -1,
            objects={
                name: EndEffectorPose(
                    position=d.xpos[self.model.body(name).id].copy(),
                    wxyz=d.xquat[self.model.body(name).id].copy(),
                )
                for name in task.objects
            },
            touching={name: touching_names(self.model, d, name) for name in task.objects},
        )

    def _run(self) -> None:
        dt = float(self.model.opt.timestep)
        chunk = max(1, round(0.004 / dt))  # step in ~4 ms chunks: cheap pacing, fine resolution
        t0 = time.monotonic()
        sim_t0 = self.data.time
        while not self._stop.is_set():
            if self._realtime:
                lag = (time.monotonic() - t0) - (self.data.time - sim_t0)
                if lag < 0:
                    time.sleep(min(-lag, 0.01))
                    continue
                if lag > 0.25:  # fell far behind (machine busy): do not try to catch up
                    t0 = time.monotonic()
                    sim_t0 = self.data.time
                n = max(1, min(int(lag / dt), 4 * chunk))
            else:
                n = chunk
            try:
                self.step(n)
            except Exception:  # never let one bad step kill the thread silently
                log.exception("physics step failed; resetting the simulation")
                with self._lock:
                    self.resets += 1
                    self.last_error = "physics step raised; reset to home"
                    self._home()
            if self.data.time < sim_t0:  # reset happened
                t0 = time.monotonic()
                sim_t0 = self.data.time
