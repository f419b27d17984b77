"""Cameras: synthetic test patterns, sim cameras (one `sim-render` thread), real ones (OpenCV).

Every camera implements `Camera` (server/cameras/base.py): name, size, kind, a latest-frame
`slot`, `stats`, `latest()`, `wanted()`, `start()` and `stop()`; the recorder, the WebRTC tracks
and the runtime use nothing else. Which cameras run is chosen by settings (`--synthetic-cameras`,
`--cameras`, `--camera-devices`); see docs/video.md.
"""

from __future__ import annotations

import logging

from robots.base import RobotInfo
from server.cameras.base import Camera, CameraFrame, CameraStats, Stereo, ThreadCamera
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
    "Stereo",
    "SyntheticCamera",
    "ThreadCamera",
    "build_cameras",
    "parse_size",
]


def parse_size(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


STEREO = "stereo"  # --cameras stereo: the sim stereo pair of the head (else scene) camera


def stereo_source(declared: tuple[str, ...]) -> str:
    """The camera the sim stereo pair is made from: the setup's head camera, else its scene one."""
    for name in ("head", "scene"):
        if name in declared:
            return name
    raise ValueError(f"--cameras stereo needs a head or scene camera; this setup has {declared}")


def selected_sim_cameras(setting: str, declared: tuple[str, ...]) -> list[str]:
    """The names --cameras asks for (`stereo` among them when asked: it is not in `all`)."""
    text = setting.strip()
    if text in ("", "none"):
        return []
    if text == "all":
        return list(declared)
    names = [n for n in (p.strip() for p in text.split(",")) if n]
    unknown = [n for n in names if n not in declared and n != STEREO]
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
    if settings.synthetic_stereo:
        cameras["synthetic_stereo"] = SyntheticCamera(
            "synthetic_stereo",
            width=2 * synthetic_w,
            height=synthetic_h,
            fps=settings.fps,
            stereo=True,
        )
    width, height = parse_size(settings.camera_size)
    names = selected_sim_cameras(settings.cameras, robot.spec.cameras)
    stereo = None
    if STEREO in names:
        names.remove(STEREO)
        source = stereo_source(robot.spec.cameras)
        stereo = (STEREO, source, settings.stereo_baseline)
    if names or stereo:
        sim = robot.sim
        if sim is None:
            log.warning(
                "sim cameras %s need a simulation; --backend %s has none: stream real cameras "
                "with --camera-devices (docs/video.md)",
                names + ([STEREO] if stereo else []),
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
                stereo=stereo,
            ):
                cameras[cam.name] = cam
    for name, device in parse_devices(settings.camera_devices):
        if name in cameras:
            raise ValueError(f"camera name {name!r} is used twice")
        cameras[name] = OpenCVCamera(
            name, device, width=width, height=height, fps=settings.camera_fps
        )
    devices = parse_devices(settings.stereo_device)
    if len(devices) > 1:
        raise ValueError("--stereo-device: one name=index-or-path")
    for name, device in devices:
        if name in cameras:
            raise ValueError(f"camera name {name!r} is used twice")
        cameras[name] = OpenCVCamera(
            name,
            device,
            width=2 * width,
            height=height,
            fps=settings.camera_fps,
            stereo=Stereo(settings.stereo_device_baseline, settings.stereo_device_fov),
        )
    return cameras
