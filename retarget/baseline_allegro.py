"""The reference system's Allegro mapping, reimplemented from its description (benchmark baseline).

Only the maths described in docs/robots.md ("How this differs from the reference") is
reproduced, so both retargeters can be measured on the same input; nothing here is used for teleoperation.

- Hand basis: wrist at the origin; i, p = index and pinky knuckles; Y = n(i+p), Z = n(i×p),
  X = n(Y×Z) (not orthonormalised, exactly as described).
- Index/middle/ring flexion (joints 1–3): the angle between consecutive bones of the chain
  [wrist, knuckle, PIP, DIP, tip], ×1.1.
- Abduction (joint 0): the angle of 1-D vectors (x coordinates only) — so 0 or π — times 0.02
  (index, middle) or 0.05 (ring), signed by a slope test: quantised, as in the reference.
- Thumb: the tip's (x, y) in the hand basis is snapped into a calibration quad and mapped by a
  perspective transform onto a robot (y, z) quad; the tip's z maps linearly onto robot x ∈
  [0.054, 0.117] m; an IK on the thumb chain alone (seeded with the current joints) gives its
  joints. The reference ships its quads as calibration files we do not have: here the caller
  gives four calibration poses' thumb tips and the robot (y, z) points they should map to (the
  benchmark uses the scaled operator thumb tips themselves: an ideal calibration, the most
  favourable choice for the baseline).
- Per-tick clipping of each joint's change relative to the measured joints: 0.05 rad abduction,
  0.2 rad flexion; thumb 0.2 / 0.1 / 0.2 / 0.2 rad.
"""

from __future__ import annotations

import mujoco
import numpy as np
import numpy.typing as npt

from retarget.hand import Joint

Array = npt.NDArray[np.float64]

_CHAINS = {
    "index": (0, 6, 7, 8, 9),
    "middle": (0, 11, 12, 13, 14),
    "ring": (0, 16, 17, 18, 19),
}
_ABDUCTION_SCALE = {"index": 0.02, "middle": 0.02, "ring": 0.05}
_FINGER_CLIP = np.array([0.05, 0.2, 0.2, 0.2])
_THUMB_CLIP = np.array([0.2, 0.1, 0.2, 0.2])
THUMB_X_RANGE = (0.054, 0.117)  # [m] robot thumb-tip x for the tip's z range


def _n(v: Array) -> Array:
    return np.asarray(v / np.linalg.norm(v))


def _angle(a: Array, b: Array) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def hand_basis_coords(positions: Array) -> Array:
    """(25, 3) joint positions in the reference's hand basis (rows of the basis as in the notes)."""
    local = positions - positions[Joint.WRIST]
    i, p = local[Joint.INDEX_PHALANX_PROXIMAL], local[Joint.PINKY_PHALANX_PROXIMAL]
    y = _n(i + p)
    z = _n(np.cross(i, p))
    x = _n(np.cross(y, z))
    return np.asarray(local @ np.column_stack([x, y, z]))


def _homography(src: Array, dst: Array) -> Array:
    """3×3 perspective transform taking 4 src points onto 4 dst points (DLT)."""
    rows = []
    for (x, y), (u, v) in zip(src, dst, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -u * x, -u * y, -u])
        rows.append([0, 0, 0, x, y, 1, -v * x, -v * y, -v])
    _, _, vt = np.linalg.svd(np.array(rows, dtype=np.float64))
    H = vt[-1].reshape(3, 3)
    return np.asarray(H / H[2, 2])


def _snap_into_quad(pt: Array, quad: Array) -> Array:
    """The point itself when inside the convex quad, else its nearest point on the boundary."""
    inside = True
    for k in range(4):
        a, b = quad[k], quad[(k + 1) % 4]
        if (b[0] - a[0]) * (pt[1] - a[1]) - (b[1] - a[1]) * (pt[0] - a[0]) < 0:
            inside = False
    if inside:
        return pt
    best, best_d = pt, np.inf
    for k in range(4):
        a, b = quad[k], quad[(k + 1) % 4]
        t = float(np.clip(np.dot(pt - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0))
        c = a + t * (b - a)
        d = float(np.linalg.norm(pt - c))
        if d < best_d:
            best, best_d = c, d
    return best


def _ccw_order(quad: Array) -> npt.NDArray[np.intp]:
    c = quad.mean(axis=0)
    return np.argsort(np.arctan2(quad[:, 1] - c[1], quad[:, 0] - c[0]))


class ReferenceAllegroMapping:
    """Operator joints → 16 Allegro joint targets, as the reference computes them."""

    def __init__(
        self,
        model: mujoco.MjModel,
        joint_names: tuple[str, ...],
        thumb_tip_site: str,
        palm_body: str,
        human_thumb_quad: Array,
        robot_thumb_quad: Array,
        human_thumb_z_range: tuple[float, float],
    ) -> None:
        """Quads: four corresponding (x, y) human-basis and (y, z) robot-palm thumb points."""
        self.model = model
        self.data = mujoco.MjData(model)
        self._qadr = np.array([model.joint(j).qposadr[0] for j in joint_names], dtype=int)
        self._dof = np.array([model.joint(j).dofadr[0] for j in joint_names], dtype=int)
        self._range = np.array([model.jnt_range[model.joint(j).id] for j in joint_names])
        self._tip = int(model.site(thumb_tip_site).id)
        self._palm = int(model.body(palm_body).id)
        self.q = np.zeros(16)
        human = np.asarray(human_thumb_quad, dtype=np.float64)
        order = _ccw_order(human)
        self.human_quad = human[order]
        self.robot_quad = np.asarray(robot_thumb_quad, dtype=np.float64)[order]
        self.human_z = human_thumb_z_range
        self.H = _homography(self.human_quad, self.robot_quad)

    def thumb_tip_palm(self, q: Array) -> Array:
        """Robot thumb tip [m] in the palm body frame at hand joints `q`."""
        return self._thumb_tip_palm(q)

    def _thumb_tip_palm(self, q: Array) -> Array:
        self.data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        R = self.data.xmat[self._palm].reshape(3, 3)
        return np.asarray(R.T @ (self.data.site_xpos[self._tip] - self.data.xpos[self._palm]))

    def reset(self, q: Array | None = None) -> None:
        self.q = np.zeros(16) if q is None else np.array(q, dtype=np.float64)

    def __call__(self, joints: Array, measured_q: Array | None = None) -> Array:
        measured = self.q if measured_q is None else measured_q
        h = hand_basis_coords(joints[:, :3])
        target = measured.copy()
        for k, (finger, chain) in enumerate(_CHAINS.items()):
            pts = h[list(chain)]
            bones = np.diff(pts, axis=0)
            flex = [1.1 * _angle(bones[b], bones[b + 1]) for b in range(3)]
            # The reference's bug: `calculate_angle` on 1-D (x-only) vectors gives 0 or π.
            ax, bx = bones[0][:1], bones[1][:1]
            one_d = 0.0 if ax[0] * bx[0] >= 0 else np.pi
            slope = np.sign(bones[1][0] - bones[0][0]) or 1.0
            target[4 * k : 4 * k + 4] = [slope * _ABDUCTION_SCALE[finger] * one_d, *flex]
        target[12:16] = self._thumb(h[Joint.THUMB_TIP], measured[12:16])
        delta = target - measured
        clip = np.concatenate([_FINGER_CLIP] * 3 + [_THUMB_CLIP])
        self.q = np.clip(
            measured + np.clip(delta, -clip, clip), self._range[:, 0], self._range[:, 1]
        )
        return self.q.copy()

    def _thumb(self, tip: Array, q_thumb: Array) -> Array:
        xy = _snap_into_quad(tip[:2], self.human_quad)
        uvw = self.H @ np.array([xy[0], xy[1], 1.0])
        y, z = uvw[:2] / uvw[2]
        z0, z1 = self.human_z
        a = float(np.clip((tip[2] - z0) / (z1 - z0), 0.0, 1.0))
        x = THUMB_X_RANGE[0] + a * (THUMB_X_RANGE[1] - THUMB_X_RANGE[0])
        return self._thumb_ik(np.array([x, y, z]), q_thumb)

    def _thumb_ik(self, target: Array, seed: Array, iters: int = 20) -> Array:
        """Damped least squares on the four thumb joints (stands in for the reference's ikpy)."""
        q = np.zeros(16)
        q[12:16] = seed
        jac = np.zeros((3, self.model.nv))
        for _ in range(iters):
            err = target - self._thumb_tip_palm(q)
            if np.linalg.norm(err) < 1e-4:
                break
            mujoco.mj_jacSite(self.model, self.data, jac, None, self._tip)
            R = self.data.xmat[self._palm].reshape(3, 3)
            J = R.T @ jac[:, self._dof[12:16]]
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), err)
            q[12:16] = np.clip(q[12:16] + dq, self._range[12:16, 0], self._range[12:16, 1])
        return np.asarray(q[12:16])
