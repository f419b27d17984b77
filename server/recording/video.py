"""Camera streams to MP4 with PyAV: a crash-tolerant staging file, then the final file.

While recording, frames go into a *fragmented* MP4 (a new fragment about every second, each
written through to the OS), so a crash leaves a file readable up to its last fragment. Commit
copies the packets (no re-encode) into a regular MP4 with pts exactly k / fps.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import numpy.typing as npt

from server.recording.features import VideoOptions

FRAGMENT_US = 1_000_000


class StreamingEncoder:
    """Encodes RGB frames one by one into a fragmented MP4; frame k gets pts k (time base 1/fps)."""

    def __init__(
        self, path: Path, *, width: int, height: int, fps: int, options: VideoOptions
    ) -> None:
        self.path = path
        self.fps = fps
        self.frames = 0
        self._time_base = Fraction(1, fps)
        self._container = av.open(
            str(path),
            "w",
            format="mp4",
            options={
                "movflags": "frag_keyframe+empty_moov+default_base_moof",
                "min_frag_duration": str(FRAGMENT_US),
                "flush_packets": "1",
            },
        )
        stream: av.VideoStream = self._container.add_stream(  # type: ignore[assignment]
            options.encoder, rate=fps, options=options.encoder_options()
        )
        stream.width = width
        stream.height = height
        stream.pix_fmt = "yuv420p"
        stream.time_base = self._time_base
        self._stream = stream

    def add(self, rgb: npt.NDArray[np.uint8]) -> None:
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames
        frame.time_base = self._time_base
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()


def count_decodable_frames(path: Path) -> int:
    """Packets with data in a (possibly truncated) staging file; 0 when it cannot be opened."""
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            return sum(1 for p in container.demux(stream) if p.size > 0)
    except (av.FFmpegError, OSError, IndexError):
        return 0


def copy_first_frames(src: Path, dst: Path, n_frames: int) -> int:
    """Copy the first `n_frames` packets of `src` into a regular MP4 at `dst`; returns the count.

    Valid without re-encoding because the encoder emits no B-frames: every packet prefix
    starts with a keyframe and decodes on its own.
    """
    copied = 0
    with av.open(str(src)) as inp:
        in_stream = inp.streams.video[0]
        with av.open(str(dst), "w", format="mp4") as out:
            out_stream = out.add_stream_from_template(in_stream)
            for packet in inp.demux(in_stream):
                if packet.size == 0 or packet.dts is None:
                    continue
                if copied >= n_frames:
                    break
                packet.stream = out_stream
                out.mux(packet)
                copied += 1
    return copied


def frame_times(path: Path) -> list[float]:
    """Presentation times [s] of every decoded frame."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        tb = stream.time_base
        assert tb is not None
        return [float((f.pts or 0) * tb) for f in container.decode(stream)]
