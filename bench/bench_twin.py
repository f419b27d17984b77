"""What the headset twin costs: GLB export per setup, pose-stream bytes/s, and its server CPU.

Per registered setup: the scene GLB built from scratch (seconds, MB), the `XRP1` message size, and
the pose stream sampled for a few seconds while the sim arm sweeps its joints (so every message is
sent): messages per second, bytes per second to one page, and the `twin-poses` thread's CPU time
as a share of one core. Then the page's XR frame rate and frame gaps under headless Chromium +
SwiftShader without and with the Panda twin (bench/twin_frame_time.mjs, ~25 s; skipped without
Chromium or a built page). SwiftShader renders on the CPU, so this is a worst case, not a headset.
"""

from __future__ import annotations

import io
import json
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import trimesh

from robots.registry import get_setup, setup_names
from robots.spec import RobotCommand
from server.twin.export import build_glb
from server.twin.scene import SceneInfo
from server.twin.stream import PoseSource

SAMPLE_S = 3.0
FRAME_TIME_SCRIPT = Path(__file__).with_name("twin_frame_time.mjs")
SWEEP_RAD = 0.3


def _triangles(glb: bytes) -> int:
    scene = trimesh.load(io.BytesIO(glb), file_type="glb", force="scene")
    assert isinstance(scene, trimesh.Scene)
    return int(sum(len(g.faces) for g in scene.geometry.values() if isinstance(g, trimesh.Trimesh)))


def _setup(name: str, sample_s: float) -> dict[str, Any]:
    make_sim = get_setup(name).make_sim
    assert make_sim is not None
    robot = make_sim()
    model = robot.model
    spec = robot.spec
    info = SceneInfo(model, spec)
    t0 = time.perf_counter()
    glb = build_glb(info)
    build_s = time.perf_counter() - t0
    control = SimpleNamespace(targets={})
    runtime: Any = SimpleNamespace(robot=robot, spec=spec, control=control)
    source = PoseSource(runtime, info)
    robot.start()
    try:
        source.start()
        source.subscribe()
        homes = {arm.name: np.array(arm.home_q) for arm in spec.arms}
        m0, cpu0 = source.messages, source.cpu_ns
        t_start = time.monotonic()
        while (elapsed := time.monotonic() - t_start) < sample_s:
            arm_q = {k: q + SWEEP_RAD * np.sin(2.0 * elapsed) for k, q in homes.items()}
            robot.command(RobotCommand(arm_q=arm_q, grippers={}))
            time.sleep(0.01)
        wall = time.monotonic() - t_start
        messages = source.messages - m0
        cpu_ns = source.cpu_ns - cpu0
        source.stop()
    finally:
        robot.stop()
    rate = messages / wall
    return {
        "bodies": len(info.names),
        "arms": len(info.arms),
        "glb_mb": round(len(glb) / 1e6, 2),
        "glb_build_s": round(build_s, 2),
        "triangles": _triangles(glb),
        "skipped_geoms": len(info.skipped),
        "message_bytes": source.encoder.size,
        "messages_per_s": round(rate, 1),
        "bytes_per_s": round(rate * source.encoder.size),
        "cpu_per_message_us": round(cpu_ns / 1e3 / max(messages, 1), 1),
        "cpu_percent_of_core": round(100 * cpu_ns / 1e9 / wall, 2),
    }


def _page_frame_time() -> dict[str, Any]:
    try:
        done = subprocess.run(
            ["node", str(FRAME_TIME_SCRIPT)],
            cwd=FRAME_TIME_SCRIPT.parent.parent,
            capture_output=True,
            text=True,
            timeout=180,
        )
        return dict(json.loads(done.stdout.strip().splitlines()[-1]))
    except (OSError, subprocess.SubprocessError, ValueError, IndexError) as exc:
        return {"skipped": f"{type(exc).__name__}: {exc}"}


def run(sample_s: float = SAMPLE_S) -> dict[str, Any]:
    return {
        "sample_s": sample_s,
        "setups": {
            name: _setup(name, sample_s)
            for name in setup_names()
            if get_setup(name).make_sim is not None  # libero: bench_libero
        },
        "page_swiftshader_panda": _page_frame_time(),
    }


if __name__ == "__main__":
    import json
    import os
    from pathlib import Path

    shared = Path(__file__).resolve().parent.parent.parent / "shared" / "menagerie"
    if "MENAGERIE_ROOT" not in os.environ and shared.is_dir():
        os.environ["MENAGERIE_ROOT"] = str(shared)
    print(json.dumps(run(), indent=1))
