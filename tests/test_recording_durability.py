"""Durability: episodes append across restarts; `kill -9` mid-episode never harms earlier ones."""

from __future__ import annotations

import hashlib
import signal
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from robots.registry import get_setup
from server.recording.check import check_dataset, list_episodes
from server.recording.dataset import Dataset
from server.recording.features import VideoOptions, build_features
from tests.conftest import RunningServer, start_server
from tests.tools.client import HandStreamer

FPS = 30


def record(srv: RunningServer, task: str, seconds: float, *, keep: bool = True) -> dict:
    with HandStreamer(srv.ws_url) as op:
        time.sleep(0.3)
        r = srv.post("/api/recording/start", {"task": task})
        assert r.status_code == 200, r.text
        op.move_right([0.0, 0.0, -0.05], seconds)
        r = srv.post("/api/recording/stop", {"keep": keep})
    assert r.status_code == 200, r.text
    return r.json()


def digest(paths: list[Path]) -> dict[str, str]:
    return {
        p.name + str(i): hashlib.sha256(p.read_bytes()).hexdigest() for i, p in enumerate(paths)
    }


def committed_files(dataset: Path, episodes: range) -> list[Path]:
    out = []
    for ep in episodes:
        out.append(dataset / f"data/chunk-000/file-{ep:03d}.parquet")
        out.append(dataset / f"videos/observation.images.synthetic0/chunk-000/file-{ep:03d}.mp4")
    return out


def kill9(srv: RunningServer) -> None:
    srv.process.send_signal(signal.SIGKILL)
    srv.process.wait(timeout=10)


def test_restart_appends_and_kill_9_keeps_earlier_episodes(tmp_path: Path) -> None:
    dataset = tmp_path / "ds"
    args = ("--dataset", str(dataset), "--synthetic-cameras", "1")

    srv = start_server(tmp_path, *args)
    try:
        first = record(srv, "first", 1.5)
    finally:
        srv.stop()  # SIGTERM: a clean shutdown
    srv = start_server(tmp_path, *args)
    try:
        second = record(srv, "second", 1.5)
        assert second["episode"]["index"] == 1
        before = digest(committed_files(dataset, range(2)))
        # Third episode: killed 2.6 s in (two flushed seconds on disk).
        op = HandStreamer(srv.ws_url).start()
        assert srv.post("/api/recording/start", {"task": "third, cut"}).status_code == 200
        time.sleep(2.6)
        kill9(srv)
        op.stop()
    finally:
        if srv.process.poll() is None:
            srv.stop()
    assert (dataset / ".staging").is_dir()
    assert check_dataset(dataset)[-1].startswith(".staging/")  # earlier episodes still check
    assert len(check_dataset(dataset)) == 1

    srv = start_server(tmp_path, *args)
    try:
        log = srv.log()
        assert "episode 2 was cut by a crash: recovered" in log, log[-2000:]
        episodes = srv.get("/api/episodes").json()["episodes"]
        assert [e["index"] for e in episodes] == [0, 1, 2]
        assert [e["task"] for e in episodes] == ["first", "second", "third, cut"]
        assert (
            episodes[0]["length"] == first["frames"] and episodes[1]["length"] == second["frames"]
        )
        assert 1.9 <= episodes[2]["duration_s"] <= 2.7, episodes[2]  # up to the last flush
        assert digest(committed_files(dataset, range(2))) == before
        assert check_dataset(dataset) == []
        # A crash less than a second in: nothing worth keeping, removed.
        op = HandStreamer(srv.ws_url).start()
        assert srv.post("/api/recording/start", {"task": "fourth, too short"}).status_code == 200
        time.sleep(0.5)
        kill9(srv)
        op.stop()
    finally:
        if srv.process.poll() is None:
            srv.stop()

    srv = start_server(tmp_path, *args)
    try:
        assert "episode 3 was cut by a crash with" in srv.log() and "removed" in srv.log()
        assert len(srv.get("/api/episodes").json()["episodes"]) == 3
        fifth = record(srv, "after the crashes", 1.2)
        assert fifth["episode"]["index"] == 3
    finally:
        srv.stop()
    assert check_dataset(dataset) == []
    assert [e["task"] for e in list_episodes(dataset)][-1] == "after the crashes"
    table = pq.read_table(dataset / "data/chunk-000/file-003.parquet")
    assert table["index"][0].as_py() == sum(e["length"] for e in list_episodes(dataset)[:3])


def test_a_dataset_of_another_fps_or_setup_is_refused(tmp_path: Path) -> None:
    spec = get_setup("panda").spec
    video = VideoOptions()
    ds = Dataset(
        tmp_path, features=build_features(spec, {}, FPS, video), fps=FPS, robot_type="panda"
    )
    ds.open()
    writer = ds.begin("one")
    values = {"observation.state": 0.0}
    for _ in range(5):
        writer.add(values, {})
    assert ds.commit(writer) is not None

    other_fps = Dataset(
        tmp_path, features=build_features(spec, {}, 15, video), fps=15, robot_type="panda"
    )
    other_fps.open()
    assert other_fps.mismatch is not None and "fps is 30" in other_fps.mismatch
    with_camera = Dataset(
        tmp_path,
        features=build_features(spec, {"wrist": (240, 320)}, FPS, video),
        fps=FPS,
        robot_type="panda",
    )
    with_camera.open()
    assert with_camera.mismatch is not None
    assert "observation.images.wrist" in with_camera.mismatch
    with pytest.raises(ValueError, match="does not match"):
        with_camera.begin("two")
    assert check_dataset(tmp_path) == []
