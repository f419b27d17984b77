"""The twin as one object: its scene (built once, off the event loop) and its pose stream."""

from __future__ import annotations

import asyncio
import gzip
import logging
import time
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any

from server.twin.export import load_or_build
from server.twin.scene import SceneInfo
from server.twin.stream import PoseSource
from server.worker import OBSERVER_NICE, Worker

if TYPE_CHECKING:
    from server.runtime import Runtime

log = logging.getLogger(__name__)


class Twin:
    def __init__(self, runtime: Runtime) -> None:
        sim = runtime.robot.sim
        # A real robot: its kinematic model is what there is to draw, posed by measured joints.
        model = sim.model if sim is not None else runtime.spec.kinematic_model()
        self.info = SceneInfo(model, runtime.spec)
        self.poses = PoseSource(runtime, self.info)
        self._glb: Future[tuple[bytes, bytes]] = Future()  # (GLB, its gzip)
        self._builder = Worker("twin-export", lambda _stop: self._build(), nice=OBSERVER_NICE)
        self._built = False
        self.build_s: float | None = None

    def start(self) -> None:
        self.poses.start()
        if not self._built:  # once: the GLB does not change while the server runs
            self._built = True
            self._builder.start()

    def stop(self) -> None:
        self.poses.stop()

    def _build(self) -> None:
        t0 = time.monotonic()
        try:
            glb = load_or_build(self.info)
            # Meshes compress ~3:1 (Panda: 11 → 3.9 MB): worth it over a headset's Wi-Fi.
            glb_gz = gzip.compress(glb, compresslevel=6, mtime=0)
        except Exception as exc:  # the page shows no twin; teleoperation is unaffected
            log.exception("twin (%s): the scene GLB could not be built", self.info.spec.setup)
            self._glb.set_exception(exc)
            return
        self.build_s = time.monotonic() - t0
        log.info(
            "twin (%s): scene GLB ready, %d bodies, %.1f MB, %.2f s",
            self.info.spec.setup, len(self.info.names), len(glb) / 1e6, self.build_s,
        )  # fmt: skip
        self._glb.set_result((glb, glb_gz))

    async def glb(self, *, gzipped: bool = False) -> bytes:
        """The GLB bytes, or their gzip (waits for the build; raises if it failed)."""
        glb, glb_gz = await asyncio.wrap_future(self._glb)
        return glb_gz if gzipped else glb

    def describe(self) -> dict[str, Any]:
        out = self.info.describe()
        out["ready"] = self._glb.done() and self._glb.exception() is None
        out["stream"] = self.poses.stats()
        return out
