"""What the twin shows of a setup: its bodies, arms and joint limits, and the scene's identity.

`SceneInfo` is cheap (no meshes are converted): it fixes the body order shared by the GLB's
nodes, the pose messages and `GET /api/scene`, so the three always agree.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from robots.spec import RobotSpec
from server.geometry import BodyVisual, descendants, geom_label, visual_bodies

log = logging.getLogger(__name__)

EXPORT_VERSION = 2  # bump when the GLB's content changes for the same model (invalidates caches)
# Menagerie's visual meshes run to 15 000 triangles each (the Panda: 135 000 in all). A headset, and
# SwiftShader in the tests, draw the twin far faster with each mesh decimated to this many (the
# Panda: ~31 000, 1.8 MB); the silhouette stays within a few millimetres. Part of the cache key.
MAX_MESH_FACES = 1000
LIMIT_MARGIN = 0.1  # a joint within this fraction of its range of a limit tints its link


def safe_name(name: str) -> str:
    """A node name that glTF loaders keep as is (three.js drops `.`, `:`, `/`, `[`, `]`)."""
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)


@dataclass(frozen=True)
class ArmInfo:
    name: str
    body: int  # index into SceneInfo.bodies: the body carrying the end-effector site
    site_pos: tuple[float, float, float]  # the site in that body's frame [m]
    site_xyzw: tuple[float, float, float, float]
    ghost: tuple[int, ...]  # indices of that body and the bodies below it (the ghost's parts)


@dataclass(frozen=True)
class LimitedJoint:
    body: int  # index into SceneInfo.bodies
    qpos_adr: int
    lo: float
    hi: float


class SceneInfo:
    """The body list (order = pose message order = GLB node order) and what goes with it."""

    def __init__(self, model: mujoco.MjModel, spec: RobotSpec) -> None:
        self.model = model
        self.spec = spec
        self.skipped: list[str] = []

        def skipped(g: int, reason: str) -> None:
            line = f"{geom_label(model, g)}: {reason}"
            self.skipped.append(line)
            log.warning("twin (%s): left out %s", spec.setup, line)

        visuals = {bv.body_id: bv for bv in visual_bodies(model, on_skip=skipped)}
        ee_bodies = {int(model.site(arm.ee_site).bodyid[0]) for arm in spec.arms}
        ids = sorted(set(visuals) | ee_bodies)
        self.body_ids = np.array(ids, dtype=int)
        index = {b: i for i, b in enumerate(ids)}
        self.visuals: list[BodyVisual | None] = [visuals.get(b) for b in ids]
        names: list[str] = []
        for b in ids:
            raw = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            name = safe_name(raw)
            # "world" is the GLB writer's own root frame (trimesh): the world body needs another name.
            if name in names or name == "world":
                name = f"{name}_{b}"
            names.append(name)
        self.names = names
        self.static = [
            int(model.body_weldid[b]) == 0 and int(model.body_mocapid[b]) < 0 for b in ids
        ]
        self.arms: list[ArmInfo] = []
        for arm in spec.arms:
            site = model.site(arm.ee_site)
            body = int(site.bodyid[0])
            q = np.asarray(site.quat, dtype=np.float64)
            self.arms.append(
                ArmInfo(
                    name=arm.name,
                    body=index[body],
                    site_pos=(float(site.pos[0]), float(site.pos[1]), float(site.pos[2])),
                    site_xyzw=(float(q[1]), float(q[2]), float(q[3]), float(q[0])),
                    ghost=tuple(index[d] for d in descendants(model, body) if d in visuals),
                )
            )
        arm_joints = {j for arm in spec.arms for j in arm.joint_names}
        self.limited: list[LimitedJoint] = []
        for j in range(model.njnt):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            body = int(model.jnt_bodyid[j])
            if name not in arm_joints or body not in index or not model.jnt_limited[j]:
                continue
            lo, hi = (float(v) for v in model.jnt_range[j])
            self.limited.append(LimitedJoint(index[body], int(model.jnt_qposadr[j]), lo, hi))
        self.digest = self._digest()
        self.scene_id = int.from_bytes(bytes.fromhex(self.digest[:8]), "little")

    def _digest(self) -> str:
        """A hash of everything the GLB is made of (the cache key, and `scene_id`)."""
        h = hashlib.sha256(
            f"xrteach-twin-{EXPORT_VERSION}-{MAX_MESH_FACES}:{self.spec.setup}".encode()
        )
        for name, visual in zip(self.names, self.visuals, strict=True):
            h.update(name.encode())
            for batch in visual.batches if visual is not None else ():
                h.update(batch.key.encode())
                h.update(np.ascontiguousarray(batch.vertices).tobytes())
                h.update(np.ascontiguousarray(batch.faces).tobytes())
                for arr in (batch.positions, batch.wxyzs, batch.scales, batch.colors):
                    h.update(np.ascontiguousarray(arr).tobytes())
                h.update(np.asarray(batch.opacities).tobytes())
        return h.hexdigest()

    def limit_proximity(self, qpos: npt.NDArray[np.float64], out: npt.NDArray[np.uint8]) -> None:
        """Per body, 0 (all its arm joints far from their limits) … 255 (one at a limit)."""
        out[:] = 0
        for lj in self.limited:
            margin = LIMIT_MARGIN * (lj.hi - lj.lo)
            if margin <= 0:
                continue
            q = float(qpos[lj.qpos_adr])
            near = 1.0 - min(q - lj.lo, lj.hi - q) / margin
            if near > 0:
                out[lj.body] = max(int(out[lj.body]), min(255, round(255 * near)))

    def describe(self) -> dict[str, Any]:
        """`GET /api/scene`: how to read the GLB and the pose messages."""
        return {
            "setup": self.spec.setup,
            "scene_id": self.scene_id,
            "glb": "/api/scene.glb",
            "frame": "mujoco_world",  # +Z up; the robot base frame of a sim scene
            "bodies": [
                {"name": n, "static": s} for n, s in zip(self.names, self.static, strict=True)
            ],
            "arms": [
                {
                    "name": a.name,
                    "body": a.body,
                    "site": {"position": list(a.site_pos), "xyzw": list(a.site_xyzw)},
                    "ghost": list(a.ghost),
                }
                for a in self.arms
            ],
            "workspace": {
                "min": list(self.spec.workspace_min),
                "max": list(self.spec.workspace_max),
            },
            "skipped": list(self.skipped),
        }
