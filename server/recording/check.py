"""`xrteach episodes list|check DIR`: read a dataset back and check it without lerobot.

The check follows what LeRobot's loader relies on: info.json v3.0, tasks indexed by task string,
contiguous episode and frame indices, `timestamp = frame_index / fps`, and every video holding
exactly `length` frames with pts on the 1/fps grid (LeRobot's tolerance: 1e-4 s).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from server.recording.features import (
    ENVIRONMENT_KEY,
    POSE_NAMES,
    arrow_schema,
    data_keys,
    environment_names,
    video_keys,
)
from server.recording.files import (
    DatasetError,
    read_episode_rows,
    read_info,
    read_json,
    read_tasks,
    regular_file,
    template_path,
)
from server.recording.layout import INFO_PATH, ORPHANS_DIR, STAGING_DIR, STATS_PATH
from server.recording.video import frame_times

PTS_TOLERANCE_S = 1e-4


class Progress:
    """A one-line progress bar on stderr (only drawn on a terminal)."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total = max(1, total)
        self.label = label
        self.stream = stream or sys.stderr
        self.done = 0
        self.enabled = self.stream.isatty()

    def step(self, n: int = 1) -> None:
        self.done += n
        if self.enabled:
            filled = int(30 * self.done / self.total)
            self.stream.write(
                f"\r{self.label} [{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total}"
            )
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()

    def __iter__(self) -> Iterator[int]:
        for i in range(self.total):
            yield i
            self.step()
        self.close()


def load_info(root: Path) -> dict[str, Any]:
    """meta/info.json, checked (files.read_info); raises DatasetError."""
    return read_info(root)


def load_episodes(
    root: Path, info: dict[str, Any] | None = None, *, check_ranges: bool = True
) -> list[dict[str, Any]]:
    info = info if info is not None else load_info(root)
    return read_episode_rows(root, video_keys(info["features"]), check_ranges=check_ranges)


def data_file(root: Path, info: dict[str, Any], row: dict[str, Any]) -> Path:
    return template_path(
        root,
        info["data_path"],
        f"{root / INFO_PATH}: data_path",
        chunk_index=row["data/chunk_index"],
        file_index=row["data/file_index"],
    )


def video_file(root: Path, info: dict[str, Any], row: dict[str, Any], key: str) -> Path:
    if info.get("video_path") is None:
        raise DatasetError(f"{root / INFO_PATH}: video_path is missing but {key} is a video")
    return template_path(
        root,
        info["video_path"],
        f"{root / INFO_PATH}: video_path",
        video_key=key,
        chunk_index=row[f"videos/{key}/chunk_index"],
        file_index=row[f"videos/{key}/file_index"],
    )


def list_episodes(root: Path) -> list[dict[str, Any]]:
    """One dict per episode; raises DatasetError (one line: the file and the fix)."""
    info = load_info(root)
    fps = int(info["fps"])
    cams = [  # videos, or images in the data parquet (HuggingFaceVLA/libero's layout)
        k.removeprefix("observation.images.")
        for k, f in info["features"].items()
        if f["dtype"] in ("video", "image")
    ]
    return [
        {
            "index": int(r["episode_index"]),
            "task": r["tasks"][0] if r["tasks"] else "",
            "length": int(r["length"]),
            "duration_s": round(int(r["length"]) / fps, 3),
            "cameras": cams,
            "success": None if r.get("success") is None else bool(r["success"]),
            "seed": _seed(r.get("seed")),
        }
        for r in load_episodes(root, info)
    ]


def check_dataset(root: Path, *, progress: bool = False) -> list[str]:
    """Every problem found (empty list: the dataset is sound); never raises on bad files."""
    if not (root / INFO_PATH).exists() and not (root / INFO_PATH).is_symlink():
        return [f"{root / INFO_PATH} is missing: not a LeRobot v3 dataset (or nothing recorded)"]
    try:
        return _check_dataset(root, progress=progress)
    except DatasetError as exc:
        return [str(exc)]


def _check_dataset(root: Path, *, progress: bool) -> list[str]:
    problems: list[str] = []
    info = load_info(root)
    if info.get("codebase_version") != "v3.0":
        problems.append(f"codebase_version is {info.get('codebase_version')!r}, expected 'v3.0'")
    fps = info.get("fps")
    if not isinstance(fps, int) or fps <= 0:
        return problems + [f"fps must be a positive integer, is {fps!r}"]
    features: dict[str, dict[str, Any]] = info.get("features", {})
    for name in features:
        if "/" in name:
            problems.append(f"feature name {name!r} contains '/'")
    for required in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        if required not in features:
            problems.append(f"feature {required!r} is missing")
    if ENVIRONMENT_KEY in features:
        problems += _check_environment_feature(features[ENVIRONMENT_KEY])
    if problems:
        return problems

    try:
        tasks = {i: t for t, i in read_tasks(root).items()}
    except DatasetError as exc:
        problems.append(str(exc))
        tasks = {}
    if info.get("total_tasks") != len(tasks):
        problems.append(f"info.total_tasks={info.get('total_tasks')} but {len(tasks)} tasks")

    episodes = load_episodes(root, info, check_ranges=False)
    if info.get("total_episodes") != len(episodes):
        problems.append(f"info.total_episodes={info.get('total_episodes')}, {len(episodes)} rows")
    expected_from = 0
    for pos, row in enumerate(episodes):
        if row["episode_index"] != pos:
            problems.append(f"episode row {pos} has episode_index {row['episode_index']}")
        if row["dataset_from_index"] != expected_from:
            problems.append(
                f"episode {pos} starts at index {row['dataset_from_index']}, "
                f"expected {expected_from}"
            )
        if row["dataset_to_index"] - row["dataset_from_index"] != row["length"]:
            problems.append(f"episode {pos}: index range does not match length {row['length']}")
        expected_from = row["dataset_to_index"]
    if info.get("total_frames") != expected_from:
        problems.append(
            f"info.total_frames={info.get('total_frames')}, episodes sum {expected_from}"
        )
    stats_path = root / STATS_PATH
    if episodes:
        if not stats_path.exists():
            problems.append("meta/stats.json is missing")
        else:
            stats = read_json(root, STATS_PATH)
            missing = [k for k in features if k not in stats]
            if missing:
                problems.append(f"stats.json lacks {', '.join(missing)}")

    schema = arrow_schema(features)
    vkeys = video_keys(features)
    bar = Progress(len(episodes), "checking") if progress else None
    for row in episodes:
        seed = row.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            problems.append(f"episode {row['episode_index']}: seed {seed!r} is not an integer")
        try:
            problems += _check_episode(root, info, row, schema, vkeys, tasks, fps)
        except DatasetError as exc:
            problems.append(f"episode {row['episode_index']}: {exc}")
        except Exception as exc:  # a damaged data or video file is a problem to report
            problems.append(
                f"episode {row['episode_index']}: cannot be read ({type(exc).__name__}: {exc})"
            )
        if bar:
            bar.step()
    if bar:
        bar.close()
    problems += _uncounted_files(root, info, episodes, vkeys)
    orphans = root / ORPHANS_DIR
    if orphans.is_dir() and not orphans.is_symlink():
        for entry in sorted(orphans.iterdir()):
            problems.append(
                f"{ORPHANS_DIR}/{entry.name}: an episode set aside when its commit failed "
                f"(why: {ORPHANS_DIR}/{entry.name}/error.txt); it is not part of the dataset: "
                "keep it elsewhere or delete it"
            )
    staging = root / STAGING_DIR
    if staging.is_symlink():
        problems.append(f"{STAGING_DIR} is a symlink (xrteach never makes one): remove it")
    elif staging.is_dir() and any(staging.iterdir()):
        problems.append(f"{STAGING_DIR}/ holds an episode being recorded or cut by a crash")
    return problems


def _uncounted_files(
    root: Path, info: dict[str, Any], episodes: list[dict[str, Any]], vkeys: list[str]
) -> list[str]:
    """Data and video files no episode of meta/episodes (nor info.json's count) refers to: what
    a commit that failed and was not undone left behind (a writer other than xrteach's, or an
    older xrteach). A reader skips them; the next episode of that index would overwrite them."""
    counted: set[Path] = set()
    for row in episodes:
        try:
            counted.add(data_file(root, info, row))
            counted.update(video_file(root, info, row, key) for key in vkeys)
        except (DatasetError, KeyError):
            continue  # reported with its episode
    found = sorted((root / "data").rglob("*.parquet")) if (root / "data").is_dir() else []
    if (root / "videos").is_dir():
        found += sorted((root / "videos").rglob("*.mp4"))
    problems = []
    for path in found:
        if path in counted:
            continue
        rel = path.relative_to(root)
        problems.append(
            f"{rel} is not counted by {INFO_PATH} ({len(episodes)} episodes): left by a commit "
            f"that failed; move it out of the dataset: "
            f"mkdir -p {root / ORPHANS_DIR} && "
            f"mv {path} {root / ORPHANS_DIR / rel.as_posix().replace('/', '_')}"
        )
    return problems


def _check_episode(
    root: Path,
    info: dict[str, Any],
    row: dict[str, Any],
    schema: Any,
    vkeys: list[str],
    tasks: dict[int, str],
    fps: int,
) -> list[str]:
    ep = int(row["episode_index"])
    n = int(row["length"])
    problems: list[str] = []
    path = data_file(root, info, row)
    if not path.exists():
        return [f"episode {ep}: {path.relative_to(root)} is missing"]
    table = pq.read_table(regular_file(root, path.relative_to(root), limit=1 << 40))
    for key in data_keys(info["features"]):
        if key not in table.column_names:
            problems.append(f"episode {ep}: column {key!r} missing from {path.name}")
        elif not _column_fits(table.column(key), schema.field(key).type):
            problems.append(
                f"episode {ep}: {key} is {table.schema.field(key).type}, "
                f"expected {schema.field(key).type}"
            )
    if problems:
        return problems
    ep_rows = table.filter(pc.equal(table["episode_index"], ep))
    if len(ep_rows) != n:
        problems.append(f"episode {ep}: {len(ep_rows)} data rows, length says {n}")
        return problems
    frame_index = ep_rows["frame_index"].to_numpy()
    index = ep_rows["index"].to_numpy()
    timestamp = ep_rows["timestamp"].to_numpy()
    if not np.array_equal(frame_index, np.arange(n)):
        problems.append(f"episode {ep}: frame_index is not 0..{n - 1}")
    if not np.array_equal(index, np.arange(row["dataset_from_index"], row["dataset_to_index"])):
        problems.append(f"episode {ep}: index is not contiguous over its range")
    if np.max(np.abs(timestamp - np.arange(n) / fps)) > 1e-5:
        problems.append(f"episode {ep}: timestamp is not frame_index / fps")
    if ENVIRONMENT_KEY in info["features"]:
        problems += _check_environment(ep, ep_rows)
    task_index = set(ep_rows["task_index"].to_numpy().tolist())
    task = row["tasks"][0] if row["tasks"] else None
    if len(task_index) != 1 or tasks.get(task_index.pop()) != task:
        problems.append(f"episode {ep}: task_index does not match its task {task!r}")
    for key in vkeys:
        vpath = video_file(root, info, row, key)
        if not vpath.exists():
            problems.append(f"episode {ep}: {vpath.relative_to(root)} is missing")
            continue
        times = np.asarray(frame_times(regular_file(root, vpath.relative_to(root), limit=1 << 40)))
        # xrteach writes one MP4 per episode; LeRobot's writer and its merge concatenate
        # episodes into one file: this episode's frames are those in [from, to) of its row.
        start = float(row[f"videos/{key}/from_timestamp"])
        end = float(row[f"videos/{key}/to_timestamp"])
        half = 0.5 / fps
        times = times[(times >= start - half) & (times < end - half)]
        if len(times) != n:
            problems.append(f"episode {ep}: {key} has {len(times)} frames, length is {n}")
            continue
        err = np.max(np.abs(times - (start + np.arange(n) / fps))) if n else 0.0
        if err > PTS_TOLERANCE_S:
            problems.append(f"episode {ep}: {key} pts off the 1/fps grid by {err:.2e} s")
    return problems


def _seed(value: object) -> int | None:
    return None if not isinstance(value, int) or isinstance(value, bool) or value < 0 else value


def _check_environment_feature(feature: dict[str, Any]) -> list[str]:
    """`observation.environment_state`: float32, per object its pose (px … qz), names to match."""
    objects = feature.get("info", {}).get("objects")
    if feature.get("dtype") != "float32":
        return [f"{ENVIRONMENT_KEY} is {feature.get('dtype')}, expected float32"]
    if not isinstance(objects, list) or not all(isinstance(o, str) for o in objects):
        return [f"{ENVIRONMENT_KEY}: info.objects must list the task's objects"]
    names = environment_names(tuple(objects))
    if feature.get("names") != names or feature.get("shape") != [len(names)]:
        return [
            f"{ENVIRONMENT_KEY}: names/shape must be {len(POSE_NAMES)} per object of "
            f"info.objects ({', '.join(objects)}): position then quaternion wxyz"
        ]
    return []


def _check_environment(ep: int, rows: pa.Table) -> list[str]:
    """Every frame holds finite poses with unit quaternions (an object is never left out)."""
    col = rows[ENVIRONMENT_KEY].combine_chunks()
    values = np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    k = len(POSE_NAMES)
    if len(rows) == 0:
        return []
    poses = values.reshape(len(rows), -1, k)
    if not np.isfinite(poses).all():
        return [f"episode {ep}: {ENVIRONMENT_KEY} holds non-finite values"]
    norms = np.linalg.norm(poses[:, :, 3:], axis=2)
    bad = np.argwhere(np.abs(norms - 1.0) > 1e-3)
    if len(bad):
        frame, obj = (int(v) for v in bad[0])
        return [
            f"episode {ep}: {ENVIRONMENT_KEY} frame {frame}, object {obj}: quaternion norm "
            f"{norms[frame, obj]:.4f} (a pose must be there on every frame)"
        ]
    return []


def _column_fits(column: Any, want: pa.DataType) -> bool:
    """The column has the feature's type: ours (fixed-size lists), or LeRobot's own writer's
    (lerobot 0.7's `datasets` writes variable `list<…>`) with every row of the feature's size."""
    have = column.type
    if have == want:
        return True
    if not pa.types.is_fixed_size_list(want):
        return False
    if not (pa.types.is_list(have) or pa.types.is_large_list(have)):
        return False
    col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if col.null_count:
        return False
    lengths = pc.list_value_length(col)
    if len(col) and pc.any(pc.not_equal(lengths, want.list_size)).as_py():
        return False
    return _column_fits(col.flatten(), want.value_type)
