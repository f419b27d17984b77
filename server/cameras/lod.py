"""Lighter meshes for the sim cameras: at most N triangles per mesh, by vertex clustering.

Software GL (llvmpipe) pays per triangle, not per pixel: a LIBERO kitchen has ~460 k mesh
triangles and costs 40–90 ms per 256² camera frame here whatever the resolution. The render
thread's private copy of the model gets its big meshes simplified in place: each mesh's vertices
are snapped to a grid (the cell size chosen so that at most `max_faces` triangles survive), each
triangle's corners move to the first vertex of their cell, and triangles that collapse (or repeat)
are dropped. Surviving corners keep their own normals and texture coordinates, so textured
meshes stay textured. Only `mesh_face*` and `mesh_facenum` change (the vertex arrays keep their
size), so nothing else of the model moves; physics never sees this copy.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class LodReport:
    meshes: int  # meshes simplified
    faces_before: int  # triangles of all meshes before
    faces_after: int  # and after


def _representatives(verts: npt.NDArray[np.float64], cell: float) -> IntArray:
    """For each vertex, the first vertex of its grid cell (cells of size `cell`); `verts` are
    shifted to start at 0 and `verts[-1]` holds nothing but the extent per axis."""
    ijk = (verts[:-1] / cell).astype(np.int64)
    span = (verts[-1] / cell).astype(np.int64) + 1
    keys = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)]


def _cluster(verts: npt.NDArray[np.float64], faces: IntArray, cell: float) -> IntArray:
    """Indices (into `faces`) of the triangles that survive snapping to a grid of `cell`."""
    snapped = _representatives(verts, cell)[faces]
    a, b, c = snapped[:, 0], snapped[:, 1], snapped[:, 2]
    alive = np.flatnonzero((a != b) & (b != c) & (a != c))
    tri = snapped[alive]
    # Repeats: the same corners in the same cyclic order (a back face, other order, is kept).
    shift = np.argmin(tri, axis=1)
    rows = np.arange(len(tri))[:, None]
    canon = tri[rows, (shift[:, None] + np.arange(3)) % 3]
    n = len(verts) - 1
    _, unique = np.unique((canon[:, 0] * n + canon[:, 1]) * n + canon[:, 2], return_index=True)
    return alive[np.sort(unique)]


def simplify_mesh(model: mujoco.MjModel, mesh: int, max_faces: int) -> int:
    """Simplify one mesh of `model` in place to ≤ max_faces triangles; the new count."""
    fadr, fnum = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    if fnum <= max_faces:
        return fnum
    vadr, vnum = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    raw = np.asarray(model.mesh_vert[vadr : vadr + vnum], dtype=np.float64)
    low = raw.min(axis=0)
    verts = np.vstack([raw - low, raw.max(axis=0) - low])  # the last row: the extent
    faces = np.asarray(model.mesh_face[fadr : fadr + fnum], dtype=np.int64)
    extent = float(np.max(verts[-1]))
    if extent <= 0:
        return fnum
    # Bisect the cell size (log scale) for the largest triangle count within the budget,
    # starting around the size at which a surface of this area keeps ~max_faces triangles.
    tri = verts[faces]
    area = 0.5 * float(
        np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )
    guess = float(np.clip(np.sqrt(2.0 * area / max_faces), extent * 1e-4, extent))
    lo, hi = guess / 8, min(extent, guess * 8)
    best = _cluster(verts, faces, hi)
    while len(best) > max_faces and hi < extent:
        lo, hi = hi, min(extent, hi * 8)
        best = _cluster(verts, faces, hi)
    for _ in range(10):
        mid = float(np.sqrt(lo * hi))
        kept = _cluster(verts, faces, mid)
        if len(kept) <= max_faces:
            best, hi = kept, mid
        else:
            lo = mid
        if hi / lo < 1.05:
            break
    if len(best) == 0:  # a mesh smaller than every cell: keep its first triangle
        best = np.zeros(1, dtype=np.int64)
    rep_faces = faces[best]
    # The corners of a surviving triangle move to their cells' first vertices.
    rep = _representatives(verts, hi)
    n = len(best)
    normals = np.array(model.mesh_facenormal[fadr : fadr + fnum][best])
    texcoords = np.array(model.mesh_facetexcoord[fadr : fadr + fnum][best])
    model.mesh_face[fadr : fadr + n] = rep[rep_faces]
    model.mesh_facenormal[fadr : fadr + n] = normals
    model.mesh_facetexcoord[fadr : fadr + n] = texcoords
    model.mesh_facenum[mesh] = n
    return n


def simplify_meshes(model: mujoco.MjModel, max_faces: int) -> LodReport:
    """Every mesh of `model` over `max_faces` triangles, simplified in place (a render copy)."""
    before = int(np.sum(model.mesh_facenum))
    simplified = 0
    for mesh in range(model.nmesh):
        if int(model.mesh_facenum[mesh]) > max_faces:
            simplify_mesh(model, mesh, max_faces)
            simplified += 1
    return LodReport(simplified, before, int(np.sum(model.mesh_facenum)))
