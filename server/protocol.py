"""Wire protocol v1: the binary hand frame (client → server) and its validation.

One table of offsets (`LAYOUT`) defines the frame; the decoder, the encoder used by tests and
benchmarks, and the TypeScript encoder (tested against `tests/data/hand_frames.json`) all follow it.
Quaternions arrive xyzw (WebXR) and leave this module wxyz (MuJoCo, mink): the one place we convert.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

PROTOCOL_VERSION = 1
MAGIC = b"XRH1"
FRAME_BYTES = 1572
NUM_HAND_JOINTS = 25
POSE_FLOATS = 7
CONTROLLER_FLOATS = 15
MAX_POSITION_M = 10.0
QUAT_NORM_TOLERANCE = 1e-2

FLAG_LEFT_HAND = 1 << 0
FLAG_RIGHT_HAND = 1 << 1
FLAG_HEAD = 1 << 2
FLAG_LEFT_CONTROLLER = 1 << 3
FLAG_RIGHT_CONTROLLER = 1 << 4
KNOWN_FLAGS = 0b11111

# name -> (byte offset, number of float32 values); header fields are listed separately.
HEADER = struct.Struct("<4sIdII")  # magic, seq, t_ms, flags, reserved
LAYOUT: dict[str, tuple[int, int]] = {
    "head": (24, POSE_FLOATS),
    "left_hand": (52, NUM_HAND_JOINTS * POSE_FLOATS),
    "right_hand": (752, NUM_HAND_JOINTS * POSE_FLOATS),
    "left_controller": (1452, CONTROLLER_FLOATS),
    "right_controller": (1512, CONTROLLER_FLOATS),
}
_FLOATS_OFFSET = HEADER.size
_NUM_FLOATS = (FRAME_BYTES - _FLOATS_OFFSET) // 4
assert _FLOATS_OFFSET == 24 and _FLOATS_OFFSET + 4 * _NUM_FLOATS == FRAME_BYTES

# Column order that turns a wire pose (px py pz qx qy qz qw) into ours (px py pz qw qx qy qz).
_XYZW_TO_WXYZ = [0, 1, 2, 6, 3, 4, 5]
_WXYZ_TO_XYZW = [0, 1, 2, 4, 5, 6, 3]

Array = npt.NDArray[np.float64]


class FrameError(ValueError):
    """A frame the server must not act on; `code` is the machine-readable reason."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


REJECTION_CODES = (
    "bad_size",
    "bad_magic",
    "bad_flags",
    "non_finite",
    "out_of_range",
    "bad_quaternion",
    "stale_seq",
)


@dataclass(frozen=True, slots=True)
class HandFrame:
    """One validated frame, poses as rows of `px py pz qw qx qy qz` in WebXR local-floor."""

    seq: int
    t_ms: float
    flags: int
    head: Array  # (7,)
    left_hand: Array  # (25, 7)
    right_hand: Array  # (25, 7)
    left_controller: Array  # (15,): grip pose wxyz (7), then the 8 button/axis values
    right_controller: Array  # (15,)

    @property
    def left_valid(self) -> bool:
        return bool(self.flags & FLAG_LEFT_HAND)

    @property
    def right_valid(self) -> bool:
        return bool(self.flags & FLAG_RIGHT_HAND)

    @property
    def head_valid(self) -> bool:
        return bool(self.flags & FLAG_HEAD)

    def controller(self, side: str) -> Array | None:
        """The controller section of one side (15 values, pose wxyz first), or None untracked."""
        if side == "left":
            return self.left_controller if self.flags & FLAG_LEFT_CONTROLLER else None
        return self.right_controller if self.flags & FLAG_RIGHT_CONTROLLER else None

    def hand(self, side: str) -> Array | None:
        """Joint poses of one hand (`"left"`/`"right"`), or None when it is not tracked."""
        if side == "left":
            return self.left_hand if self.left_valid else None
        return self.right_hand if self.right_valid else None


@dataclass(frozen=True)
class ReceivedFrame:
    """A validated frame with the server's monotonic timestamps [ns] (docs/architecture.md).

    `t_recv_ns` is the socket read that brought it (the earliest the server knew of it: the
    watchdog's and the pipeline's start); then the event loop handed it to the socket's handler
    (`t_woke_ns`), it was decoded and validated (`t_decoded_ns`) and handed to the core
    (`t_posted_ns`); 0 means "same as the stage before". `sender_gap_ns`: the longest gap
    between the operator's own frame timestamps since the frame handed over before this one.
    """

    frame: HandFrame
    t_recv_ns: int
    t_decoded_ns: int
    t_woke_ns: int = 0
    t_posted_ns: int = 0
    sender_gap_ns: int = 0


def seq_is_older(seq: int, newest: int) -> bool:
    """True when `seq` comes before `newest` in serial-number order (u32, wraps at 2^32)."""
    diff = (newest - seq) & 0xFFFFFFFF
    return 0 < diff < 0x80000000


def _check_poses(name: str, poses: npt.NDArray[np.float32]) -> None:
    """Validate rows of wire poses (px py pz qx qy qz qw); raises FrameError."""
    if not np.isfinite(poses).all():
        raise FrameError("non_finite", f"{name}: a value is NaN or infinite")
    pos = poses[:, :3].astype(np.float64)
    if (np.einsum("ij,ij->i", pos, pos) > MAX_POSITION_M**2).any():
        raise FrameError("out_of_range", f"{name}: a position is more than {MAX_POSITION_M} m away")
    quat = poses[:, 3:7].astype(np.float64)
    norms = np.sqrt(np.einsum("ij,ij->i", quat, quat))
    if (np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE).any():
        raise FrameError(
            "bad_quaternion",
            f"{name}: a quaternion is not unit (norm off by > {QUAT_NORM_TOLERANCE})",
        )


# Controller values after the grip pose: name, lowest, highest (xr-standard gamepad ranges).
CONTROLLER_VALUES: tuple[tuple[str, float, float], ...] = (
    ("trigger", 0.0, 1.0),
    ("squeeze", 0.0, 1.0),
    ("thumbstick x", -1.0, 1.0),
    ("thumbstick y", -1.0, 1.0),
    ("A/X", 0.0, 1.0),
    ("B/Y", 0.0, 1.0),
    ("thumbstick press", 0.0, 1.0),
)
_VALUE_LO = np.array([lo for _, lo, _ in CONTROLLER_VALUES], dtype=np.float32)
_VALUE_HI = np.array([hi for _, _, hi in CONTROLLER_VALUES], dtype=np.float32)


def _check_controller_values(name: str, values: npt.NDArray[np.float32]) -> None:
    """Buttons and axes within their xr-standard ranges (finiteness is checked before)."""
    v = values[: len(CONTROLLER_VALUES)]
    bad = np.flatnonzero((v < _VALUE_LO) | (v > _VALUE_HI))
    if bad.size:
        label, lo, hi = CONTROLLER_VALUES[int(bad[0])]
        raise FrameError(
            "out_of_range",
            f"{name}: {label} is {float(v[bad[0]]):g}, outside {lo:g}..{hi:g}",
        )


def peek_t_ms(data: bytes) -> float | None:
    """The sender's `t_ms` of what looks like a frame (its magic), unvalidated otherwise; None
    when it is not one or the time is not finite. For following the sender's clock only."""
    if len(data) < HEADER.size or data[:4] != MAGIC:
        return None
    t_ms = float(HEADER.unpack_from(data, 0)[2])
    return t_ms if np.isfinite(t_ms) else None


def decode_frame(data: bytes, newest_seq: int | None = None) -> HandFrame:
    """Decode and validate one binary frame; raises FrameError naming what is wrong.

    `newest_seq` is the newest seq accepted on this connection; an older one is rejected.
    """
    if len(data) != FRAME_BYTES:
        raise FrameError(
            "bad_size", f"a hand frame is exactly {FRAME_BYTES} bytes; this one has {len(data)}"
        )
    magic, seq, t_ms, flags, _reserved = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise FrameError("bad_magic", f"a hand frame starts with {MAGIC!r}; got {magic!r}")
    if flags & ~KNOWN_FLAGS:
        raise FrameError(
            "bad_flags", f"flags 0x{flags:x} set bits that protocol v1 does not define"
        )
    if not np.isfinite(t_ms):
        raise FrameError("non_finite", "t_ms is NaN or infinite")
    if newest_seq is not None and seq_is_older(seq, newest_seq):
        raise FrameError("stale_seq", f"seq {seq} is older than the newest accepted ({newest_seq})")

    floats = np.frombuffer(data, dtype="<f4", count=_NUM_FLOATS, offset=_FLOATS_OFFSET)
    sections: dict[str, Array] = {}
    for (name, (offset, count)), bit in zip(
        LAYOUT.items(),
        (FLAG_HEAD, FLAG_LEFT_HAND, FLAG_RIGHT_HAND, FLAG_LEFT_CONTROLLER, FLAG_RIGHT_CONTROLLER),
        strict=True,
    ):
        start = (offset - _FLOATS_OFFSET) // 4
        raw = floats[start : start + count]
        valid = bool(flags & bit)
        if name.endswith("controller"):
            if valid:
                if not np.isfinite(raw).all():
                    raise FrameError("non_finite", f"{name}: a value is NaN or infinite")
                _check_poses(name, raw[:POSE_FLOATS].reshape(1, POSE_FLOATS))
                _check_controller_values(name, raw[POSE_FLOATS:])
                out = raw.astype(np.float64)
                out[:POSE_FLOATS] = out[_XYZW_TO_WXYZ]
            else:
                out = np.zeros(CONTROLLER_FLOATS)
        else:
            rows = raw.reshape(-1, POSE_FLOATS)
            if valid:
                _check_poses(name, rows)
                out = rows[:, _XYZW_TO_WXYZ].astype(np.float64)
            else:
                out = np.zeros((rows.shape[0], POSE_FLOATS))
            if name == "head":
                out = out.reshape(POSE_FLOATS)
        sections[name] = out
    return HandFrame(seq=seq, t_ms=t_ms, flags=flags, **sections)


def encode_frame(
    *,
    seq: int,
    t_ms: float,
    head: npt.ArrayLike | None = None,
    left_hand: npt.ArrayLike | None = None,
    right_hand: npt.ArrayLike | None = None,
    left_controller: npt.ArrayLike | None = None,
    right_controller: npt.ArrayLike | None = None,
    wire_order: bool = False,
) -> bytes:
    """Build one frame (for tests, benchmarks and scripted clients); None = section not valid.

    Poses are given `px py pz qw qx qy qz` unless `wire_order` is True (then xyzw as on the wire).
    """
    buf = bytearray(FRAME_BYTES)
    flags = 0
    floats = np.zeros(_NUM_FLOATS, dtype="<f4")
    values = {
        "head": head,
        "left_hand": left_hand,
        "right_hand": right_hand,
        "left_controller": left_controller,
        "right_controller": right_controller,
    }
    bits = {
        "head": FLAG_HEAD,
        "left_hand": FLAG_LEFT_HAND,
        "right_hand": FLAG_RIGHT_HAND,
        "left_controller": FLAG_LEFT_CONTROLLER,
        "right_controller": FLAG_RIGHT_CONTROLLER,
    }
    for name, value in values.items():
        if value is None:
            continue
        offset, count = LAYOUT[name]
        arr = np.array(value, dtype=np.float64).reshape(-1)
        if arr.size != count:
            raise ValueError(f"{name} needs {count} values, got {arr.size}")
        if not wire_order:
            if name.endswith("controller"):
                arr[:POSE_FLOATS] = arr[:POSE_FLOATS][_WXYZ_TO_XYZW]
            else:
                arr = arr.reshape(-1, POSE_FLOATS)[:, _WXYZ_TO_XYZW].reshape(-1)
        start = (offset - _FLOATS_OFFSET) // 4
        floats[start : start + count] = arr
        flags |= bits[name]
    HEADER.pack_into(buf, 0, MAGIC, seq & 0xFFFFFFFF, float(t_ms), flags, 0)
    buf[_FLOATS_OFFSET:] = floats.tobytes()
    return bytes(buf)
