"""The twin's glTF binary: a setup's visual geoms as one GLB, a node per body, cached on disk.

Each body of `SceneInfo` becomes a node named after it (posed at the model's reference
configuration), with one mesh child per colour: all the body's geoms of that colour, in the body
frame. The client moves the body nodes with the pose messages. Meshes, boxes, spheres, ellipsoids,
cylinders and capsules are drawn; a geom that cannot be converted is left out with one log line.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh

from server.geometry import BodyVisual
from server.twin.scene import MAX_MESH_FACES, SceneInfo

log = logging.getLogger(__name__)

FLAT_SHADED = ("box", "cylinder")  # shapes whose shared corner vertices would smooth the edges


def cache_dir() -> Path:
    """$XRTEACH_CACHE_DIR, else $XDG_CACHE_HOME/xrteach, else ~/.cache/xrteach."""
    explicit = os.environ.get("XRTEACH_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "xrteach"


def cache_path(info: SceneInfo) -> Path:
    return cache_dir() / "scenes" / f"{info.spec.setup}-{info.digest[:16]}.glb"


def _matrix(pos: npt.ArrayLike, wxyz: npt.ArrayLike) -> npt.NDArray[np.float64]:
    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(wxyz, dtype=np.float64))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = pos
    return T


def _material(rgba: npt.NDArray[np.float64]) -> trimesh.visual.material.PBRMaterial:
    color = np.clip(np.round(rgba * 255), 0, 255).astype(np.uint8)
    return trimesh.visual.material.PBRMaterial(
        baseColorFactor=color,
        metallicFactor=0.1,
        roughnessFactor=0.7,
        alphaMode="BLEND" if color[3] < 255 else "OPAQUE",
    )


def _decimated(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """At most MAX_MESH_FACES triangles (quadric decimation); the mesh itself if it fails."""
    if len(mesh.faces) <= MAX_MESH_FACES:
        return mesh
    try:
        return mesh.simplify_quadric_decimation(face_count=MAX_MESH_FACES)
    except Exception as exc:  # e.g. fast-simplification missing: full detail, slower to draw
        log.debug("twin: mesh not decimated (%s)", exc)
        return mesh


def _body_meshes(visual: BodyVisual, info: SceneInfo) -> list[trimesh.Trimesh]:
    """The body's geoms in its frame, merged per colour."""
    by_color: dict[tuple[int, ...], list[trimesh.Trimesh]] = {}
    for batch in visual.batches:
        for k in range(len(batch.positions)):
            try:
                mesh = trimesh.Trimesh(batch.vertices * batch.scales[k], batch.faces, process=False)
                if batch.key.startswith("mesh"):
                    mesh = _decimated(mesh)
                if batch.key in FLAT_SHADED:
                    mesh.unmerge_vertices()
                mesh.apply_transform(_matrix(batch.positions[k], batch.wxyzs[k]))
            except Exception as exc:  # that part is missing; the rest of the twin is not
                line = f"a {batch.key} of body {visual.name}: {type(exc).__name__}: {exc}"
                info.skipped.append(line)
                log.warning("twin (%s): left out %s", info.spec.setup, line)
                continue
            rgba = (*(int(c) for c in batch.colors[k]), round(255 * batch.opacities[k]))
            by_color.setdefault(rgba, []).append(mesh)
    out = []
    for rgba, parts in by_color.items():
        merged = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
        assert isinstance(merged, trimesh.Trimesh)
        merged.visual = trimesh.visual.TextureVisuals(material=_material(np.array(rgba) / 255.0))
        out.append(merged)
    return out


def build_glb(info: SceneInfo) -> bytes:
    """The GLB of `info` (seconds for a Menagerie robot: call it off the event loop)."""
    model = info.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    scene = trimesh.Scene()
    root = scene.graph.base_frame
    for i, (name, visual) in enumerate(zip(info.names, info.visuals, strict=True)):
        b = int(info.body_ids[i])
        scene.graph.update(
            frame_from=root, frame_to=name, matrix=_matrix(data.xpos[b], data.xquat[b])
        )
        if visual is None:
            continue
        for k, mesh in enumerate(_body_meshes(visual, info)):
            scene.add_geometry(
                mesh, node_name=f"{name}_g{k}", geom_name=f"{name}_g{k}", parent_node_name=name
            )
    glb = scene.export(file_type="glb", include_normals=True)
    assert isinstance(glb, bytes)
    return glb


def load_or_build(info: SceneInfo) -> bytes:
    """The cached GLB of this exact scene, or a new one (cached when the cache dir is writable)."""
    path = cache_path(info)
    try:
        return path.read_bytes()
    except OSError:
        pass
    glb = build_glb(info)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".glb-")
        with os.fdopen(fd, "wb") as f:
            f.write(glb)
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("twin: could not cache the scene at %s (%s); serving it from memory", path, exc)
    return glb
