"""The one camera protocol (server/cameras/base.py): a synthetic camera is a `Camera` end to end."""

from __future__ import annotations

import threading
import time

from robots.registry import get_setup
from server.cameras import Camera, SyntheticCamera, build_cameras
from server.config import Settings


def test_synthetic_camera_publishes_at_its_rate_on_its_own_thread_and_stops() -> None:
    camera: Camera = SyntheticCamera("s0", width=64, height=48, fps=50.0)
    assert camera.latest() is None
    camera.start()
    camera.start()  # a second start starts nothing
    try:
        assert [t.name for t in threading.enumerate()].count("camera-s0") == 1
        time.sleep(1.2)
        frame = camera.latest()
        assert frame is not None and frame.rgb.shape == (48, 64, 3)
        assert 0 <= time.monotonic_ns() - frame.t_capture_ns < 200_000_000
        summary = camera.stats.summary(wanted=camera.wanted(time.monotonic()))
        assert summary["state"] == "ok"
        assert 35.0 <= summary["fps"] <= 55.0, summary  # 50 Hz, on a loaded machine
    finally:
        camera.stop()
    assert "camera-s0" not in [t.name for t in threading.enumerate()]


def test_build_cameras_gives_synthetic_cameras_of_the_settings_size() -> None:
    make_sim = get_setup("panda").make_sim
    assert make_sim is not None
    robot = make_sim()
    cameras = build_cameras(
        Settings(synthetic_cameras=2, synthetic_camera_size="32x24", cameras="none"), robot
    )
    assert list(cameras) == ["synthetic0", "synthetic1"]
    assert {(c.kind, c.width, c.height) for c in cameras.values()} == {("synthetic", 32, 24)}
