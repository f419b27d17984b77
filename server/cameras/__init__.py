"""Cameras: synthetic test patterns, sim cameras (one `sim-render` thread), real ones (OpenCV).

Every camera implements `Camera` (server/cameras/base.py): name, size, kind, a latest-frame
`slot`, `stats`, `latest()`, `wanted()`, `start()` and `stop()`; the recorder, the WebRTC tracks
and the runtime use nothing else. Which cameras run is chosen by settings (`--synthetic-cameras`,
`--cameras`, `--camera-devices`); see docs/video.md.
"""

from __future__ import annotations

import logging

from robots.base import RobotInfo
from server.cameras.base import Camera, CameraFrame, CameraStats, ThreadCamera
from server.cameras.opencv import OpenCVCamera
from server.cameras.sim import SimCamera, SimRenderThread, build_sim_cameras
from server.cameras.synthetic import SyntheticCamera
from server.config import Settings

log = logging.getLogger(__name__)

__all__ = [
    "Camera",
    "CameraFrame",
    "CameraStats",
    "OpenCVCamera",
    "SimCamera",
    "SimRenderThread",
    "SyntheticCamera",
    "ThreadCamera",
    "build_cameras",
    "parse_size",
]


def parse_size(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


def selected_sim_cameras(setting: str, declared: tuple[str, ...]) -> list[str]:
    text = setting.strip()
    if text in ("", "none"):
        return []
    if text == "all":
        return list(declared)
    names = [n for n in (p.strip() for p in text.split(",")) if n]
    unknown = [n for n in names if n not in declared]
    if unknown:
        raise ValueError(
            f"--cameras: {unknown} are not cameras of this setup; it has {list(declared)}"
        )
    return names


def parse_devices(text: str) -> list[tuple[str, int | str]]:
    out: list[tuple[str, int | str]] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, sep, device = part.partition("=")
        if not sep or not name or not device:
            raise ValueError(f"--camera-devices: {part!r} is not name=index-or-path")
        out.append((name, int(device) if device.isdigit() else device))
    return out


def build_cameras(settings: Settings, robot: RobotInfo) -> dict[str, Camera]:
    """The cameras the settings ask for (not started): synthetic, then sim, then OpenCV."""
    cameras: dict[str, Camera] = {}
    synthetic_w, synthetic_h = parse_size(settings.synthetic_camera_size)
    for i in range(settings.synthetic_cameras):
        name = f"synthetic{i}"
        cameras[name] = SyntheticCamera(
            name, width=synthetic_w, height=synthetic_h, fps=settings.fps
        )
    width, height = parse_size(settings.camera_size)
    names = selected_sim_cameras(settings.cameras, robot.spec.cameras)
    if names:
        sim = robot.sim
        if sim is None:
            log.warning(
                "sim cameras %s need a simulation; --backend %s has none: stream real cameras "
                "with --camera-devices (docs/video.md)",
                names,
                robot.backend,
            )
        else:
            for cam in build_sim_cameras(
                sim.model,
                sim.qpos_snapshot,
                names,
                width=width,
                height=height,
                fps=settings.camera_fps,
                quality=settings.camera_quality,
                mesh_faces=settings.camera_mesh_faces,
            ):
                cameras[cam.name] = cam
    for name, device in parse_devices(settings.camera_devices):
        if name in cameras:
            raise ValueError(f"camera name {name!r} is used twice")
        cameras[name] = OpenCVCamera(
            name, device, width=width, height=height, fps=settings.camera_fps
        )
    return cameras
