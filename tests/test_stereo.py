"""Stereo video (docs/video.md, "Stereo"): the sim stereo pair (two eyes of one physics state, the
disparity the baseline gives), the stamp in both halves, a real side-by-side camera through OpenCV
(a clip stands in for the device), and one WebRTC track per pair whose halves never tear."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt
import pytest

from robots.registry import get_setup
from server.cameras import build_cameras, selected_sim_cameras, stereo_source
from server.cameras.opencv import OpenCVCamera
from server.cameras.sim import SimRenderThread
from server.cameras.stamp import read_stamp, stamp_ms, stamped
from server.config import Settings
from tests.setup_helpers import IN_CI, loopback_netns_or_skip
from tests.tools.launch import REPO

# A camera at the origin looking along -z (x right, y up) and a white ball on a vertical slide,
# DEPTH in front of it, on a black background.
DEPTH = 0.5  # [m]
FOVY = 45.0  # [deg]
BALL_XML = f"""<mujoco><visual><headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/>
  <rgba haze="0 0 0 1"/></visual>
  <worldbody><camera name="scene" pos="0 0 0" xyaxes="1 0 0 0 1 0" fovy="{FOVY}"/>
  <body pos="0 0 -{DEPTH}"><joint name="lift" type="slide" axis="0 1 0"/>
  <geom type="sphere" size="0.01" rgba="1 1 1 1" contype="0" conaffinity="0"/></body>
  </worldbody></mujoco>"""


def _centroid(rgb: npt.NDArray[np.uint8]) -> tuple[float, float]:
    """(x, y) of the bright pixels [px]."""
    ys, xs = np.nonzero(rgb.mean(axis=2) > 128)
    assert len(xs) > 10, "the ball is not in view"
    return float(xs.mean()), float(ys.mean())


def test_sim_stereo_pair_is_one_state_with_the_baseline_disparity() -> None:
    """Both eyes of a pair are rendered from one qpos snapshot (the ball, moved at every
    snapshot, is at the same height in both), and the horizontal disparity of the ball is
    baseline·f/depth."""
    model = mujoco.MjModel.from_xml_string(BALL_XML)
    snapshots = 0

    def moving_qpos() -> np.ndarray:  # every snapshot 4 mm higher: a pair of two would differ
        nonlocal snapshots
        snapshots += 1
        return np.array([0.004 * (snapshots % 10) - 0.02])

    width, height, baseline = 320, 240, 0.063
    thread = SimRenderThread(model, moving_qpos, fps=60.0, always_on=True)
    thread.reuse_still = False
    cam = thread.add_stereo("stereo", "scene", width=width, height=height, baseline_m=baseline)
    assert (cam.width, cam.height, cam.eye_width) == (2 * width, height, width)
    assert cam.stereo is not None
    # hfov of one eye from MuJoCo's vertical fovy and the aspect
    hfov = 2 * np.degrees(np.arctan(np.tan(np.radians(FOVY / 2)) * width / height))
    assert cam.stereo.hfov_deg == pytest.approx(hfov, abs=0.01)
    cam.start()
    try:
        pairs = []
        deadline = time.monotonic() + 20
        last = None
        while len(pairs) < 6 and time.monotonic() < deadline:
            frame = cam.latest()
            if frame is not None and frame is not last:
                pairs.append(frame)
                last = frame
            time.sleep(0.01)
    finally:
        cam.stop()
    assert len(pairs) >= 6, f"{len(pairs)} pairs rendered in 20 s"
    f_px = (height / 2) / np.tan(np.radians(FOVY / 2))
    expected = baseline * f_px / DEPTH  # ≈ 36.5 px
    heights = []
    for frame in pairs:
        assert frame.rgb.shape == (height, 2 * width, 3)
        (xl, yl), (xr, yr) = _centroid(frame.rgb[:, :width]), _centroid(frame.rgb[:, width:])
        assert abs(yl - yr) < 0.5, (yl, yr)  # one state: no vertical parallax, same height
        assert xl - xr == pytest.approx(expected, abs=1.0), (xl, xr, expected)
        # parallel axes, the ball on the axis: each eye sees it half the disparity off centre
        assert xl - (width - 1) / 2 == pytest.approx(expected / 2, abs=1.0)
        heights.append(yl)
    assert max(heights) - min(heights) > 5, heights  # the ball did move between pairs


def test_stamp_in_both_halves() -> None:
    rgb = np.full((240, 640, 3), 90, dtype=np.uint8)
    t_ns = 987_654_321_000_000
    out = stamped(rgb, t_ns, halves=2)
    assert read_stamp(out, half=0, halves=2) == stamp_ms(t_ns)
    assert read_stamp(out, half=1, halves=2) == stamp_ms(t_ns)
    assert read_stamp(out) == stamp_ms(t_ns)  # a mono reader still finds the left one
    mono = stamped(rgb, t_ns)
    assert read_stamp(mono, half=1, halves=2) is None


def test_cameras_stereo_selects_the_scene_pair_of_every_setup_at_the_settings_baseline() -> None:
    assert stereo_source(("scene", "wrist")) == "scene"
    assert stereo_source(("head", "scene")) == "head"
    assert selected_sim_cameras("scene,stereo", ("scene", "wrist")) == ["scene", "stereo"]
    assert "stereo" not in selected_sim_cameras("all", ("scene", "wrist"))
    make_sim = get_setup("panda").make_sim
    assert make_sim is not None
    settings = Settings(cameras="stereo", camera_size="320x240", stereo_baseline=0.1)
    cameras = build_cameras(settings, make_sim())
    cam = cameras["stereo"]
    assert (cam.kind, cam.width, cam.height) == ("sim", 640, 240)
    assert cam.stereo is not None and cam.stereo.baseline_m == 0.1


def _side_by_side_clip(path: Path, eye: tuple[int, int], frames: int = 30) -> None:
    """A clip as a side-by-side stereo camera delivers it: left eye red, right eye blue, a white
    bar moving down both (the same row in both halves: one exposure)."""
    import av

    w, h = eye
    with av.open(str(path), "w") as out:
        stream = out.add_stream("mpeg4", rate=30)
        stream.width, stream.height, stream.pix_fmt = 2 * w, h, "yuv420p"
        stream.bit_rate = 4_000_000
        for k in range(frames):
            rgb = np.zeros((h, 2 * w, 3), np.uint8)
            rgb[:, :w, 0] = 220
            rgb[:, w:, 2] = 220
            rgb[(4 * k) % (h - 8) : (4 * k) % (h - 8) + 8] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def test_side_by_side_opencv_camera_keeps_left_left_and_one_exposure(tmp_path: Path) -> None:
    """A real side-by-side stereo camera through OpenCV, a clip in place of the device: frames
    arrive two eyes wide, the left eye's half on the left (red), the right's on the right
    (blue), the moving bar on the same row in both halves."""
    if not IN_CI:
        pytest.importorskip("cv2")
    clip = tmp_path / "sbs.mp4"
    _side_by_side_clip(clip, (160, 120))
    settings = Settings(
        cameras="none",
        camera_size="160x120",
        stereo_device=f"head={clip}",
        stereo_device_baseline=0.12,
        stereo_device_fov=100.0,
    )
    make_sim = get_setup("panda").make_sim
    assert make_sim is not None
    cam = build_cameras(settings, make_sim())["head"]
    assert isinstance(cam, OpenCVCamera)
    assert (cam.width, cam.height) == (320, 120)
    assert cam.stereo is not None and (cam.stereo.baseline_m, cam.stereo.hfov_deg) == (0.12, 100.0)
    cam.start()
    try:
        seen = []
        deadline = time.monotonic() + 8
        while len(seen) < 5 and time.monotonic() < deadline:
            frame = cam.latest()
            if frame is not None and (not seen or frame is not seen[-1]):
                seen.append(frame)
            time.sleep(0.03)
    finally:
        cam.stop()
    assert len(seen) >= 5
    for frame in seen:
        rgb = frame.rgb.astype(float)
        assert rgb.shape == (120, 320, 3)
        left, right = rgb[:, :160], rgb[:, 160:]
        assert left[..., 0].mean() > 150 and left[..., 2].mean() < 90, left.mean(axis=(0, 1))
        assert right[..., 2].mean() > 150 and right[..., 0].mean() < 90, right.mean(axis=(0, 1))
        bar_l = np.nonzero(left.min(axis=2).mean(axis=1) > 128)[0].mean()  # the bar's centre row
        bar_r = np.nonzero(right.min(axis=2).mean(axis=1) > 128)[0].mean()
        assert abs(bar_l - bar_r) <= 1.0, (bar_l, bar_r)


def test_stereo_pairs_stream_as_one_track_and_never_tear() -> None:
    """The sim stereo camera (320×240 per eye) to a headless viewer: one track, 640×240 frames,
    the stamps of both halves equal in every decoded frame, ≥ 15 fps; the offer and the status
    say it is side by side with its baseline and FOV."""
    prefix = loopback_netns_or_skip()
    args = ["--seconds", "4", "--cameras", "stereo", "--camera-size", "320x240"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "tests.tools.video_probe", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    viewer = result["viewers"][0]
    detail = json.dumps({k: v for k, v in result.items() if k != "status"})[-3000:]
    assert list(viewer["cameras"]) == ["stereo"], detail
    got = viewer["cameras"]["stereo"]
    assert got["size"] == [640, 240], detail
    assert got["fps"] >= 15.0, detail
    assert got["frames"] > 30 and got["unstamped"] == 0, detail
    assert got["pairs_checked"] == got["frames"] and got["torn_pairs"] == 0, detail
    (offered,) = viewer["offer_cameras"]
    assert offered["layout"] == "side_by_side" and offered["baseline_m"] == 0.063
    assert offered["hfov_deg"] == pytest.approx(69.5, abs=0.1)  # panda scene camera: fovy 55°, 4:3
    status = result["status"]["video"]["cameras"]["stereo"]
    assert status["stereo"]["baseline_m"] == 0.063 and status["size"] == [640, 240]
    assert status["frames"] > 30


def test_every_setup_with_a_simulation_has_the_stereo_pair_s_source_camera() -> None:
    """`--cameras stereo` on every setup: its head (else scene) camera is in the scene model."""
    from robots.registry import setup_names

    checked = []
    for name in setup_names():
        setup = get_setup(name)
        if setup.make_sim is None:  # LIBERO's scene comes from its worker (docs/libero.md)
            continue
        source = stereo_source(setup.spec.cameras)
        model = setup.make_sim().model
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, source) >= 0, (name, source)
        checked.append(name)
    assert len(checked) >= 5, checked
