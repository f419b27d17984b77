"""The dashboard's 3-D scene: the robot from its MuJoCo geoms, the operator, targets and a grid.

Everything here runs in the dashboard's own thread and reads copies: a copy of the simulation's
`qpos` (or the measured joint positions) put through `mj_kinematics` on the dashboard's own
`MjData`, the newest operator frame from the runtime's slot, and the control loop's targets.
Only poses that changed are sent, one node per moving body.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import numpy.typing as npt

from server.geometry import BodyVisual, descendants, sphere_mesh, visual_bodies

if TYPE_CHECKING:
    import viser

    from server.runtime import Runtime

Array = npt.NDArray[np.float64]

# WebXR local-floor (+Y up, −Z forward) → MuJoCo world (+Z up, robot reaching along +X):
# x_w = −z_xr, y_w = −x_xr, z_w = y_xr. The operator then looks along +X like the robot, and
# OPERATOR_OFFSET puts their floor origin 0.6 m behind the robot base and 0.8 m down, so hands
# held at chest height (~1.2 m) appear just behind and above the base, beside the arm.
XR_TO_WORLD = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
OPERATOR_OFFSET = np.array([-0.6, 0.0, -0.8])
HAND_STALE_S = 1.0  # hide the hands when no frame came for this long

# WebXR joint order: 0 wrist, 1–4 thumb (metacarpal … tip), then index, middle, ring, pinky with
# five joints each (metacarpal, proximal, intermediate, distal, tip).
HAND_BONES = np.array(
    [(0, 1), (1, 2), (2, 3), (3, 4)]
    + [
        pair
        for start in (5, 10, 15, 20)
        for pair in [(0, start)] + [(start + k, start + k + 1) for k in range(4)]
    ]
)
HAND_COLORS = {"left": (40, 120, 255), "right": (255, 110, 30)}
GHOST_COLOR = (60, 220, 120)
POSE_EPS = 1e-5


def _mat_quat(R: Array) -> Array:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def _quat_mul(a: Array, b: Array) -> Array:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


XR_TO_WORLD_Q = _mat_quat(XR_TO_WORLD)


def xr_to_world(points: Array) -> Array:
    """(N, 3) WebXR positions → world positions (the dashboard's fixed operator placement)."""
    return np.asarray(points) @ XR_TO_WORLD.T + OPERATOR_OFFSET


@dataclass
class _Node:
    handle: Any
    last: Array  # the pose last sent: px py pz qw qx qy qz


class RobotScene:
    """Builds the scene once, then `update()` moves it (dashboard thread only)."""

    def __init__(self, server: viser.ViserServer, runtime: Runtime) -> None:
        self.server = server
        self.runtime = runtime
        robot = runtime.robot
        sim = robot.sim
        self.model: mujoco.MjModel = (
            sim.model if sim is not None else runtime.spec.kinematic_model()
        )
        self.data = mujoco.MjData(self.model)
        self._qpos_of = self._joint_qpos_addresses()
        self._snapshot = sim.qpos_snapshot if sim is not None else None
        self.bodies = visual_bodies(self.model)
        self._pull_state()
        scene = server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/grid", width=4.0, height=4.0, cell_size=0.1, position=(0, 0, 0.0005))
        self.robot_root = scene.add_frame("/robot", show_axes=False)
        self._nodes: dict[int, _Node] = {}
        for body in self.bodies:
            self._nodes[body.body_id] = self._add_body(f"/robot/{_safe(body.name)}", body)
        self._ee_sites = {
            arm.name: int(self.model.site(arm.ee_site).id) for arm in runtime.spec.arms
        }
        self.ee_frames = {
            arm: scene.add_frame(f"/ee/{arm}", axes_length=0.06, axes_radius=0.004)
            for arm in self._ee_sites
        }
        self.target_frames = {
            arm: scene.add_frame(
                f"/targets/{arm}", axes_length=0.1, axes_radius=0.006, visible=False
            )
            for arm in self._ee_sites
        }
        self.ghosts = {arm: self._add_ghost(arm, sid) for arm, sid in self._ee_sites.items()}
        self.hands_root = scene.add_frame("/hands", show_axes=False)
        sv, sf = sphere_mesh(rings=6, segments=8)
        self.hand_joints = {}
        self.hand_bones = {}
        for side, color in HAND_COLORS.items():
            self.hand_joints[side] = scene.add_batched_meshes_simple(
                f"/hands/{side}/joints",
                sv * 0.011,
                sf,
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (25, 1)),
                batched_positions=np.zeros((25, 3)),
                batched_colors=color,
                lod="off",
                cast_shadow=False,
                visible=False,
            )
            self.hand_bones[side] = scene.add_line_segments(
                f"/hands/{side}/bones",
                points=np.zeros((len(HAND_BONES), 2, 3)),
                colors=color,
                thickness=0.006,
                visible=False,
            )
        self.head = scene.add_frame(
            "/hands/head", axes_length=0.12, axes_radius=0.006, visible=False
        )
        self._frame_version = -1
        self._sent: dict[str, Array] = {}
        self._visible: dict[str, bool] = {}
        self._hands_visible = {"left": False, "right": False}
        self._flush_poses(force=True)

    # -- building --------------------------------------------------------------------------------
    def _joint_qpos_addresses(self) -> list[tuple[int, int]]:
        """(index in RobotState.q, qpos address) for every joint coordinate of the spec."""
        out = []
        for i, name in enumerate(self.runtime.spec.joint_names):
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                out.append((i, int(self.model.jnt_qposadr[jid])))
        return out

    def _add_batches(self, name: str, body: BodyVisual, **style: Any) -> None:
        scene = self.server.scene
        for k, b in enumerate(body.batches):
            colors = style.get("color")
            opac = style.get("opacity")
            opacities = None if opac is not None else np.array(b.opacities)
            if opacities is not None and np.all(opacities >= 0.999):
                opacities = None
            scene.add_batched_meshes_simple(
                f"{name}/{b.key}_{k}",
                b.vertices,
                b.faces,
                batched_wxyzs=np.array(b.wxyzs),
                batched_positions=np.array(b.positions),
                batched_scales=np.array(b.scales),
                batched_colors=colors if colors is not None else np.array(b.colors),
                batched_opacities=opacities,
                opacity=opac,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )

    def _add_body(self, name: str, body: BodyVisual) -> _Node:
        b = body.body_id
        pose = np.concatenate([self.data.xpos[b], self.data.xquat[b]])
        handle = self.server.scene.add_frame(
            name, show_axes=False, position=pose[:3], wxyz=pose[3:]
        )
        self._add_batches(name, body)
        return _Node(handle, pose if not body.static else np.full(7, np.inf))

    def _add_ghost(self, arm: str, site: int) -> Any:
        """A translucent copy of the end-effector body (and below it) placed at the IK target."""
        m, d = self.model, self.data
        ee_body = int(m.site_bodyid[site])
        # body poses relative to the site, from the current configuration
        R_site = d.site_xmat[site].reshape(3, 3)
        p_site = d.site_xpos[site]
        root = self.server.scene.add_frame(f"/ghost/{arm}", show_axes=False, visible=False)
        by_id = {bv.body_id: bv for bv in self.bodies}
        for b in descendants(m, ee_body):
            if b not in by_id:
                continue
            R_b = d.xmat[b].reshape(3, 3)
            rel_p = R_site.T @ (d.xpos[b] - p_site)
            rel_q = _mat_quat(R_site.T @ R_b)
            name = f"/ghost/{arm}/{_safe(by_id[b].name)}"
            self.server.scene.add_frame(name, show_axes=False, position=rel_p, wxyz=rel_q)
            self._add_batches(name, by_id[b], color=GHOST_COLOR, opacity=0.35)
        return root

    # -- updating --------------------------------------------------------------------------------
    def _pull_state(self) -> None:
        """Copy the newest configuration into the dashboard's own MjData and run kinematics."""
        qpos = self._snapshot() if self._snapshot is not None else None
        if qpos is not None and len(qpos) == self.model.nq:
            self.data.qpos[:] = qpos
        else:
            q = self.runtime.control.snapshot().state.q
            for i, adr in self._qpos_of:
                self.data.qpos[adr] = q[i]
        mujoco.mj_kinematics(self.model, self.data)

    def _flush_poses(self, force: bool = False) -> int:
        sent = 0
        for b, node in self._nodes.items():
            if not np.isfinite(node.last[0]) and not force:
                continue  # static body: posed at build time
            pose = np.concatenate([self.data.xpos[b], self.data.xquat[b]])
            if force or np.max(np.abs(pose - node.last)) > POSE_EPS:
                node.handle.position = pose[:3]
                node.handle.wxyz = pose[3:]
                if np.isfinite(node.last[0]):
                    node.last = pose
                sent += 1
        return sent

    def update(self) -> None:
        self._pull_state()
        self._flush_poses()
        self._update_frames()
        self._update_operator()

    def _update_frames(self) -> None:
        d = self.data
        for arm, sid in self._ee_sites.items():
            pose = np.concatenate([d.site_xpos[sid], _mat_quat(d.site_xmat[sid].reshape(3, 3))])
            self._move(self.ee_frames[arm], f"ee/{arm}", pose)
        targets = self.runtime.control.snapshot().targets
        for arm, frame in self.target_frames.items():
            target = targets.get(arm)
            ghost = self.ghosts[arm]
            if target is None:
                self._show(frame, f"target/{arm}", False)
                self._show(ghost, f"ghost/{arm}", False)
                continue
            p, R = target
            pose = np.concatenate([np.asarray(p, dtype=np.float64), _mat_quat(R)])
            self._move(frame, f"target/{arm}", pose)
            self._move(ghost, f"ghost/{arm}", pose)
            self._show(frame, f"target/{arm}", True)
            self._show(ghost, f"ghost/{arm}", True)

    def _move(self, handle: Any, key: str, pose: Array) -> None:
        """Send a pose only when it changed (every assignment is a message to every viewer)."""
        last = self._sent.get(key)
        if last is None or np.max(np.abs(pose - last)) > POSE_EPS:
            handle.position = pose[:3]
            handle.wxyz = pose[3:]
            self._sent[key] = pose

    def _show(self, handle: Any, key: str, visible: bool) -> None:
        if self._visible.get(key) != visible:
            handle.visible = visible
            self._visible[key] = visible

    def _update_operator(self) -> None:
        received, version = self.runtime.frames.get()
        stale = received is None or (time.monotonic_ns() - received.t_recv_ns) / 1e9 > HAND_STALE_S
        if stale:
            for side in HAND_COLORS:
                self._set_hand_visible(side, False)
            self.head.visible = False
            return
        assert received is not None
        if version == self._frame_version:
            return
        self._frame_version = version
        frame = received.frame
        for side in HAND_COLORS:
            joints = frame.hand(side)
            if joints is None:
                self._set_hand_visible(side, False)
                continue
            pts = xr_to_world(joints[:, :3])
            self.hand_joints[side].batched_positions = pts.astype(np.float32)
            self.hand_bones[side].points = pts[HAND_BONES].astype(np.float32)
            self._set_hand_visible(side, True)
        if frame.head_valid:
            self.head.position = xr_to_world(frame.head[None, :3])[0]
            self.head.wxyz = _quat_mul(XR_TO_WORLD_Q, frame.head[3:7])
            self.head.visible = True
        else:
            self.head.visible = False

    def _set_hand_visible(self, side: str, visible: bool) -> None:
        if self._hands_visible[side] != visible:
            self._hands_visible[side] = visible
            self.hand_joints[side].visible = visible
            self.hand_bones[side].visible = visible


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
