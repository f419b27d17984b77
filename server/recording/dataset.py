"""A LeRobot v3 dataset folder: open or create it, commit episodes, recover after a crash.

Commit order (each step atomic; a crash at any point leaves earlier episodes intact and the
staging folder behind, so the next open finishes or redoes the commit):
  1. data parquet and one MP4 per camera renamed into place,
  2. meta/tasks.parquet (when the task is new), meta/episodes parquet (the source of truth),
  3. meta/stats.json, then meta/info.json last,
  4. the staging folder removed.
A commit that fails (a full disk, an unwritable file) is undone: the files it moved are moved
back, a task it added and a row it wrote are taken back, and the recorder sets the staged episode
aside in `.orphans/` (`set_aside`), reported in its error and by `xrteach episodes check`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from server.recording import stats as st
from server.recording.episode import (
    EpisodeWriter,
    read_histogram,
    read_journal,
    read_manifest,
    video_staging_path,
)
from server.recording.features import VideoOptions, describe_mismatch, video_keys
from server.recording.files import (
    DatasetError,
    inside,
    read_episode_rows,
    read_info,
    read_tasks,
)
from server.recording.layout import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    INFO_PATH,
    ORPHANS_DIR,
    STAGING_DIR,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
    chunk_file,
    data_path,
    episode_row,
    move_into_place,
    staging_dir,
    stats_columns,
    tmp_name,
    video_path,
    write_json_atomic,
)
from server.recording.video import copy_first_frames, count_decodable_frames

log = logging.getLogger(__name__)


# Per frame: the task's success check passed (LeRobot's name); per episode: `success` in
# meta/episodes, true when it passed during the episode.
SUCCESS_KEY = "next.success"
# meta/episodes `seed` of an episode whose start is unknown (recorded before seeds existed).
NO_SEED = -1


class DatasetMismatch(ValueError):
    """The folder holds a dataset of another setup, fps or camera set."""


@dataclass(frozen=True)
class CommittedEpisode:
    index: int
    task: str
    length: int
    fps: int
    cameras: list[str]
    # The task's success check passed during the episode (setups with a task, else None).
    success: bool | None = None
    # The seed of the start it was recorded from (setups with a task; None when unknown).
    seed: int | None = None

    @property
    def duration_s(self) -> float:
        return self.length / self.fps

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "task": self.task,
            "length": self.length,
            "duration_s": round(self.duration_s, 4),
            "cameras": self.cameras,
            "success": self.success,
            "seed": self.seed,
        }


def column_numpy(table: pa.Table, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """A (possibly nested fixed-size list) column as an (n, *shape) array."""
    col = table.column(key).combine_chunks()
    while pa.types.is_fixed_size_list(col.type):
        col = col.flatten()
    arr = col.to_numpy(zero_copy_only=False)
    if list(shape) == [1]:
        return arr
    return arr.reshape(len(table), *shape)


class Dataset:
    """Thread-safe; one episode at a time is recorded through `begin`."""

    def __init__(
        self,
        root: Path,
        *,
        features: dict[str, dict[str, Any]],
        fps: int,
        robot_type: str,
        video: VideoOptions | None = None,
    ) -> None:
        self.root = root
        self.features = features
        self.fps = fps
        self.robot_type = robot_type
        self.video = video or VideoOptions()
        self._lock = threading.Lock()
        self._episodes: list[dict[str, Any]] = []  # rows of the episodes parquet
        self._tasks: dict[str, int] = {}
        self.mismatch: str | None = None

    # -- open ---------------------------------------------------------------------------------------
    def open(self) -> list[str]:
        """Load what is on disk and recover staged episodes; returns one log line per recovery.

        A folder that cannot be used (bad JSON, wrong types, wrong schema, symlinks out) leaves
        `mismatch` set to one line naming the file and the fix; recording then refuses with it.
        """
        try:
            return self._open()
        except DatasetError as exc:
            self._episodes, self._tasks = [], {}
            self.mismatch = f"dataset {self.root} cannot be used: {exc}"
            return []

    def _open(self) -> list[str]:
        info_file = inside(self.root, INFO_PATH)
        if info_file.exists() or info_file.is_symlink():
            info = read_info(self.root)
            problems = []
            if info["codebase_version"].split(".")[0] != "v3":
                problems.append(f"codebase_version {info['codebase_version']!r} is not v3")
            if info["robot_type"] != self.robot_type:
                problems.append(
                    f"it was recorded with robot {info['robot_type']!r}, "
                    f"the server runs {self.robot_type!r}"
                )
            if info["fps"] != self.fps:
                problems.append(f"its fps is {info['fps']}, the server records at {self.fps}")
            diff = describe_mismatch(info["features"], self.features)
            if diff:
                problems.append(diff)
            if problems:
                self.mismatch = (
                    f"dataset {self.root} does not match the running setup: "
                    + "; ".join(problems)
                    + ". Record into another folder (--dataset DIR) or run the matching setup."
                )
                return []
        self._episodes = read_episode_rows(self.root, video_keys(self.features))
        self._tasks = read_tasks(self.root)
        for pos, row in enumerate(self._episodes):
            if row["tasks"][0] not in self._tasks:
                raise DatasetError(
                    f"{self.root / EPISODES_PATH}: episode {pos}'s task is not in "
                    f"{TASKS_PATH}: `xrteach episodes check {self.root}` lists the problems"
                )
        lines = self._recover()
        if self._episodes and (lines or not info_file.exists()):
            self._write_summary()
        return lines

    # -- reading ------------------------------------------------------------------------------------
    @property
    def total_episodes(self) -> int:
        return len(self._episodes)

    @property
    def total_frames(self) -> int:
        return int(self._episodes[-1]["dataset_to_index"]) if self._episodes else 0

    def episodes(self) -> list[CommittedEpisode]:
        with self._lock:
            rows = list(self._episodes)
        cams = [k.removeprefix("observation.images.") for k in video_keys(self.features)]
        return [
            CommittedEpisode(
                index=int(r["episode_index"]),
                task=str(r["tasks"][0]),
                length=int(r["length"]),
                fps=self.fps,
                cameras=cams,
                success=None if r.get("success") is None else bool(r["success"]),
                seed=_seed(r.get("seed")),
            )
            for r in rows
        ]

    def episode_row(self, index: int) -> dict[str, Any] | None:
        with self._lock:
            if 0 <= index < len(self._episodes):
                return dict(self._episodes[index])
        return None

    # -- recording ----------------------------------------------------------------------------------
    def begin(self, task: str, *, seed: int | None = None) -> EpisodeWriter:
        if self.mismatch:
            raise DatasetMismatch(self.mismatch)
        with self._lock:
            index = len(self._episodes)
            task_index = self._tasks.get(task, len(self._tasks))
            folder = staging_dir(self.root, index)
            if folder.exists():  # left by a failed commit in this process: start clean
                shutil.rmtree(folder)
            return EpisodeWriter(
                folder,
                features=self.features,
                episode_index=index,
                task=task,
                task_index=task_index,
                from_index=self.total_frames,
                fps=self.fps,
                video=self.video,
                seed=seed,
            )

    def commit(self, writer: EpisodeWriter) -> CommittedEpisode | None:
        """Close the writer and add its episode; None when it holds no frame (then discarded)."""
        writer.close()
        return self._commit_staged(writer.folder, limit=None)

    # -- internals ----------------------------------------------------------------------------------
    def _commit_staged(self, folder: Path, *, limit: int | None) -> CommittedEpisode | None:
        manifest = read_manifest(folder)
        table = read_journal(folder)
        if manifest is None or table is None:
            shutil.rmtree(folder, ignore_errors=True)
            return None
        n = len(table) if limit is None else min(limit, len(table))
        if n == 0:
            shutil.rmtree(folder, ignore_errors=True)
            return None
        index = int(manifest["episode_index"])
        task = str(manifest["task"])
        table = table.slice(0, n)
        with self._lock:
            if index != len(self._episodes):
                raise RuntimeError(
                    f"staged episode {index} does not follow the {len(self._episodes)} committed"
                )
            task_index = int(manifest["task_index"])
            if task in self._tasks:
                task_index = self._tasks[task]
            from_index = self.total_frames
        placed: list[tuple[Path, Path]] = []  # (staged, final): moved back if the commit fails
        try:
            return self._place(
                folder,
                table,
                index,
                task,
                task_index,
                from_index,
                placed,
                _seed(manifest.get("seed")),
            )
        except BaseException:
            self._undo(placed)
            raise

    def _place(
        self,
        folder: Path,
        table: pa.Table,
        index: int,
        task: str,
        task_index: int,
        from_index: int,
        placed: list[tuple[Path, Path]],
        start_seed: int | None,
    ) -> CommittedEpisode:
        n = len(table)
        vkeys = video_keys(self.features)
        # 1. data and videos
        staged_data = folder / "data.parquet"
        pq.write_table(table, staged_data, row_group_size=max(n, 1))
        for key in vkeys:
            out = folder / f"{key}.final.mp4"
            copied = copy_first_frames(video_staging_path(folder, key), out, n)
            if copied != n:
                raise RuntimeError(f"{key}: staged video has {copied} frames, data has {n}")
        moves = [(staged_data, data_path(self.root, index))] + [
            (folder / f"{key}.final.mp4", video_path(self.root, key, index)) for key in vkeys
        ]
        for staged, final in moves:
            move_into_place(staged, final)
            placed.append((staged, final))
        # 2. metadata
        ep_stats = self._episode_stats(table, folder, n)
        c, f = chunk_file(index)
        row = episode_row(index, task, n, from_index)
        success: bool | None = None
        seed: int | None = None
        if SUCCESS_KEY in self.features:  # the episode's success and seed, stored with it
            success = bool(column_numpy(table, SUCCESS_KEY, (1,)).any())
            row["success"] = success
            seed = start_seed
            row["seed"] = NO_SEED if seed is None else seed
        for key in vkeys:
            row[f"videos/{key}/chunk_index"] = c
            row[f"videos/{key}/file_index"] = f
            row[f"videos/{key}/from_timestamp"] = 0.0
            row[f"videos/{key}/to_timestamp"] = n / self.fps
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        row.update(stats_columns(ep_stats))
        with self._lock:
            new_task = task not in self._tasks
            try:
                if new_task:
                    self._tasks[task] = task_index
                    self._write_tasks()
                self._episodes.append(row)
                self._write_episodes()
                self._write_summary()
            except BaseException:  # the tables and files as they were before this episode
                if self._episodes and self._episodes[-1] is row:
                    self._episodes.pop()
                if new_task:
                    self._tasks.pop(task, None)
                self._rewrite_tables(new_task)
                raise
        shutil.rmtree(folder, ignore_errors=True)
        with contextlib.suppress(OSError):
            folder.parent.rmdir()  # .staging, when empty
        return CommittedEpisode(
            index=index,
            task=task,
            length=n,
            fps=self.fps,
            cameras=[k.removeprefix("observation.images.") for k in vkeys],
            success=success,
            seed=seed,
        )

    def _undo(self, placed: list[tuple[Path, Path]]) -> None:
        """Move what a failed commit put into data/ and videos/ back to its staging folder."""
        for staged, final in reversed(placed):
            try:
                os.replace(final, staged)
            except OSError as exc:
                log.error("could not move %s back: %s", final, exc.strerror or exc)

    def _rewrite_tables(self, tasks_too: bool) -> None:
        """After a failed commit: the episodes (and tasks) tables and info.json as the committed
        episodes have them (best effort: what cannot be written is logged; the check finds it)."""
        writes = [self._write_episodes, self._write_summary] if self._episodes else []
        if tasks_too and self._tasks:
            writes.insert(0, self._write_tasks)
        elif tasks_too:
            writes.insert(0, lambda: (self.root / TASKS_PATH).unlink(missing_ok=True))
        if not self._episodes:
            writes.append(lambda: (self.root / EPISODES_PATH).unlink(missing_ok=True))
        for write in writes:
            try:
                write()
            except Exception as exc:
                log.error("undoing a failed commit in %s: %s", self.root, exc)

    def set_aside(self, folder: Path, why: str) -> Path:
        """Move a staged episode whose commit failed to `.orphans/` with `error.txt`: kept, out of
        the dataset, never committed or removed by a later start (docs/recording.md)."""
        orphans = self.root / ORPHANS_DIR
        orphans.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        target = orphans / f"{folder.name}-{stamp}"
        os.replace(folder, target)
        (target / "error.txt").write_text(why + "\n")
        with contextlib.suppress(OSError):
            folder.parent.rmdir()  # .staging, when empty
        return target

    def _episode_stats(self, table: pa.Table, folder: Path, n: int) -> dict[str, st.Stats]:
        out: dict[str, st.Stats] = {}
        for key, feat in self.features.items():
            if feat["dtype"] == "video":
                s = read_histogram(folder, key).stats()
                s["count"] = np.array([float(n)])
                out[key] = s
            else:
                out[key] = st.array_stats(column_numpy(table, key, tuple(feat["shape"])))
        return out

    def _write_tasks(self) -> None:
        df = pd.DataFrame(
            {"task_index": list(self._tasks.values())},
            index=pd.Index(list(self._tasks), name="task"),
        )
        path = self.root / TASKS_PATH
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = tmp_name(path)
        df.to_parquet(tmp)
        move_into_place(tmp, path)

    def _write_episodes(self) -> None:
        path = self.root / EPISODES_PATH
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = tmp_name(path)
        pq.write_table(pa.Table.from_pylist(self._episodes), tmp)
        move_into_place(tmp, path)

    def _write_summary(self) -> None:
        """stats.json then info.json (last: a reader sees a complete dataset or the old one)."""
        per_feature: dict[str, list[st.Stats]] = {k: [] for k in self.features}
        for row in self._episodes:
            for key in self.features:
                s = {
                    name: np.asarray(row[f"stats/{key}/{name}"], dtype=np.float64)
                    for name in st.STAT_NAMES
                    if f"stats/{key}/{name}" in row
                }
                if len(s) == len(st.STAT_NAMES):
                    per_feature[key].append(s)
        dataset_stats = {k: st.aggregate(v) for k, v in per_feature.items() if v}
        write_json_atomic(self.root / STATS_PATH, st.to_json(dataset_stats))
        n_eps = len(self._episodes)
        has_video = bool(video_keys(self.features))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": n_eps,
            "total_frames": self.total_frames,
            "total_tasks": len(self._tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.fps,
            "splits": {"train": f"0:{n_eps}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if has_video else None,
            "features": self.features,
        }
        write_json_atomic(self.root / INFO_PATH, info)

    def _remove(self, folder: Path) -> bool:
        """Delete a staging folder xrteach made: inside the real .staging, never via a symlink."""
        staging = self.root.resolve() / STAGING_DIR
        if folder.is_symlink() or folder.parent.resolve() != staging:
            log.error("not removing %s: not a staging folder of this dataset", folder)
            return False
        try:
            shutil.rmtree(folder)  # refuses a symlink; does not follow links inside
        except OSError as exc:
            log.error("could not remove %s: %s", folder, exc.strerror or exc)
            return False
        return True

    def _removed(self, folder: Path, what: str) -> str:
        return f"{what}: removed" if self._remove(folder) else f"{what}: NOT removed (see above)"

    def _recover(self) -> list[str]:
        """Finish or redo commits cut by a crash; recover partial episodes or remove them.

        Only folders named like xrteach's own (`episode-NNNNNN`, real directories inside the real
        `.staging` of this dataset) are touched; a `.staging` that is a symlink makes the dataset
        unusable until it is removed (nothing is deleted through it).
        """
        staging = self.root / STAGING_DIR
        if staging.is_symlink():  # recording through it would write (and clean up) elsewhere
            raise DatasetError(
                f"{staging} is a symlink (xrteach never makes one): remove it (nothing was deleted)"
            )
        if not staging.is_dir():
            return []
        lines = []
        for folder in sorted(staging.iterdir()):
            if folder.is_symlink() or not folder.is_dir() or not _STAGED.match(folder.name):
                lines.append(f"{folder.name} in {STAGING_DIR} is not xrteach's: left alone")
                continue
            manifest = read_manifest(folder)
            index = _manifest_index(manifest)
            if manifest is None or index is None or index > len(self._episodes):
                lines.append(self._removed(folder, f"unusable staging folder {folder.name}"))
                continue
            if index < len(self._episodes):  # the crash came after the episodes table was written
                self._remove(folder)
                lines.append(f"episode {index}: finished an interrupted commit")
                continue
            table = read_journal(folder)
            n = len(table) if table is not None else 0
            for key in video_keys(self.features):
                n = min(n, count_decodable_frames(video_staging_path(folder, key)))
            if n < self.fps:
                lines.append(
                    self._removed(
                        folder,
                        f"episode {index} was cut by a crash with {n / self.fps:.2f} s flushed "
                        "(less than 1 s)",
                    )
                )
                continue
            try:
                committed = self._commit_staged(folder, limit=n)
            except Exception as exc:  # never let one damaged episode stop the server
                log.exception("recovering episode %d failed", index)
                why = f"episode {index} was cut by a crash and could not be recovered ({exc})"
                try:
                    aside = self.set_aside(folder, why)
                except OSError:
                    lines.append(self._removed(folder, why))
                    continue
                lines.append(f"{why}: set aside in {aside.relative_to(self.root)}")
                continue
            assert committed is not None
            lines.append(
                f"episode {index} was cut by a crash: recovered {committed.length} frames "
                f"({committed.duration_s:.2f} s, up to its last flushed second)"
            )
        with contextlib.suppress(OSError):
            staging.rmdir()
        return lines


_STAGED = re.compile(r"^episode-\d{6}$")


def _seed(value: object) -> int | None:
    """An episode's seed as stored (an int ≥ 0; NO_SEED, None or anything else: unknown)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        return None
    return int(value)


def _manifest_index(manifest: dict[str, Any] | None) -> int | None:
    """The staged episode's index when the manifest has every field a commit reads."""
    if manifest is None:
        return None
    index = manifest.get("episode_index")
    task_index = manifest.get("task_index")
    task = manifest.get("task")
    if (
        not isinstance(index, int)
        or isinstance(index, bool)
        or index < 0
        or not isinstance(task_index, int)
        or isinstance(task_index, bool)
        or not isinstance(task, str)
        or not task
    ):
        return None
    return index
