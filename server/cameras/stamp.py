"""The capture time, drawn into the streamed copy of each frame (never into the recorded one).

A strip of `STAMP_BLOCKS` square blocks along the bottom-left edge: a white and a black marker
block, then the capture time in milliseconds of the server's monotonic clock, modulo 2^24, most
significant bit first (white = 1). Blocks are 8 px (less for frames under 208 px wide), big
enough to survive VP8/H.264 at low bitrates. The page reads them back with a 2D canvas and
turns them into capture→display latency (webxr_client/video_stamp.ts mirrors this file).

A stereo frame (left | right) carries the strip in each half, at the bottom-left of each eye's
image, sized by the eye's width: both halves read back the same time, so a reader can check that
the two eyes it shows come from one pair.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

STAMP_BITS = 24
STAMP_BLOCKS = 2 + STAMP_BITS
STAMP_MODULUS = 1 << STAMP_BITS


def block_size(width: int) -> int:
    return max(2, min(8, width // STAMP_BLOCKS))


def stamp_ms(t_ns: int) -> int:
    return (t_ns // 1_000_000) % STAMP_MODULUS


def stamped(rgb: npt.NDArray[np.uint8], t_ns: int, *, halves: int = 1) -> npt.NDArray[np.uint8]:
    """A copy of `rgb` with the capture time drawn in (in each half of a stereo frame)."""
    out = rgb.copy()
    h, w = out.shape[:2]
    part = w // halves
    b = block_size(part)
    value = stamp_ms(t_ns)
    bits = [1, 0] + [(value >> (STAMP_BITS - 1 - i)) & 1 for i in range(STAMP_BITS)]
    for k in range(halves):
        strip = out[h - b : h, k * part : k * part + b * STAMP_BLOCKS]
        for i, bit in enumerate(bits):
            strip[:, i * b : (i + 1) * b] = 255 if bit else 0
    return out


def read_stamp(rgb: npt.NDArray[np.uint8], *, half: int = 0, halves: int = 1) -> int | None:
    """The stamp of a decoded frame (milliseconds modulo 2^24), or None when there is none; of
    half `half` (0 = left) of a stereo frame when `halves` is 2."""
    h, w = rgb.shape[:2]
    part = w // halves
    b = block_size(part)
    y = h - b // 2 - 1 if b > 2 else h - 1
    xs = [half * part + i * b + b // 2 for i in range(STAMP_BLOCKS)]
    row = rgb[y, xs].astype(np.int32).mean(axis=1)
    bits = [int(v >= 128) for v in row]
    if bits[0] != 1 or bits[1] != 0:
        return None
    value = 0
    for bit in bits[2:]:
        value = (value << 1) | bit
    return value


def unwrap_ms(stamp: int, now_ms: int) -> int:
    """The full millisecond time of a stamp seen at `now_ms` (same clock; stamp is not later)."""
    return now_ms - ((now_ms - stamp) % STAMP_MODULUS)
