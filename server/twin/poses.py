"""The twin's pose message (server → client, magic `XRP1`): one table of offsets and an encoder.

Layout (little-endian; docs/protocol.md, "Twin poses"). The header is fixed; the sections that
follow repeat per body (N, in the order of `GET /api/scene` `bodies`) or per arm (M, in the order
of `arms`):

| offset          | type            | field                                                    |
|-----------------|-----------------|----------------------------------------------------------|
| 0               | 4 bytes         | magic `XRP1`                                             |
| 4               | u32             | `seq`, +1 per message (wraps at 2^32)                    |
| 8               | f64             | `t_ms`: server wall clock (Unix epoch) of the snapshot   |
| 16              | u32             | `scene_id`: the GLB these poses belong to                |
| 20              | u16             | N, bodies                                                |
| 22              | u8              | M, arms                                                  |
| 23              | u8              | `target_mask`: bit i = arm i has an IK target            |
| 24              | f32 × 7 × N     | body poses `px py pz qx qy qz qw`, MuJoCo world frame    |
| 24 + 28 N       | f32 × 7 × M     | IK targets of the end-effector sites, same frame         |
| 24 + 28 (N + M) | u8 × N          | joint-limit proximity of each body's own joints, 0…255   |

Total: 24 + 29 N + 28 M bytes. Positions in metres; quaternions unit, xyzw.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

MAGIC = b"XRP1"
HEADER = struct.Struct("<4sIdIHBB")  # magic, seq, t_ms, scene_id, n_bodies, n_arms, target_mask
HEADER_BYTES = HEADER.size  # 24
POSE_FLOATS = 7
POSE_BYTES = 4 * POSE_FLOATS
MAX_BODIES = 0xFFFF
MAX_ARMS = 8  # target_mask is one byte

# field → offset (bytes, from the start); the sized sections depend on N bodies and M arms.
OFFSETS = {"magic": 0, "seq": 4, "t_ms": 8, "scene_id": 16, "n_bodies": 20, "n_arms": 22,
           "target_mask": 23, "bodies": 24}  # fmt: skip


def targets_offset(n_bodies: int) -> int:
    return HEADER_BYTES + POSE_BYTES * n_bodies


def limits_offset(n_bodies: int, n_arms: int) -> int:
    return HEADER_BYTES + POSE_BYTES * (n_bodies + n_arms)


def message_bytes(n_bodies: int, n_arms: int) -> int:
    return limits_offset(n_bodies, n_arms) + n_bodies


F32 = npt.NDArray[np.float32]


@dataclass
class PoseMessage:
    """A decoded `XRP1` message (what the client's decoder also produces)."""

    seq: int
    t_ms: float
    scene_id: int
    bodies: F32  # (N, 7)
    targets: list[F32 | None]  # per arm, (7,) or None
    limits: npt.NDArray[np.uint8]  # (N,)


class PoseEncoder:
    """Encodes into one preallocated buffer (N and M fixed per scene); `encode` returns a copy."""

    def __init__(self, scene_id: int, n_bodies: int, n_arms: int) -> None:
        if not 0 <= n_bodies <= MAX_BODIES or not 0 <= n_arms <= MAX_ARMS:
            raise ValueError(f"{n_bodies} bodies / {n_arms} arms do not fit the XRP1 layout")
        self.scene_id = scene_id & 0xFFFFFFFF
        self.n_bodies = n_bodies
        self.n_arms = n_arms
        self.size = message_bytes(n_bodies, n_arms)
        self._buf = bytearray(self.size)
        view = memoryview(self._buf)
        self._bodies = np.frombuffer(view, np.float32, POSE_FLOATS * n_bodies, HEADER_BYTES)
        self._targets = np.frombuffer(
            view, np.float32, POSE_FLOATS * n_arms, targets_offset(n_bodies)
        )
        self._limits = np.frombuffer(view, np.uint8, n_bodies, limits_offset(n_bodies, n_arms))

    def encode(
        self,
        seq: int,
        t_ms: float,
        bodies: npt.ArrayLike,
        targets: list[npt.ArrayLike | None],
        limits: npt.ArrayLike,
    ) -> bytes:
        """`bodies` (N, 7) and `targets` (M entries, each (7,) or None) as px py pz qx qy qz qw."""
        if len(targets) != self.n_arms:
            raise ValueError(f"expected {self.n_arms} targets, got {len(targets)}")
        mask = 0
        self._targets[:] = 0.0
        for i, target in enumerate(targets):
            if target is not None:
                mask |= 1 << i
                self._targets[POSE_FLOATS * i : POSE_FLOATS * (i + 1)] = target
        HEADER.pack_into(
            self._buf, 0, MAGIC, seq & 0xFFFFFFFF, t_ms, self.scene_id, self.n_bodies,
            self.n_arms, mask,
        )  # fmt: skip
        self._bodies[:] = np.asarray(bodies, dtype=np.float32).reshape(-1)
        self._limits[:] = limits
        return bytes(self._buf)


class PoseMessageError(ValueError):
    pass


def decode(data: bytes) -> PoseMessage:
    """The reference decoder (tests, scripts); raises PoseMessageError on a malformed message."""
    if len(data) < HEADER_BYTES:
        raise PoseMessageError(f"{len(data)} bytes is shorter than the header")
    magic, seq, t_ms, scene_id, n, m, mask = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise PoseMessageError(f"magic {magic!r} is not {MAGIC!r}")
    if len(data) != message_bytes(n, m):
        raise PoseMessageError(
            f"{len(data)} bytes; {n} bodies and {m} arms need {message_bytes(n, m)}"
        )
    bodies = np.frombuffer(data, np.float32, POSE_FLOATS * n, HEADER_BYTES).reshape(n, 7)
    targets_all = np.frombuffer(data, np.float32, POSE_FLOATS * m, targets_offset(n)).reshape(m, 7)
    targets: list[F32 | None] = [
        targets_all[i].copy() if mask & (1 << i) else None for i in range(m)
    ]
    limits = np.frombuffer(data, np.uint8, n, limits_offset(n, m)).copy()
    return PoseMessage(seq, t_ms, scene_id, bodies.copy(), targets, limits)
