"""The paper's Stretch mapping: relative hand motion since engage → Stretch joint targets directly.

Operator axes (forward, left, up) come from the head yaw at engage, as for the arms:
- forward/back → telescoping arm extension; up/down → lift; left/right → base translation;
- wrist rotation since engage, as yaw (about up), pitch (about left) and roll (about forward)
  → wrist yaw, pitch and roll joints;
- the index–thumb pinch drives the gripper (the control loop's PinchGripper).

Signs are read from the model at home, so "forward" is wherever the arm extends and the base moves
the gripper the way the hand went. Targets are clipped to the joint ranges and to a per-tick step.
"""

from __future__ import annotations

import mujoco
import numpy as np
import numpy.typing as npt

from retarget.hand import wrist_pose
from robots.spec import RobotSpec

Array = npt.NDArray[np.float64]

# Order of the Stretch arm coordinates (see robots/stretch.py).
BASE, LIFT, EXTEND, YAW, PITCH, ROLL = range(6)
BASE_SPEED = 0.25  # [m/s] base translation at full thumbstick deflection


class StretchMapper:
    def __init__(self, spec: RobotSpec, model: mujoco.MjModel, *, dt: float) -> None:
        arm = spec.arms[0]
        self.names = arm.joint_names
        self.dt = dt
        self.max_step = np.array([0.3, 0.3, 0.3, 2.0, 2.0, 2.0]) * dt  # [m or rad] per tick
        lo, hi = [], []
        for name in self.names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                lo.append(model.jnt_range[jid, 0])
                hi.append(model.jnt_range[jid, 1])
            else:  # the telescoping tendon: its actuator's control range
                aid = int(model.actuator(name).id) if _has_actuator(model, name) else -1
                r = model.actuator_ctrlrange[aid] if aid >= 0 else (0.0, 0.52)
                lo.append(r[0])
                hi.append(r[1])
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.signs = self._signs(model, arm.home_q, arm.ee_site)
        self.q0 = np.array(arm.home_q, dtype=np.float64)
        self.q = self.q0.copy()
        self._p0 = np.zeros(3)
        self._R0 = np.eye(3)
        self._R_base_xr = np.eye(3)

    def _signs(self, model: mujoco.MjModel, home: tuple[float, ...], site: str) -> Array:
        """+1/−1 per coordinate so that operator motion and robot motion agree (from the model)."""
        data = mujoco.MjData(model)

        def site_pos(q: Array) -> Array:
            _set(model, data, self.names, q)
            mujoco.mj_kinematics(model, data)
            return data.site(site).xpos.copy()

        q = np.array(home, dtype=np.float64)
        d_ext = site_pos(q + np.eye(6)[EXTEND] * 0.05) - site_pos(q)
        forward = d_ext / np.linalg.norm(d_ext)
        up = np.array([0.0, 0.0, 1.0])
        left = np.cross(up, forward)
        d_base = site_pos(q + np.eye(6)[BASE] * 0.05) - site_pos(q)
        site_pos(q)
        signs = np.ones(6)
        signs[BASE] = np.sign(d_base @ left) or 1.0
        for idx, axis in ((YAW, up), (PITCH, left), (ROLL, forward)):
            jid = model.joint(self.names[idx]).id
            signs[idx] = np.sign(data.xaxis[jid] @ axis) or 1.0
        # Operator (forward, left, up) in the robot's world: the mapping rotates the operator's
        # yaw frame onto these axes.
        self.R_world_op = np.column_stack([forward, left, up])
        return signs

    def sync(self, q: Array) -> None:
        self.q0 = np.array(q[:6], dtype=np.float64)
        self.q = self.q0.copy()

    def set_anchor(self, p_xr_hand: Array, R_xr_hand: Array, R_base_xr: Array) -> None:
        """`R_base_xr` takes WebXR vectors into the operator's (forward, left, up) frame."""
        self._p0 = np.array(p_xr_hand, dtype=np.float64)
        self._R0 = np.array(R_xr_hand, dtype=np.float64)
        self._R_base_xr = np.array(R_base_xr, dtype=np.float64)

    def reanchor(self, p_xr_hand: Array, R_xr_hand: Array) -> None:
        """Clutch in again where the robot is now (a new input or a re-grip), same forward."""
        self.q0 = self.q.copy()
        self._p0 = np.array(p_xr_hand, dtype=np.float64)
        self._R0 = np.array(R_xr_hand, dtype=np.float64)

    def drive_base(self, rate: float) -> None:
        """Thumbstick: move the base along the operator's left (+) / right (−) at `rate` × the
        base speed (−1 … 1) for one tick; the arm mapping rides along."""
        step = float(np.clip(rate, -1.0, 1.0)) * BASE_SPEED * self.dt * self.signs[BASE]
        self.q0[BASE] = float(np.clip(self.q0[BASE] + step, self.lo[BASE], self.hi[BASE]))

    def solve(self, joints: Array, scale: float) -> dict[str, Array]:
        p, R = wrist_pose(joints)
        return self.solve_pose(p, R, scale)

    def solve_pose(self, p: Array, R: Array, scale: float) -> dict[str, Array]:
        """Joint targets for a driving pose (wrist or controller grip) in WebXR local-floor."""
        fwd, left, up = scale * (self._R_base_xr @ (p - self._p0))
        Rr = self._R_base_xr @ (R @ self._R0.T) @ self._R_base_xr.T  # rotation in (f, l, u)
        yaw = np.arctan2(Rr[1, 0], Rr[0, 0])
        pitch = np.arcsin(np.clip(-Rr[2, 0], -1.0, 1.0))
        roll = np.arctan2(Rr[2, 1], Rr[2, 2])
        delta = np.array([left, up, fwd, yaw, pitch, roll]) * self.signs
        target = np.clip(self.q0 + delta, self.lo, self.hi)
        self.q = self.q + np.clip(target - self.q, -self.max_step, self.max_step)
        return {"right": self.q.copy()}


def _has_actuator(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0


def _set(model: mujoco.MjModel, data: mujoco.MjData, names: tuple[str, ...], q: Array) -> None:
    for name, value in zip(names, q, strict=True):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            data.qpos[model.jnt_qposadr[jid]] = value
            continue
        tid = model.tendon(name).id
        adr, num = int(model.tendon_adr[tid]), int(model.tendon_num[tid])
        for k in range(num):
            data.qpos[model.jnt_qposadr[model.wrap_objid[adr + k]]] = value / num
