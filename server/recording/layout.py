"""Where things live in a LeRobot v3 dataset folder, and crash-safe ways to put them there."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
STAGING_DIR = ".staging"  # episodes being recorded (or left behind by a crash)
ORPHANS_DIR = ".orphans"  # episodes whose commit failed, set aside (not part of the dataset)


def chunk_file(episode_index: int) -> tuple[int, int]:
    """One data file and one video file per episode: (chunk_index, file_index)."""
    return divmod(episode_index, CHUNKS_SIZE)


def episode_row(index: int, task: str, length: int, from_index: int) -> dict[str, Any]:
    """The first columns of an episode's meta/episodes row: which it is, its task, its data
    file and its frames [from_index, from_index + length) in the dataset."""
    c, f = chunk_file(index)
    return {
        "episode_index": index,
        "tasks": [task],
        "length": length,
        "data/chunk_index": c,
        "data/file_index": f,
        "dataset_from_index": from_index,
        "dataset_to_index": from_index + length,
    }


def stats_columns(episode_stats: dict[str, dict[str, Any]]) -> dict[str, list[Any]]:
    """An episode's per-feature statistics as its meta/episodes row stores them."""
    return {
        f"stats/{key}/{name}": np.asarray(value).tolist()
        for key, stats in episode_stats.items()
        for name, value in stats.items()
    }


def data_path(root: Path, episode_index: int) -> Path:
    c, f = chunk_file(episode_index)
    return root / DATA_PATH.format(chunk_index=c, file_index=f)


def video_path(root: Path, video_key: str, episode_index: int) -> Path:
    c, f = chunk_file(episode_index)
    return root / VIDEO_PATH.format(video_key=video_key, chunk_index=c, file_index=f)


def staging_dir(root: Path, episode_index: int) -> Path:
    return root / STAGING_DIR / f"episode-{episode_index:06d}"


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def move_into_place(src: Path, dst: Path) -> None:
    """Durably rename a finished file to its final name (same filesystem: atomic)."""
    fsync_file(src)
    dst.parent.mkdir(parents=True, exist_ok=True)
    os.replace(src, dst)
    fsync_dir(dst.parent)


def tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def write_json_atomic(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    move_into_place(tmp, path)
