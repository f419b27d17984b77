"""Thread `twin-poses`: the robot's body poses sampled at up to 60 Hz while a page listens.

It reads copies only (the sim's locked `qpos` snapshot, or the measured joints of a real robot),
runs `mj_kinematics` on its own `MjData`, and encodes one `XRP1` message per change into a
newest-only slot. Each socket's sender (server/ws.py) takes the newest message when it is ready
for one, so a slow page gets fewer updates, never a backlog, and the control loop never waits.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from server.twin.poses import POSE_FLOATS, PoseEncoder
from server.twin.scene import SceneInfo
from server.worker import OBSERVER_NICE, Worker

if TYPE_CHECKING:
    from server.runtime import Runtime

RATE_HZ = 60.0
CHANGE_EPS = 1e-5  # [m] / quaternion units: smaller changes are not worth a message
IDLE_WAIT_S = 0.5


class PoseSource:
    def __init__(self, runtime: Runtime, info: SceneInfo, *, rate_hz: float = RATE_HZ) -> None:
        self.runtime = runtime
        self.info = info
        self.period_s = 1.0 / rate_hz
        self.model = info.model
        self.data = mujoco.MjData(self.model)
        self.encoder = PoseEncoder(info.scene_id, len(info.names), len(info.arms))
        sim = runtime.robot.sim
        self._snapshot = sim.qpos_snapshot if sim is not None else None
        self._qpos_of = []
        for i, name in enumerate(runtime.spec.joint_names):
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                self._qpos_of.append((i, int(self.model.jnt_qposadr[jid])))
        n = len(info.names)
        self._poses = np.zeros((n, POSE_FLOATS))
        self._last = np.full((n, POSE_FLOATS), np.inf)
        self._last_targets: list[Any] = []
        self._limits = np.zeros(n, dtype=np.uint8)
        self._seq = 0
        self._lock = threading.Lock()
        self._message: bytes | None = None
        self._version = 0
        self._listeners = 0
        self._wake = threading.Event()
        self._worker = Worker("twin-poses", self._run, join_timeout_s=2.0, nice=OBSERVER_NICE)
        self.messages = 0
        self.cpu_ns = 0  # thread CPU spent sampling and encoding

    # -- listeners (the socket senders) -------------------------------------------------------
    def subscribe(self) -> None:
        with self._lock:
            self._listeners += 1
        self._wake.set()

    def unsubscribe(self) -> None:
        with self._lock:
            self._listeners -= 1

    def latest(self) -> tuple[bytes | None, int]:
        """The newest message and its version (+1 per message)."""
        with self._lock:
            return self._message, self._version

    # -- sampling -------------------------------------------------------------------------------
    def sample(self) -> bool:
        """Take one snapshot; publish a message if anything moved. True when one was published."""
        t_cpu = time.thread_time_ns()
        d = self.data
        snap = self.runtime.control.snapshot()
        qpos = self._snapshot() if self._snapshot is not None else None
        if qpos is not None and len(qpos) == self.model.nq:
            d.qpos[:] = qpos
        else:
            q = snap.state.q
            for i, adr in self._qpos_of:
                d.qpos[adr] = q[i]
        mujoco.mj_kinematics(self.model, d)
        ids = self.info.body_ids
        poses = self._poses
        poses[:, :3] = d.xpos[ids]
        poses[:, 3:6] = d.xquat[ids, 1:]
        poses[:, 6] = d.xquat[ids, 0]
        targets: list[Any] = []
        all_targets = snap.targets
        for arm in self.info.arms:
            target = all_targets.get(arm.name)
            if target is None:
                targets.append(None)
                continue
            p, R = target
            wxyz = np.empty(4)
            mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
            targets.append(np.concatenate([p, wxyz[1:], wxyz[:1]]))
        moved = np.max(np.abs(poses - self._last), initial=0.0) > CHANGE_EPS
        if not moved and not self._targets_changed(targets):
            self.cpu_ns += time.thread_time_ns() - t_cpu
            return False
        self._last[:] = poses
        self._last_targets = targets
        self.info.limit_proximity(d.qpos, self._limits)
        message = self.encoder.encode(self._seq, time.time() * 1e3, poses, targets, self._limits)
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        with self._lock:
            self._message = message
            self._version += 1
        self.messages += 1
        self.cpu_ns += time.thread_time_ns() - t_cpu
        return True

    def _targets_changed(self, targets: list[Any]) -> bool:
        if len(targets) != len(self._last_targets):
            return True
        for a, b in zip(targets, self._last_targets, strict=True):
            if (a is None) != (b is None):
                return True
            if a is not None and np.max(np.abs(a - b)) > CHANGE_EPS:
                return True
        return False

    # -- the thread -----------------------------------------------------------------------------
    def start(self) -> None:
        self._worker.start()

    def stop(self) -> None:
        self._worker.request_stop()
        self._wake.set()  # an idle stream waits on this, not on the stop event
        self._worker.join()

    def _run(self, stop: threading.Event) -> None:
        next_t = time.monotonic()
        while not stop.is_set():
            if self._listeners <= 0:
                self._wake.wait(IDLE_WAIT_S)
                self._wake.clear()
                next_t = time.monotonic()
                continue
            self.sample()
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < -self.period_s:  # fell behind (machine busy): do not catch up
                next_t = time.monotonic()
            elif delay > 0:
                stop.wait(delay)

    def stats(self) -> dict[str, Any]:
        return {
            "messages": self.messages,
            "message_bytes": self.encoder.size,
            "cpu_ms": round(self.cpu_ns / 1e6, 2),
            "listeners": self._listeners,
        }
