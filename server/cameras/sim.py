"""Simulated cameras: every MuJoCo camera of a setup rendered by ONE thread, `sim-render`.

The thread owns its GL context (mujoco.Renderer, MUJOCO_GL=egl or osmesa), a private copy of the
model with cheap visual settings (no MSAA, no shadows, no reflections, no skybox by default) and a
private MjData. Each round it copies `qpos` from the physics thread (`qpos_snapshot()`, a short
lock), runs kinematics only, and renders the cameras somebody read in the last second (a viewer's
track or the recorder), so an idle server renders nothing.

A stereo camera (`add_stereo`) is one MuJoCo camera rendered twice per round from the same
MjData, its optical centre moved half the baseline to the left and to the right along its own x
axis (parallel axes), the two images side by side in one frame with one capture time.
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from server.cameras.base import CameraFrame, CameraStats, Stereo
from server.cameras.lod import LodReport, simplify_meshes
from server.slots import LatestSlot
from server.worker import Worker, lower_priority

log = logging.getLogger(__name__)

DEMAND_WINDOW_S = 1.0  # a camera nobody read for this long is not rendered
STILL_TOLERANCE = 1e-5  # [rad or m] qpos closer than this to the last rendered one: not rendered


RENDER_NICE = 10  # the render thread yields the CPU to the control loop and physics


class SimCamera:
    """One MuJoCo camera; frames come from the shared `SimRenderThread`."""

    kind = "sim"

    def __init__(
        self,
        name: str,
        renderer: SimRenderThread,
        *,
        width: int,
        height: int,
        source: str | None = None,
        stereo: Stereo | None = None,
    ) -> None:
        self.name = name
        self.width = width  # a stereo camera's frame is two eyes wide
        self.height = height
        self.source = source or name  # the MuJoCo camera it renders
        self.stereo = stereo
        self.eye_width = width // 2 if stereo is not None else width
        self._renderer = renderer
        self.slot: LatestSlot[CameraFrame] = LatestSlot()
        self.stats = CameraStats()
        self.last_read = time.monotonic() if renderer.always_on else 0.0

    def latest(self) -> CameraFrame | None:
        self.last_read = time.monotonic()
        self._renderer.wake()
        return self.slot.get()[0]

    def wanted(self, now: float) -> bool:
        return self._renderer.always_on or now - self.last_read < DEMAND_WINDOW_S

    def start(self) -> None:
        self._renderer.start()

    def stop(self) -> None:
        self._renderer.stop()


class SimRenderThread:
    """Renders all sim cameras of one model, round-robin, at up to `fps` each."""

    def __init__(
        self,
        model: mujoco.MjModel,
        qpos: Callable[[], np.ndarray],
        *,
        fps: float,
        quality: str = "fast",
        always_on: bool = False,
        mesh_faces: int = 0,
    ) -> None:
        self._model_src = model
        self.mesh_faces = mesh_faces  # > 0: meshes simplified to this many triangles (lod.py)
        self.lod: LodReport | None = None
        self._prepared: mujoco.MjModel | Exception | None = None  # the render copy (start())
        self._qpos = qpos
        self.fps = fps
        self.quality = quality
        self.always_on = always_on
        self.reuse_still = True  # benchmarks turn this off to measure rendering itself
        self.rendered = 0  # frames actually rendered (the rest were a still scene re-published)
        self.cameras: list[SimCamera] = []
        self._wake = threading.Event()
        self._worker = Worker("sim-render", self._run)
        self.error: str | None = None
        self.render_ms = 0.0  # mean render time of one camera frame, last second [ms]

    def add(self, name: str, *, width: int, height: int) -> SimCamera:
        if mujoco.mj_name2id(self._model_src, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise ValueError(f"the scene has no camera named {name!r}")
        cam = SimCamera(name, self, width=width, height=height)
        self.cameras.append(cam)
        return cam

    def add_stereo(
        self, name: str, source: str, *, width: int, height: int, baseline_m: float
    ) -> SimCamera:
        """A stereo pair of MuJoCo camera `source`, each eye `width`×`height`; its frames are
        2·width wide (left | right)."""
        cam_id = mujoco.mj_name2id(self._model_src, mujoco.mjtObj.mjOBJ_CAMERA, source)
        if cam_id < 0:
            raise ValueError(f"the scene has no camera named {source!r}")
        fovy = float(self._model_src.cam_fovy[cam_id])
        hfov = np.degrees(2 * np.arctan(np.tan(np.radians(fovy) / 2) * width / height))
        stereo = Stereo(baseline_m=baseline_m, hfov_deg=round(float(hfov), 2))
        cam = SimCamera(name, self, width=2 * width, height=height, source=source, stereo=stereo)
        self.cameras.append(cam)
        return cam

    def wake(self) -> None:
        if not self._wake.is_set():
            self._wake.set()

    def start(self) -> None:
        if self._worker.alive and not self._worker.stopping.is_set():
            return
        if self._prepared is None:
            # The model copy (and its mesh simplification, ~1 s of CPU once) here, at start-up,
            # not in the nice render thread: there it would compete with the first seconds of
            # teleop for the GIL, and take a minute at nice 10 on a busy machine.
            try:
                self._prepared = self._setup()
            except Exception as exc:  # reported by the thread, like a missing GL context
                self._prepared = exc
        self._worker.start()

    def stop(self) -> None:
        self._worker.request_stop()
        self._wake.set()  # an idle render thread waits on this, not on the stop event
        self._worker.join()

    # -- the render thread ---------------------------------------------------------------------
    def _setup(
        self,
    ) -> mujoco.MjModel:
        """Our copy of the model, with the render settings (and simplified meshes)."""
        model = copy.copy(self._model_src)  # vis settings changed on our copy only
        width = max(c.eye_width for c in self.cameras)
        height = max(c.height for c in self.cameras)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        if self.quality == "fast":
            model.vis.quality.offsamples = 0
            model.vis.quality.shadowsize = 0
        if self.mesh_faces > 0:
            self.lod = simplify_meshes(model, self.mesh_faces)
            log.info(
                "sim cameras: %d meshes simplified to <= %d triangles (%d -> %d triangles)",
                self.lod.meshes,
                self.mesh_faces,
                self.lod.faces_before,
                self.lod.faces_after,
            )
        if model.nlight == 0:  # a scene without lights (stretch) would render nearly black
            model.vis.headlight.active = 1
            model.vis.headlight.ambient[:] = 0.35
            model.vis.headlight.diffuse[:] = 0.65
        return model

    def _renderers(
        self, model: mujoco.MjModel
    ) -> tuple[mujoco.MjData, dict[tuple[int, int], mujoco.Renderer]]:
        data = mujoco.MjData(model)
        renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        for c in self.cameras:
            size = (c.eye_width, c.height)
            if size not in renderers:
                renderers[size] = mujoco.Renderer(model, height=c.height, width=c.eye_width)
        return data, renderers

    def _run(self, stop: threading.Event) -> None:
        try:
            model = self._prepared
            if not isinstance(model, mujoco.MjModel):
                raise RuntimeError(f"cannot copy the model: {model}")
            lower_priority(RENDER_NICE)  # before the GL context: llvmpipe's own threads inherit it
            data, renderers = self._renderers(model)
        except Exception as exc:  # no GL: cameras show "no signal", the rest goes on
            self.error = f"sim cameras unavailable: cannot create a GL context ({exc})"
            log.error("%s; set MUJOCO_GL=egl or osmesa", self.error)
            for c in self.cameras:
                c.stats.failed(self.error)
            return
        flags = (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        )
        period = 1.0 / self.fps
        next_t = time.monotonic()
        busy_s = 0.0
        renders = 0
        window_t = time.monotonic()
        last_qpos: np.ndarray | None = None
        last_rgb: dict[str, np.ndarray] = {}
        primed = False
        try:
            while not stop.is_set():
                now = time.monotonic()
                wanted = [c for c in self.cameras if c.wanted(now)]
                if not primed:  # one frame of every camera at start: no reader ever gets None
                    wanted, primed = list(self.cameras), True
                if not wanted:
                    self._wake.clear()
                    self._wake.wait(0.5)
                    next_t = time.monotonic()
                    continue
                t_capture = time.monotonic_ns()
                qpos = self._qpos()
                # A scene that did not move looks the same: publish the last image again with
                # the new capture time instead of rendering it (a resting robot costs nothing).
                still = (
                    self.reuse_still
                    and last_qpos is not None
                    and float(np.max(np.abs(qpos - last_qpos), initial=0.0)) < STILL_TOLERANCE
                )
                if still:
                    for c in wanted:
                        last = last_rgb.get(c.name)
                        if last is not None:
                            c.slot.put(CameraFrame(last, t_capture))
                            c.stats.frame(t_capture)
                    wanted = [c for c in wanted if c.name not in last_rgb]
                else:
                    last_qpos = qpos
                    data.qpos[:] = qpos
                    mujoco.mj_kinematics(model, data)
                    mujoco.mj_camlight(model, data)
                for c in wanted:
                    r = renderers[(c.eye_width, c.height)]
                    t0 = time.perf_counter()
                    if c.stereo is None:
                        rgb = self._render(r, data, c.source, flags)
                    else:
                        rgb = self._render_pair(
                            model, r, data, c.source, c.stereo.baseline_m, flags
                        )
                    busy_s += time.perf_counter() - t0
                    renders += 1
                    self.rendered += 1
                    c.slot.put(CameraFrame(rgb, t_capture))
                    c.stats.frame(t_capture)
                    last_rgb[c.name] = rgb
                if now - window_t >= 1.0:
                    self.render_ms = 1000.0 * busy_s / max(1, renders)
                    busy_s, renders, window_t = 0.0, 0, now
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
                else:  # behind: render again at once, but never try to catch up
                    next_t = time.monotonic()
        except Exception as exc:
            self.error = f"sim camera rendering stopped: {exc}"
            log.exception(self.error)
            for c in self.cameras:
                c.stats.failed(self.error)
        finally:
            for r in renderers.values():
                r.close()

    def _render(
        self,
        r: mujoco.Renderer,
        data: mujoco.MjData,
        camera: str | int,
        flags: Sequence[mujoco.mjtRndFlag],
    ) -> np.ndarray:
        r.update_scene(data, camera=camera)
        if self.quality == "fast":
            for f in flags:
                r.scene.flags[f] = 0
        return r.render()

    def _render_pair(
        self,
        model: mujoco.MjModel,
        r: mujoco.Renderer,
        data: mujoco.MjData,
        camera: str,
        baseline_m: float,
        flags: Sequence[mujoco.mjtRndFlag],
    ) -> np.ndarray:
        """Left | right: the camera moved ∓ baseline/2 along its own x axis (MuJoCo cameras look
        along -z with x to the right), same MjData, so both eyes show one physics state."""
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        centre = data.cam_xpos[cam_id].copy()
        right = data.cam_xmat[cam_id].reshape(3, 3)[:, 0]
        eyes = []
        try:
            for side in (-0.5, 0.5):
                data.cam_xpos[cam_id] = centre + side * baseline_m * right
                eyes.append(self._render(r, data, cam_id, flags))
        finally:
            data.cam_xpos[cam_id] = centre
        return np.concatenate(eyes, axis=1)


def build_sim_cameras(
    model: mujoco.MjModel,
    qpos: Callable[[], np.ndarray],
    names: Sequence[str],
    *,
    width: int,
    height: int,
    fps: float,
    quality: str = "fast",
    always_on: bool = False,
    mesh_faces: int = 0,
    stereo: tuple[str, str, float] | None = None,
) -> list[SimCamera]:
    """`names` and, given `stereo` = (name, source camera, baseline [m]), a stereo pair; all
    rendered by one new `SimRenderThread`."""
    thread = SimRenderThread(
        model, qpos, fps=fps, quality=quality, always_on=always_on, mesh_faces=mesh_faces
    )
    cameras = [thread.add(n, width=width, height=height) for n in names]
    if stereo is not None:
        name, source, baseline_m = stereo
        cameras.append(
            thread.add_stereo(name, source, width=width, height=height, baseline_m=baseline_m)
        )
    return cameras
