"""One episode being recorded: samples stream into a staging folder, flushed every second.

Staging folder (`<dataset>/.staging/episode-NNNNNN/`):
  episode.json      what this episode is (index, task, first global index, fps, cameras)
  data.arrows       Arrow IPC stream, one record batch per second, fsynced: readable after a crash
                    up to the last complete batch
  <camera>.mp4      fragmented MP4, about one fragment per second (see video.py)
  <camera>.hist.npy per-channel pixel histogram for the video stats, rewritten every second
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from server.recording.features import VideoOptions, arrow_schema, data_keys, video_keys
from server.recording.layout import write_json_atomic
from server.recording.stats import ChannelHistogram
from server.recording.video import StreamingEncoder

JOURNAL = "data.arrows"
MANIFEST = "episode.json"


def hist_path(folder: Path, camera_key: str) -> Path:
    return folder / f"{camera_key}.hist.npy"


def video_staging_path(folder: Path, camera_key: str) -> Path:
    return folder / f"{camera_key}.mp4"


class EpisodeWriter:
    """Owned by the recorder thread. `add` one sample per grid tick; `close` before commit."""

    def __init__(
        self,
        folder: Path,
        *,
        features: dict[str, dict[str, Any]],
        episode_index: int,
        task: str,
        task_index: int,
        from_index: int,
        fps: int,
        video: VideoOptions,
        seed: int | None = None,
    ) -> None:
        self.folder = folder
        self.features = features
        self.episode_index = episode_index
        self.task = task
        self.task_index = task_index
        self.from_index = from_index
        self.fps = fps
        self.frames = 0
        self.flushed_frames = 0
        folder.mkdir(parents=True, exist_ok=False)
        write_json_atomic(
            folder / MANIFEST,
            {
                "episode_index": episode_index,
                "task": task,
                "task_index": task_index,
                "from_index": from_index,
                "fps": fps,
                "seed": seed,  # the start the scene was reset to (None: unknown)
            },
        )
        self._schema = arrow_schema(features)
        self._keys = data_keys(features)
        self._shapes = {k: tuple(features[k]["shape"]) for k in self._keys}
        self._buffers = {
            k: np.zeros((fps, *self._shapes[k]), dtype=features[k]["dtype"]) for k in self._keys
        }
        self._buffered = 0
        self._file: BinaryIO = open(folder / JOURNAL, "wb")  # noqa: SIM115 - closed in close()
        self._journal = pa.ipc.new_stream(self._file, self._schema)
        self.video_keys = video_keys(features)
        self._encoders: dict[str, StreamingEncoder] = {}
        self._hists: dict[str, ChannelHistogram] = {}
        for key in self.video_keys:
            height, width, _ = features[key]["shape"]
            self._encoders[key] = StreamingEncoder(
                video_staging_path(folder, key), width=width, height=height, fps=fps, options=video
            )
            self._hists[key] = ChannelHistogram()
        self._closed = False

    def add(self, values: dict[str, Any], images: dict[str, npt.NDArray[np.uint8]]) -> None:
        """One sample on the grid; `values` holds every non-index, non-timestamp feature."""
        i = self._buffered
        k = self.frames
        for key, value in values.items():
            self._buffers[key][i] = value
        self._buffers["timestamp"][i] = k / self.fps
        self._buffers["frame_index"][i] = k
        self._buffers["episode_index"][i] = self.episode_index
        self._buffers["index"][i] = self.from_index + k
        self._buffers["task_index"][i] = self.task_index
        for key, encoder in self._encoders.items():
            rgb = images[key]
            encoder.add(rgb)
            if k % 3 == 0:  # every third frame is plenty for the colour statistics
                self._hists[key].add(rgb)
        self._buffered += 1
        self.frames += 1
        if self._buffered == self.fps:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples as one record batch and make it durable."""
        n = self._buffered
        if n:
            arrays = []
            for key in self._keys:
                field_type = self._schema.field(key).type
                arrays.append(_to_arrow(self._buffers[key][:n], field_type))
            self._journal.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self._schema))
            self._buffered = 0
        self._file.flush()
        os.fsync(self._file.fileno())
        for key, hist in self._hists.items():
            tmp = self.folder / f".{key}.hist.tmp.npy"
            np.save(tmp, np.append(hist.counts.ravel(), hist.frames))
            os.replace(tmp, hist_path(self.folder, key))
        self.flushed_frames = self.frames

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            self._journal.close()
        finally:
            self._file.close()
            for encoder in self._encoders.values():
                encoder.close()

    def discard(self) -> None:
        with contextlib.suppress(Exception):  # the folder goes anyway
            self.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _to_arrow(values: npt.NDArray[Any], field_type: pa.DataType) -> pa.Array:
    if not pa.types.is_fixed_size_list(field_type):
        return pa.array(values.reshape(-1), type=field_type)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1))
    sizes = []
    t = field_type
    while pa.types.is_fixed_size_list(t):
        sizes.append(t.list_size)
        t = t.value_type
    arr: pa.Array = flat
    for size in reversed(sizes):
        arr = pa.FixedSizeListArray.from_arrays(arr, size)
    return arr


def read_journal(folder: Path) -> pa.Table | None:
    """Every complete record batch of a staging journal (a crash may cut the last one)."""
    path = folder / JOURNAL
    if not path.exists():
        return None
    batches = []
    schema = None
    try:
        with pa.OSFile(str(path), "rb") as f:
            reader = pa.ipc.open_stream(f)
            schema = reader.schema
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
                except (pa.ArrowInvalid, OSError):
                    break  # a torn last batch
    except (pa.ArrowInvalid, OSError):
        return None
    if schema is None:
        return None
    return pa.Table.from_batches(batches, schema=schema)


def read_manifest(folder: Path) -> dict[str, Any] | None:
    try:
        manifest: dict[str, Any] = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return manifest


def read_histogram(folder: Path, camera_key: str) -> ChannelHistogram:
    hist = ChannelHistogram()
    try:
        raw = np.load(hist_path(folder, camera_key))
        hist.counts = raw[:-1].reshape(3, 256).astype(np.int64)
        hist.frames = int(raw[-1])
    except (OSError, ValueError):
        pass
    return hist
