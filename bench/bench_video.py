"""Camera feeds: sim render rate, encode cost, loopback capture→decode latency, control timing.

- `render`: the `sim-render` thread alone (scene camera of the sim Panda, every frame really
  rendered: still-scene reuse off), at 640×480 and 320×240, in a child process with MUJOCO_GL.
- `encode_ms`: aiortc's own VP8 and H.264 encoders on rendered 640×480 frames (incl. RGB→YUV).
- `viewers_<n>`: a fresh server streaming the 640×480 scene camera at 30 fps while a scripted
  operator drives the arm at 90 Hz (so every frame is rendered), watched by n headless aiortc
  viewers (tests/tools/video_probe.py). Run inside a loopback-only network namespace (`unshare -n`),
  so all traffic stays on 127.0.0.1. Latency = capture stamp → decoded in the viewer (same
  machine, same monotonic clock). The viewers decode on this machine too, which a headset would not.
- `stereo`: the sim stereo pair (docs/video.md, "Stereo") against mono at the same per-eye size:
  the render thread alone rendering 2 × 640×480 pairs, then a fresh server per layout
  (`--cameras scene` / `--cameras stereo`, 640×480 per eye, 30 fps, the arm driven) with one
  viewer: received fps, capture→decode p50/p95, the torn pairs the viewer saw, and the server
  process's CPU while watched (the added CPU is stereo's minus mono's).
"""

from __future__ import annotations

import fractions
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
PHASE_S = 8.0
RENDER_S = 3.0
ENCODE_FRAMES = 60


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    shared = REPO.parent / "shared" / "menagerie"
    if "MENAGERIE_ROOT" not in env and shared.is_dir():
        env["MENAGERIE_ROOT"] = str(shared)
    return env


def _child(mode: str, arg: str) -> dict[str, Any]:
    proc = subprocess.run(
        [sys.executable, "-m", "bench.bench_video", mode, arg],
        cwd=REPO,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=180,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-3000:])
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def render_rate(size: str, seconds: float = RENDER_S, stereo: bool = False) -> dict[str, Any]:
    """(child process) frames/s of the render thread on the scene camera (or its stereo pair:
    pairs/s, `size` per eye)."""
    from robots.base import DriverRequest
    from robots.registry import get_setup
    from server.cameras import SimRenderThread, parse_size

    width, height = parse_size(size)
    robot: Any = get_setup("panda").default_robot(DriverRequest(host=""))
    thread = SimRenderThread(robot.model, robot.qpos_snapshot, fps=200.0, always_on=True)
    thread.reuse_still = False
    if stereo:
        cam = thread.add_stereo("stereo", "scene", width=width, height=height, baseline_m=0.063)
    else:
        cam = thread.add("scene", width=width, height=height)
    thread.start()
    deadline = time.monotonic() + 20
    while cam.latest() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    n0, t0 = thread.rendered, time.monotonic()
    time.sleep(seconds)
    n1, t1 = thread.rendered, time.monotonic()
    render_ms = thread.render_ms
    thread.stop()
    return {"fps": round((n1 - n0) / (t1 - t0), 1), "render_ms": round(render_ms, 2)}


def encode_cost(frames: int = ENCODE_FRAMES) -> dict[str, Any]:
    """(child process) ms per 640×480 frame in aiortc's encoders, on rendered sim frames."""
    import av
    import numpy as np
    from aiortc.codecs import get_encoder
    from aiortc.rtcrtpparameters import RTCRtpCodecParameters

    from robots.base import DriverRequest
    from robots.registry import get_setup
    from server.cameras import SimRenderThread
    from server.cameras.stamp import stamped

    robot: Any = get_setup("panda").default_robot(DriverRequest(host=""))
    thread = SimRenderThread(robot.model, robot.qpos_snapshot, fps=30.0, always_on=True)
    cam = thread.add("scene", width=640, height=480)
    thread.start()
    deadline = time.monotonic() + 20
    while (frame := cam.latest()) is None and time.monotonic() < deadline:
        time.sleep(0.05)
    thread.stop()
    assert frame is not None, "no frame rendered"
    out: dict[str, Any] = {}
    h264: dict[str, int | str | None] = {"packetization-mode": "1", "profile-level-id": "42e01f"}
    for name, mime, params in (("vp8", "video/VP8", {}), ("h264", "video/H264", h264)):
        codec = RTCRtpCodecParameters(
            mimeType=mime, clockRate=90000, payloadType=96, parameters=params
        )
        encoder = get_encoder(codec)
        times = []
        sizes = []
        for k in range(frames):
            t0 = time.perf_counter()
            rgb = stamped(frame.rgb, k * 33_000_000)
            video = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            video.pts = k * 3000
            video.time_base = fractions.Fraction(1, 90000)
            payloads, _ = encoder.encode(video, force_keyframe=(k == 0))
            times.append((time.perf_counter() - t0) * 1000)
            sizes.append(sum(len(p) for p in payloads))
        steady = times[5:]
        out[name] = {
            "ms_p50": round(float(np.percentile(steady, 50)), 2),
            "ms_p95": round(float(np.percentile(steady, 95)), 2),
            "kib_per_frame": round(float(np.mean(sizes[5:])) / 1024, 2),
        }
    return out


def _viewers_phase(n: int, seconds: float) -> dict[str, Any]:
    from tests.tools.video_probe import in_loopback_netns

    prefix = in_loopback_netns()
    if prefix is None:
        return {"skipped": "needs a loopback-only network namespace (unshare -n as root)"}
    args = ["--seconds", str(seconds), "--viewers", str(n), "--drive", "--telemetry"]
    args += ["--cameras", "scene", "--camera-size", "640x480", "--camera-fps", "30"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "tests.tools.video_probe", *args],
        cwd=REPO,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=180,
    )
    if proc.returncode != 0:
        return {"error": proc.stderr[-3000:]}
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    t = r["telemetry"]
    out: dict[str, Any] = {
        "control_period_ms": t["control"]["period_ms"],
        "control_work_ms": t["control"]["work_ms"],
        "deadline_misses": t["control"]["deadline_misses"],
        "pipeline_ms": t["pipeline_ms"],
        "camera": r["status"]["video"]["cameras"]["scene"],
    }
    out["received"] = [v["cameras"].get("scene") for v in r["viewers"]]
    return out


def _layout_phase(camera: str, seconds: float) -> dict[str, Any]:
    """One viewer of `camera` (scene or stereo) at 640×480 per eye, 30 fps, the arm driven."""
    from tests.tools.video_probe import in_loopback_netns

    prefix = in_loopback_netns()
    if prefix is None:
        return {"skipped": "needs a loopback-only network namespace (unshare -n as root)"}
    args = ["--seconds", str(seconds), "--viewers", "1", "--drive"]
    args += ["--cameras", camera, "--camera-size", "640x480", "--camera-fps", "30"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "tests.tools.video_probe", *args],
        cwd=REPO,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=180,
    )
    if proc.returncode != 0:
        return {"error": proc.stderr[-3000:]}
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    got = r["viewers"][0]["cameras"].get(camera) or {}
    return {
        "size": got.get("size"),
        "fps_received": got.get("fps"),
        "latency_p50_ms": got.get("latency_p50_ms"),
        "latency_p95_ms": got.get("latency_p95_ms"),
        "torn_pairs": got.get("torn_pairs"),
        "pairs_checked": got.get("pairs_checked"),
        "source_fps": r["status"]["video"]["cameras"][camera]["fps"],
        "server_cpu_percent": r["server_cpu_percent"],
    }


def stereo(phase_s: float = PHASE_S) -> dict[str, Any]:
    """Stereo against mono at 640×480 per eye: render rate, then streamed to one viewer."""
    out: dict[str, Any] = {"render_pairs": _child("--render-stereo", "640x480")}
    mono = out["mono"] = _layout_phase("scene", phase_s)
    pair = out["stereo"] = _layout_phase("stereo", phase_s)
    if "latency_p95_ms" in mono and "latency_p95_ms" in pair:
        p95_m, p95_s = mono["latency_p95_ms"], pair["latency_p95_ms"]
        out["added_p95_ms"] = None if None in (p95_m, p95_s) else round(p95_s - p95_m, 1)
        out["added_server_cpu_percent"] = round(
            pair["server_cpu_percent"] - mono["server_cpu_percent"], 1
        )
        out["goals"] = {
            "stereo_fps>=30": (pair["fps_received"] or 0) >= 30,
            "stereo_p95_within_10ms_of_mono": out["added_p95_ms"] is not None
            and out["added_p95_ms"] <= 10,
            "no_torn_pairs": pair["torn_pairs"] == 0,
        }
    return out


def run(phase_s: float = PHASE_S) -> dict[str, Any]:
    results: dict[str, Any] = {"phase_s": phase_s}
    results["render"] = {size: _child("--render", size) for size in ("640x480", "320x240")}
    results["encode_ms"] = _child("--encode", "640x480")
    for n in (0, 1, 2):
        results[f"viewers_{n}"] = _viewers_phase(n, phase_s)
    one = results["viewers_1"]
    if "received" in one and one["received"] and one["received"][0]:
        got = one["received"][0]
        results["capture_to_decode_ms"] = {
            "p50": got["latency_p50_ms"],
            "p95": got["latency_p95_ms"],
            "fps_received": got["fps"],
        }
    goals: dict[str, Any] = {"render_640x480_fps>=25": results["render"]["640x480"]["fps"] >= 25}
    if "capture_to_decode_ms" in results:
        goals["capture_to_decode_p95<=80ms"] = results["capture_to_decode_ms"]["p95"] <= 80
    for n in (1, 2):
        phase = results[f"viewers_{n}"]
        if "pipeline_ms" in phase:
            goals[f"pipeline_p99<=2ms_with_{n}_viewers"] = phase["pipeline_ms"]["p99"] <= 2.0
            goals[f"control_misses_with_{n}_viewers"] = phase["deadline_misses"]
    results["stereo"] = stereo(phase_s)
    results["goals"] = goals
    return results


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--render":
        print(json.dumps(render_rate(sys.argv[2])))
    elif len(sys.argv) == 3 and sys.argv[1] == "--render-stereo":
        print(json.dumps(render_rate(sys.argv[2], stereo=True)))
    elif len(sys.argv) == 3 and sys.argv[1] == "--encode":
        print(json.dumps(encode_cost()))
    elif len(sys.argv) == 2 and sys.argv[1] == "--stereo":  # the stereo phases alone
        print(json.dumps(stereo(), indent=1))
    else:
        print(json.dumps(run(), indent=1))
