"""What a viewer draws of a MuJoCo model: its visual geoms, grouped per body and shape.

Pure functions of the `MjModel` (no viser, no trimesh here), shared by the dashboard and the
headset twin's glTF export (server/twin): each body with visible geoms becomes one group of
`GeomBatch`es, one batch per distinct shape, holding every geom of that shape on the body with
its pose in the body frame, scale and colour. The viewer then moves one node per body.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
I32 = npt.NDArray[np.int32]

VISIBLE_GROUPS = (0, 1, 2)  # what MuJoCo's own viewer shows by default (3+ are collision shapes)
_G = mujoco.mjtGeom


@dataclass
class GeomBatch:
    """Geoms of one body that share one shape: the shape once, an instance per geom."""

    key: str
    vertices: F32  # (V, 3) of the shape
    faces: I32  # (F, 3)
    positions: list[npt.NDArray[np.float64]] = field(default_factory=list)  # in the body frame
    wxyzs: list[npt.NDArray[np.float64]] = field(default_factory=list)
    scales: list[npt.NDArray[np.float64]] = field(default_factory=list)  # (3,) per instance
    colors: list[npt.NDArray[np.uint8]] = field(default_factory=list)
    opacities: list[float] = field(default_factory=list)


@dataclass
class BodyVisual:
    body_id: int
    name: str
    static: bool  # welded to the world: posed once
    batches: list[GeomBatch]


# -- unit shapes -------------------------------------------------------------------------------------
def box_mesh() -> tuple[F32, I32]:
    """The cube [-1, 1]³ (scale by the half-sizes)."""
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32)
    f = [
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5),  # -x, +x
        (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),  # -y, +y
        (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),  # -z, +z
    ]  # fmt: skip
    return v, np.array(f, dtype=np.int32)


def sphere_mesh(rings: int = 10, segments: int = 16) -> tuple[F32, I32]:
    """A UV sphere of radius 1."""
    verts = [(0.0, 0.0, 1.0)]
    for i in range(1, rings):
        theta = np.pi * i / rings
        for j in range(segments):
            phi = 2 * np.pi * j / segments
            verts.append((np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)))
    verts.append((0.0, 0.0, -1.0))
    faces = []
    for j in range(segments):  # top cap
        faces.append((0, 1 + j, 1 + (j + 1) % segments))
    for i in range(rings - 2):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        for j in range(segments):
            j2 = (j + 1) % segments
            faces += [(a + j, b + j, b + j2), (a + j, b + j2, a + j2)]
    last = len(verts) - 1
    base = 1 + (rings - 2) * segments
    for j in range(segments):  # bottom cap
        faces.append((base + j, last, base + (j + 1) % segments))
    return np.array(verts, dtype=np.float32), np.array(faces, dtype=np.int32)


def cylinder_mesh(segments: int = 20) -> tuple[F32, I32]:
    """Radius 1, z from -1 to 1 (scale by radius, radius, half-height), capped."""
    ang = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    bottom = np.hstack([ring, -np.ones((segments, 1))])
    top = np.hstack([ring, np.ones((segments, 1))])
    verts = np.vstack([bottom, top, [[0, 0, -1]], [[0, 0, 1]]]).astype(np.float32)
    cb, ct = 2 * segments, 2 * segments + 1
    faces = []
    for j in range(segments):
        j2 = (j + 1) % segments
        faces += [(j, j2, segments + j2), (j, segments + j2, segments + j)]
        faces += [(cb, j2, j), (ct, segments + j, segments + j2)]
    return verts, np.array(faces, dtype=np.int32)


def capsule_mesh(radius: float, half_length: float, rings: int = 10) -> tuple[F32, I32]:
    """A capsule along z: a sphere of `radius` split at the equator and pulled apart."""
    v, f = sphere_mesh(rings=rings if rings % 2 == 0 else rings + 1)
    v = v * radius
    v[:, 2] += np.where(v[:, 2] >= 0, half_length, -half_length)
    return v.astype(np.float32), f


def plane_mesh() -> tuple[F32, I32]:
    """The square [-1, 1]² at z = 0, both sides."""
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], dtype=np.int32)
    return v, f


# -- the model's geoms -------------------------------------------------------------------------------
def _rgba(model: mujoco.MjModel, g: int) -> npt.NDArray[np.float64]:
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(model.geom_rgba[g], (0.5, 0.5, 0.5, 1.0)):
        return np.asarray(model.mat_rgba[mat], dtype=np.float64)
    return np.asarray(model.geom_rgba[g], dtype=np.float64)


def _shape(
    model: mujoco.MjModel, g: int, cache: dict[str, tuple[F32, I32]]
) -> tuple[str, F32, I32, npt.NDArray[np.float64]] | None:
    """(shape key, vertices, faces, per-instance scale) of geom `g`, or None if not drawn."""
    kind = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    one = np.ones(3)
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        key = f"mesh{mesh}"
        if key not in cache:
            va, vn = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
            fa, fn = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
            cache[key] = (
                np.asarray(model.mesh_vert[va : va + vn], dtype=np.float32),
                np.asarray(model.mesh_face[fa : fa + fn], dtype=np.int32),
            )
        return key, *cache[key], one
    if kind == _G.mjGEOM_BOX:
        key, make, scale = "box", box_mesh, size[:3]
    elif kind == _G.mjGEOM_SPHERE:
        key, make, scale = "sphere", sphere_mesh, np.full(3, size[0])
    elif kind == _G.mjGEOM_ELLIPSOID:
        key, make, scale = "sphere", sphere_mesh, size[:3]
    elif kind == _G.mjGEOM_CYLINDER:
        key, make, scale = "cylinder", cylinder_mesh, np.array([size[0], size[0], size[1]])
    elif kind == _G.mjGEOM_CAPSULE:
        r, h = float(size[0]), float(size[1])
        key = f"capsule{r:.4f}x{h:.4f}"
        if key not in cache:
            cache[key] = capsule_mesh(r, h)
        return key, *cache[key], one
    else:  # planes are the floor (the dashboard draws a grid); height fields etc. are not drawn
        return None
    if key not in cache:
        cache[key] = make()
    return key, *cache[key], scale


def geom_label(model: mujoco.MjModel, g: int) -> str:
    """A geom's name for messages: its own name, or its body's name and index."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    if name:
        return name
    body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g]))
    return f"geom {g} of body {body or int(model.geom_bodyid[g])}"


def visual_bodies(
    model: mujoco.MjModel, on_skip: Callable[[int, str], None] | None = None
) -> list[BodyVisual]:
    """Every body with a visible geom, its geoms batched by shape.

    A visible geom that cannot be drawn (a height field, an SDF, a mesh that fails to convert) is
    left out; `on_skip(geom_id, reason)` hears about each one. Planes are left out silently (the
    floor: viewers draw their own grid, and a headset has the real floor).
    """
    cache: dict[str, tuple[F32, I32]] = {}
    per_body: dict[int, dict[str, GeomBatch]] = {}
    for g in range(model.ngeom):
        if int(model.geom_group[g]) not in VISIBLE_GROUPS:
            continue
        rgba = _rgba(model, g)
        if rgba[3] <= 0.01:
            continue
        try:
            shape = _shape(model, g, cache)
        except Exception as exc:  # one bad geom must not take the whole model down
            if on_skip is not None:
                on_skip(g, f"{type(exc).__name__}: {exc}")
            continue
        if shape is None:
            if on_skip is not None and int(model.geom_type[g]) != _G.mjGEOM_PLANE:
                kind = mujoco.mjtGeom(int(model.geom_type[g])).name
                on_skip(g, f"geom type {kind} is not supported")
            continue
        key, verts, faces, scale = shape
        body = int(model.geom_bodyid[g])
        batches = per_body.setdefault(body, {})
        batch = batches.get(key)
        if batch is None:
            batch = batches[key] = GeomBatch(key=key, vertices=verts, faces=faces)
        batch.positions.append(np.asarray(model.geom_pos[g], dtype=np.float64))
        batch.wxyzs.append(np.asarray(model.geom_quat[g], dtype=np.float64))
        batch.scales.append(scale)
        batch.colors.append(np.clip(rgba[:3] * 255, 0, 255).astype(np.uint8))
        batch.opacities.append(float(rgba[3]))
    out = []
    for body, batches in sorted(per_body.items()):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}"
        static = int(model.body_weldid[body]) == 0 and int(model.body_mocapid[body]) < 0
        out.append(BodyVisual(body, name, static, list(batches.values())))
    return out


def descendants(model: mujoco.MjModel, body: int) -> list[int]:
    """`body` and every body below it in the kinematic tree."""
    out = [body]
    for b in range(body + 1, model.nbody):
        if int(model.body_parentid[b]) in out:
            out.append(b)
    return out
