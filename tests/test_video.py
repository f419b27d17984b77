"""Camera feeds over WebRTC: a headless aiortc viewer (tests/tools/video_probe.py) watches the sim
scene camera through `/ws` signaling, inside a loopback-only network namespace, so every packet
stays on 127.0.0.1. Plus the pieces: capture stamps, codec order, camera selection, faults."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from server.cameras import parse_devices, selected_sim_cameras
from server.cameras.opencv import OpenCVCamera
from server.cameras.stamp import read_stamp, stamp_ms, stamped, unwrap_ms
from server.cameras.webrtc import codec_preferences, loopback_candidates_only
from server.messages import VideoStats
from tests.setup_helpers import IN_CI, loopback_netns_or_skip
from tests.tools.launch import REPO, unnamed_native_pools


def test_stamp_round_trip_and_unwrap() -> None:
    rgb = np.full((240, 320, 3), 90, dtype=np.uint8)
    t_ns = 123_456_789_000_000
    out = stamped(rgb, t_ns)
    assert read_stamp(rgb) is None  # the original is untouched: the recorder keeps it clean
    assert read_stamp(out) == stamp_ms(t_ns)
    now_ms = t_ns // 1_000_000 + 40
    assert unwrap_ms(read_stamp(out) or 0, now_ms) == t_ns // 1_000_000
    small = stamped(np.zeros((120, 160, 3), dtype=np.uint8), t_ns)
    assert read_stamp(small) == stamp_ms(t_ns)


def test_codec_order_and_loopback_filter() -> None:
    vp8_first = [c.mimeType for c in codec_preferences("vp8")]
    assert vp8_first[0] == "video/VP8" and "video/H264" in vp8_first
    h264 = [c for c in codec_preferences("h264") if c.mimeType == "video/H264"]
    assert h264 and all(c.parameters["profile-level-id"].startswith("42e0") for c in h264)
    sdp = "v=0\r\na=candidate:1 1 udp 1 10.0.0.5 5000 typ host\r\na=candidate:2 1 udp 1 127.0.0.1 5001 typ host\r\n"
    assert "10.0.0.5" not in loopback_candidates_only(sdp)
    assert "127.0.0.1 5001" in loopback_candidates_only(sdp)


def test_camera_selection() -> None:
    declared = ("scene", "wrist")
    assert selected_sim_cameras("none", declared) == []
    assert selected_sim_cameras("all", declared) == ["scene", "wrist"]
    assert selected_sim_cameras("wrist", declared) == ["wrist"]
    with pytest.raises(ValueError, match="not cameras of this setup"):
        selected_sim_cameras("scene,top", declared)
    assert parse_devices("front=0,top=/dev/video2") == [("front", 0), ("top", "/dev/video2")]
    with pytest.raises(ValueError):
        parse_devices("front")


def test_missing_real_camera_is_no_signal(caplog: pytest.LogCaptureFixture) -> None:
    cam = OpenCVCamera("front", "/nonexistent/video9", width=320, height=240, fps=30)
    cam.start()
    try:
        deadline = time.monotonic() + 5
        while cam.stats.error is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cam.stats.summary()["state"] == "no_signal"
        assert cam.latest() is None
    finally:
        cam.stop()
    errors = [r for r in caplog.records if r.levelname == "ERROR" and "front" in r.getMessage()]
    assert len(errors) == 1  # one clear line, not one per retry


def test_sim_and_real_cameras_stream_over_webrtc_and_silent_viewer_is_reaped(
    tmp_path: Path,
) -> None:
    """The sim scene camera and a real camera (OpenCV; a clip stands in for the device) through
    the same path."""
    prefix = loopback_netns_or_skip()
    if not IN_CI:
        pytest.importorskip("cv2")
    clip = tmp_path / "front.mp4"
    _red_clip(clip, frames=600)
    cmd = [
        *prefix,
        sys.executable,
        "-m",
        "tests.tools.video_probe",
        "--seconds",
        "5",
        "--reap",
        "--cameras",
        "scene",
        "--camera-size",
        "320x240",
        "--camera-devices",
        f"front={clip}",
    ]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    viewer = result["viewers"][0]
    scene = viewer["cameras"]["scene"]
    detail = json.dumps({k: v for k, v in result.items() if k != "status"})[-4000:]
    assert scene["fps"] >= 15.0, detail
    assert scene["size"] == [320, 240]
    assert scene["unstamped"] == 0 and scene["latency_p95_ms"] is not None, detail
    front = viewer["cameras"]["front"]
    assert front["fps"] >= 15.0 and front["size"] == [320, 240], detail
    assert result["status"]["video"]["cameras"]["front"]["kind"] == "opencv"
    # VP8 first, H.264 offered too; only loopback candidates leave the server.
    assert viewer["offered_codecs"][0] == "VP8" and "H264" in viewer["offered_codecs"]
    assert viewer["offer_candidates"]
    assert all(" 127.0.0.1 " in c for c in viewer["offer_candidates"])
    # /api/status: the camera and what the page reported
    video = result["status"]["video"]
    assert video["cameras"]["scene"]["kind"] == "sim"
    assert video["cameras"]["scene"]["frames"] > 0
    assert video["viewers"] == 1 and video["cameras"]["scene"]["viewers"] == 1
    assert video["viewer_codecs"] == ["VP8"]
    assert video["cameras"]["front"]["state"] == "ok", video
    assert video["cameras"]["scene"]["state"] == "ok"
    assert video["cameras"]["scene"]["latency_ms"]["p95"] is not None  # as the viewer reported
    assert result["viewers_while_watched"] == 1
    # Every thread the OS shows is named (`ps -L`, `top -H`), but for the BLAS pools numpy and
    # scipy start at import, before anything has a name (docs/architecture.md "Threads").
    server_threads, core_threads = result["threads"]["server"], result["threads"]["core"]
    assert server_threads[0] == "xrteach", server_threads  # the event loop: the main thread
    assert {"camera-front", "sim-render", "core-monitor"} <= set(server_threads), server_threads
    assert any(n.startswith("executor_") for n in server_threads), server_threads  # encoders
    assert core_threads[0] == "xrteach-core", core_threads
    assert {"control-loop", "core-fast", "sim-physics"} <= set(core_threads), core_threads
    bare = Path(sys.executable).name[:15]  # what a thread started before any naming shows
    for names in (server_threads, core_threads):
        assert names.count(bare) <= unnamed_native_pools(), " ".join(names)
    assert result["reaped_after_s"] is not None and result["reaped_after_s"] <= 10.0, detail
    assert "video_stats" in (result["reaped_viewer_told"] or ""), detail  # `video_closed` sent


async def test_no_cameras_answers_video_none_and_bad_answers_are_refused() -> None:
    from server.cameras.webrtc import VideoError, VideoService
    from server.config import Settings

    service = VideoService({}, Settings())
    assert (await service.offer(1)).type == "video_none"
    with pytest.raises(VideoError) as err:
        await service.answer(1, "v=0")
    assert err.value.code == "no_offer"
    assert service.summary()["viewers"] == 0
    await service.close()


def test_recorder_records_the_sim_camera(tmp_path: Path) -> None:
    """The same camera object feeds the recorder: --cameras scene adds observation.images.scene."""
    from tests.tools.client import HandStreamer
    from tests.tools.launch import start_server

    dataset = tmp_path / "ds"
    srv = start_server(
        tmp_path, "--dataset", str(dataset), "--cameras", "scene", "--camera-size", "160x120"
    )
    try:
        with HandStreamer(srv.ws_url) as op:
            time.sleep(0.5)
            assert srv.post("/api/teleop/engage").status_code == 200
            r = srv.post("/api/recording/start", {"task": "camera check"})
            assert r.status_code == 200, r.text
            op.move_right([0.0, 0.0, -0.08], 1.5)  # the arm moves: frames are really rendered
            stop = srv.post("/api/recording/stop", {"keep": True})
        assert stop.status_code == 200, stop.text
        assert stop.json()["episode"]["cameras"] == ["scene"]
        video = srv.status()["video"]["cameras"]["scene"]
        assert video["kind"] == "sim" and video["frames"] > 10
    finally:
        srv.stop()
    videos = list((dataset / "videos" / "observation.images.scene").rglob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_h264_when_preferred() -> None:
    """--stream-codec h264: H.264 constrained baseline first in the offer, and it flows."""
    prefix = loopback_netns_or_skip()
    args = ["--seconds", "3", "--cameras", "scene", "--camera-size", "320x240"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "tests.tools.video_probe", *args, "--stream-codec", "h264"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    viewer = json.loads(proc.stdout.strip().splitlines()[-1])["viewers"][0]
    assert viewer["offered_codecs"][0] == "H264"
    assert viewer["cameras"]["scene"]["fps"] >= 15.0, viewer


def _red_clip(path: Path, frames: int = 20) -> None:
    import av

    with av.open(str(path), "w") as out:
        stream = out.add_stream("mpeg4", rate=30)
        stream.width, stream.height, stream.pix_fmt = 160, 120, "yuv420p"
        rgb = np.zeros((120, 160, 3), np.uint8)
        rgb[..., 0] = 230  # red
        for _ in range(frames):
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def test_opencv_camera_freshest_frames_then_no_signal_then_recovers(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real camera through OpenCV (a clip stands in for the device): RGB frames arrive, the
    end of the clip is a device that stopped delivering (one log line, no signal), and it is
    reopened and delivers again."""
    if not IN_CI:  # in CI it is a test dependency: a missing cv2 fails
        pytest.importorskip("cv2")
    import server.cameras.opencv as ocv

    monkeypatch.setattr(ocv, "REOPEN_AFTER_S", 0.5)
    clip = tmp_path / "clip.mp4"
    _red_clip(clip)
    cam = OpenCVCamera("front", str(clip), width=160, height=120, fps=30)
    caplog.set_level("INFO", logger="server.cameras.opencv")
    cam.start()
    try:
        deadline = time.monotonic() + 5
        while cam.latest() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        frame = cam.latest()
        assert frame is not None and frame.rgb.shape == (120, 160, 3)
        r, g, b = (float(frame.rgb[..., i].mean()) for i in range(3))
        assert r > 180 and g < 60 and b < 60, (r, g, b)  # RGB, not OpenCV's BGR
        while cam.stats.summary()["state"] != "no_signal" and time.monotonic() < deadline:
            time.sleep(0.02)
        assert cam.stats.summary()["state"] == "no_signal"
        first = cam.stats.frames
        deadline = time.monotonic() + 5
        while cam.stats.frames <= first and time.monotonic() < deadline:
            time.sleep(0.02)
        assert cam.stats.frames > first  # reopened, delivering again
    finally:
        cam.stop()
    messages = [r.getMessage() for r in caplog.records if r.name == "server.cameras.opencv"]
    assert any("stopped delivering" in m for m in messages)
    assert any("delivering again" in m for m in messages)


def test_sim_cameras_without_gl_are_no_signal_with_one_log_line(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import mujoco

    import server.cameras.sim as sim

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><camera name="scene" pos="1 0 1"/><geom size=".1"/></worldbody></mujoco>'
    )

    def no_gl(*args: object, **kwargs: object) -> None:
        raise RuntimeError("an OpenGL platform library has not been loaded")

    monkeypatch.setattr(sim.mujoco, "Renderer", no_gl)
    thread = sim.SimRenderThread(model, lambda: np.zeros(model.nq), fps=30.0)
    cam = thread.add("scene", width=64, height=48)
    with pytest.raises(ValueError, match="no camera named"):
        thread.add("wrist", width=64, height=48)
    cam.start()
    try:
        deadline = time.monotonic() + 3
        while cam.stats.error is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert cam.stats.summary()["state"] == "no_signal"
        assert cam.latest() is None
    finally:
        cam.stop()
    errors = [
        r for r in caplog.records if r.levelname == "ERROR" and "GL context" in r.getMessage()
    ]
    assert len(errors) == 1


async def test_page_reports_are_sanitized_and_summarized() -> None:
    from aiortc import RTCPeerConnection

    from server.cameras.webrtc import Peer, VideoService
    from server.config import Settings

    class FakeCamera:
        name, width, height, kind = "scene", 64, 48, "sim"
        stereo = None

        def __init__(self) -> None:
            from server.cameras import CameraStats

            self.stats = CameraStats()

        def wanted(self, now: float) -> bool:
            return True

    service = VideoService({"scene": FakeCamera()}, Settings())  # type: ignore[dict-item]
    peer = Peer(7, RTCPeerConnection(), {"0": "scene"}, answered=True, codec="VP8")
    service.peers[7] = peer
    stats = {
        "type": "video_stats",
        "cameras": {
            "scene": {"fps": 29.5, "latency_p50_ms": 40, "latency_p95_ms": float("nan")},
            "ghost": {"fps": 1},
            "bad": "x",
        },
    }
    service.report(7, VideoStats.model_validate(stats))  # as the socket validates it
    ghost = VideoStats.model_validate({"cameras": {"scene": {"fps": 1}}})
    service.report(8, ghost)  # no such peer: ignored
    assert peer.report == {"scene": {"fps": 29.5, "latency_p50_ms": 40.0}}
    cam = service.summary()["cameras"]["scene"]
    assert cam["viewers"] == 1 and cam["displayed_fps"] == [29.5]
    assert cam["latency_ms"] == {"p50": 40.0, "p95": None}
    assert service.summary()["viewer_codecs"] == ["VP8"]
    await service.close()
    assert service.peers == {}


def test_render_copy_meshes_simplified_within_budget_and_look_the_same() -> None:
    """server/cameras/lod.py: a dense mesh (a 20 k-triangle sphere) drops to ≤ the budget, every
    index stays in its mesh, and the 64² render of it barely changes."""
    import copy

    import mujoco

    from server.cameras.lod import simplify_meshes

    n = 100  # a UV sphere: n × n quads
    th, ph = np.meshgrid(np.linspace(0, np.pi, n + 1), np.linspace(0, 2 * np.pi, n + 1))
    verts = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1) * 0.1
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    xml = f"""<mujoco><asset><mesh name="ball" vertex="{" ".join(map(str, verts.ravel()))}"
      face="{" ".join(map(str, faces.ravel()))}"/></asset><worldbody>
      <light pos="0 0 1"/><camera name="cam" pos="0 -0.5 0" xyaxes="1 0 0 0 0 1"/>
      <geom type="mesh" mesh="ball" rgba="0.8 0.3 0.2 1"/></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    before = int(model.mesh_facenum[0])
    assert before > 15_000
    small = copy.copy(model)
    report = simplify_meshes(small, 1500)
    after = int(small.mesh_facenum[0])
    assert report.meshes == 1 and report.faces_before == before and report.faces_after == after
    assert 300 <= after <= 1500, after
    assert int(model.mesh_facenum[0]) == before  # the source model is untouched
    used = small.mesh_face[:after]
    assert used.min() >= 0 and used.max() < small.mesh_vertnum[0]
    images = []
    for m in (model, small):
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        with mujoco.Renderer(m, 64, 64) as r:
            r.update_scene(data, camera="cam")
            images.append(r.render().astype(float))
    assert images[0].std() > 10  # the ball is in view
    assert np.abs(images[0] - images[1]).mean() < 3.0, np.abs(images[0] - images[1]).mean()
