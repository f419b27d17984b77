"""LIBERO: worker start-up, env.step, command → state round trip, and — at once, as the server
runs them — the control loop at 20 Hz, both sim cameras and the twin's pose stream, for the
paper's three tasks (docs/libero.md); then the two cameras' render cost with and without the
render copy's simplified meshes for a task of every suite; then camera fps over WebRTC to an
aiortc viewer (a real server, loopback-only namespace). Run alone: `python -m bench.bench_libero`.
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import mujoco
import numpy as np

from bench.bench_setups import pipeline_frame
from robots import libero
from robots.libero.driver import LiberoRobot
from robots.libero.tasks import PAPER_TASKS, resolve_task
from server.cameras import SimCamera, build_cameras
from server.cameras.lod import simplify_meshes
from server.config import Settings
from server.control import ControlLoop
from server.session import Session
from server.slots import LatestSlot
from server.telemetry import Telemetry
from server.twin.export import build_glb
from server.twin.scene import SceneInfo
from server.twin.stream import PoseSource

REPO = Path(__file__).resolve().parent.parent
RUN_S = 8.0  # control + cameras + twin, per paper task
WARMUP_S = 1.0  # of it, not counted (after both cameras' first frames)
# One task of each suite (besides the paper's three, all libero_90): the render cost alone.
SAMPLED_TASKS = ("libero_spatial/0", "libero_object/0", "libero_goal/0", "libero_10/0")


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


def _fps_windows(stamps: list[int], t0_ns: int, t1_ns: int) -> list[float]:
    """Distinct frames per 1 s window between t0 and t1."""
    a = np.asarray(stamps, dtype=np.int64)
    edges = np.arange(t0_ns, t1_ns + 1, 1_000_000_000)
    return [float(np.count_nonzero((a >= lo) & (a < hi))) for lo, hi in itertools.pairwise(edges)]


def render_cost(
    model: mujoco.MjModel, qpos: np.ndarray, mesh_faces: int, size: int = 256, n: int = 8
) -> dict[str, Any]:
    """Both cameras rendered n times as the sim cameras do (fast quality), on a copy of the
    model whose meshes are simplified to `mesh_faces` triangles (0: as they are)."""
    m = copy.copy(model)
    m.vis.quality.offsamples = 0
    m.vis.quality.shadowsize = 0
    t0 = time.perf_counter()
    lod = simplify_meshes(m, mesh_faces) if mesh_faces > 0 else None
    lod_s = time.perf_counter() - t0
    data = mujoco.MjData(m)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(m, data)
    mujoco.mj_camlight(m, data)
    renderer = mujoco.Renderer(m, height=size, width=size)
    fast = (
        mujoco.mjtRndFlag.mjRND_SHADOW,
        mujoco.mjtRndFlag.mjRND_REFLECTION,
        mujoco.mjtRndFlag.mjRND_SKYBOX,
    )
    times = []
    cpu = []
    try:
        for _ in range(n):
            t, c = time.perf_counter(), time.process_time()
            for cam in ("scene", "wrist"):
                renderer.update_scene(data, camera=cam)
                for f in fast:
                    renderer.scene.flags[f] = 0
                renderer.render()
            times.append((time.perf_counter() - t) * 1e3)
            cpu.append((time.process_time() - c) * 1e3)
    finally:
        renderer.close()
    return {
        "triangles": int(np.sum(m.mesh_facenum)),
        "simplify_s": round(lod_s, 2) if lod else 0.0,
        "two_cameras_ms_p50": _pct(times, 50),
        "two_cameras_ms_p99": _pct(times, 99),
        # CPU of the process (llvmpipe's threads included): what a frame costs, whatever the
        # load; the wall time above is what it took on the shared machine.
        "two_cameras_cpu_ms_p50": _pct(cpu, 50),
    }


def _task(key: str, run_s: float) -> dict[str, Any]:
    settings = Settings(robot="libero", libero_task=key)  # --robot libero's defaults
    t0 = time.monotonic()
    robot: Any = LiberoRobot(libero.SPEC, resolve_task(key))  # a Robot (LiberoSim: a SimAccess)
    launch_s = time.monotonic() - t0
    spec = robot.spec
    assert robot.sim is not None
    session = Session()
    loop = ControlLoop(robot, session, LatestSlot(), Telemetry(), settings)
    cameras = build_cameras(settings, robot)
    info = SceneInfo(robot.sim.model, spec)
    t_glb = time.perf_counter()
    glb = build_glb(info)
    glb_s = time.perf_counter() - t_glb
    runtime: Any = SimpleNamespace(robot=robot, spec=spec, control=loop)
    twin = PoseSource(runtime, info)
    stamps: dict[str, list[int]] = {name: [] for name in cameras}
    stop = threading.Event()

    def watch() -> None:  # a viewer of both cameras (reading marks them wanted)
        last: dict[str, int] = {}
        while not stop.is_set():
            for name, cam in cameras.items():
                frame = cam.latest()
                if frame is not None and frame.t_capture_ns != last.get(name):
                    last[name] = frame.t_capture_ns
                    stamps[name].append(frame.t_capture_ns)
            time.sleep(0.01)

    watcher = threading.Thread(target=watch, name="bench-viewer", daemon=True)
    robot.start()
    try:
        for cam in cameras.values():
            cam.start()
        watcher.start()
        deadline = time.monotonic() + 120  # the render copy's set-up, then the first frames
        while not all(stamps.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        twin.start()
        twin.subscribe()
        session.operator_changed(True)
        session.input_seen(time.monotonic_ns())
        session.engage()
        period = 1.0 / spec.control_rate_hz
        control: list[float] = []
        worker_steps: list[float] = []
        last_step = -1
        step0 = robot.libero().step
        t_count0 = time.monotonic_ns() + int(WARMUP_S * 1e9)
        m0 = cpu0 = 0
        n = int(run_s * spec.control_rate_hz)
        next_t = time.perf_counter()
        for k in range(n):
            received = pipeline_frame(spec, k)
            session.input_seen(received.t_recv_ns)
            t = time.perf_counter()
            loop.step(received, True, time.monotonic_ns())
            now_ns = time.monotonic_ns()
            if now_ns >= t_count0:
                if not control:  # the counted part starts
                    robot.round_trip_ms.clear()
                    step0, m0, cpu0 = robot.libero().step, twin.messages, twin.cpu_ns
                control.append((time.perf_counter() - t) * 1e3)
                status = robot.libero()
                if status.step != last_step:
                    worker_steps.append(status.step_ms)
                    last_step = status.step
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        t_count1 = time.monotonic_ns()
        wall = (t_count1 - t_count0) / 1e9
        steps_per_s = (robot.libero().step - step0) / wall
        twin_messages, twin_cpu = twin.messages - m0, twin.cpu_ns - cpu0
        rtt = list(robot.round_trip_ms)
        qpos = robot.sim.qpos_snapshot()
        threads = {cam._renderer for cam in cameras.values() if isinstance(cam, SimCamera)}
        render_ms = round(float(np.mean([t.render_ms for t in threads])), 2) if threads else 0.0
    finally:
        stop.set()
        twin.stop()
        for cam in cameras.values():
            cam.stop()
        robot.stop()
    fps = {name: _fps_windows(s, t_count0, t_count1) for name, s in stamps.items()}
    model = robot.sim.model
    return {
        "language": robot.task.language,
        "launch_s": round(launch_s, 2),
        "env_create_s": robot.ready.get("create_s"),
        "step_ms_p50": _pct(worker_steps, 50),
        "step_ms_p99": _pct(worker_steps, 99),
        "round_trip_ms_p50": _pct(rtt, 50),
        "round_trip_ms_p99": _pct(rtt, 99),
        "steps_per_s": round(steps_per_s, 1),
        "control_step_ms": {"p50": _pct(control, 50), "p99": _pct(control, 99)},
        "camera_size": settings.camera_size,
        "camera_mesh_faces": settings.camera_mesh_faces,
        # Distinct frames per second each camera delivered while the control loop ran.
        "camera_fps": {
            name: {"p50": _pct(w, 50), "min": min(w) if w else float("nan")}
            for name, w in fps.items()
        },
        "camera_render_ms": render_ms,  # mean per frame, the render thread's last second
        "render_cost": {
            "full": render_cost(model, qpos, 0),
            "simplified": render_cost(model, qpos, settings.camera_mesh_faces),
        },
        "twin": {
            "bodies": len(info.names),
            "glb_mb": round(len(glb) / 1e6, 2),
            "glb_build_s": round(glb_s, 2),
            "messages_per_s": round(twin_messages / wall, 1),
            "bytes_per_s": round(twin_messages / wall * twin.encoder.size),
            "cpu_percent_of_core": round(100 * twin_cpu / 1e9 / wall, 2),
        },
    }


def sampled(key: str) -> dict[str, Any]:
    """The render cost alone on a task's scene (its first init state, as the worker starts)."""
    robot = LiberoRobot(libero.SPEC, resolve_task(key))
    try:
        robot.start()
        time.sleep(0.3)
        assert robot.sim is not None
        qpos = robot.sim.qpos_snapshot()
        faces = Settings(robot="libero").camera_mesh_faces
        return {
            "language": robot.task.language,
            "full": render_cost(robot.sim.model, qpos, 0),
            "simplified": render_cost(robot.sim.model, qpos, faces),
        }
    finally:
        robot.stop()


def webrtc(key: str, seconds: float = 6.0) -> dict[str, Any]:
    """Both cameras over WebRTC to one aiortc viewer while an operator drives (video_probe)."""
    from tests.tools.video_probe import in_loopback_netns

    prefix = in_loopback_netns()
    if prefix is None:
        return {"skipped": "needs a loopback-only network namespace (unshare -n as root)"}
    args = ["--seconds", str(seconds), "--drive", "--telemetry"]
    args += ["--robot", "libero", "--libero-task", key, "--cameras", "all"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "tests.tools.video_probe", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
    )
    if proc.returncode != 0:
        return {"error": proc.stderr[-3000:]}
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    t = r["telemetry"]
    got = r["viewers"][0]["cameras"]
    return {
        "received": {
            name: {k: v.get(k) for k in ("fps", "latency_p50_ms", "latency_p95_ms", "frames")}
            for name, v in got.items()
        },
        "control_period_ms": t["control"]["period_ms"],
        "deadline_misses": t["control"]["deadline_misses"],
    }


def run(run_s: float = RUN_S) -> dict[str, Any]:
    out: dict[str, Any] = {"run_s": run_s, "tasks": {}, "sampled": {}, "webrtc": {}}
    out["load_before"] = round(os.getloadavg()[0], 1)
    for key in PAPER_TASKS:
        out["tasks"][key] = _task(key, run_s)
    for key in SAMPLED_TASKS:
        out["sampled"][key] = sampled(key)
    for key in PAPER_TASKS:
        out["webrtc"][key] = webrtc(key)
    out["load_after"] = round(os.getloadavg()[0], 1)
    return out


if __name__ == "__main__":
    parts = sys.argv[1:]
    if parts and parts[0] == "--task":
        print(json.dumps(_task(parts[1], RUN_S), indent=1))
    elif parts and parts[0] == "--sampled":
        print(json.dumps(sampled(parts[1]), indent=1))
    elif parts and parts[0] == "--webrtc":
        print(json.dumps(webrtc(parts[1]), indent=1))
    else:
        print(json.dumps(run(), indent=1))
