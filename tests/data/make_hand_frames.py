"""Writes tests/data/hand_frames.json: shared test vectors for every encoder/decoder of protocol v1.

Run from the repository root: `.venv/bin/python tests/data/make_hand_frames.py`. Values are rounded
to float32 first, so the JSON numbers are exactly what the wire carries and any encoder that writes
them as float32 little-endian must reproduce `hex` byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from retarget.synthetic_hand import head_pose, synthetic_hand
from retarget.transforms import quat_from_axis_angle
from server.protocol import FRAME_BYTES, encode_frame

OUT = Path(__file__).with_name("hand_frames.json")


def f32(values: np.ndarray) -> list:
    return np.asarray(values, dtype=np.float32).astype(np.float64).tolist()


def wire(poses: np.ndarray) -> np.ndarray:
    """wxyz rows → wire rows (xyzw)."""
    p = np.atleast_2d(poses)
    return p[:, [0, 1, 2, 4, 5, 6, 3]]


def vector(name: str, seq: int, t_ms: float, **sections: np.ndarray | None) -> dict:
    wire_sections = {}
    for key, value in sections.items():
        if value is None:
            wire_sections[key] = None
        elif key.endswith("controller"):
            v = np.array(value, dtype=np.float64)
            v[:7] = wire(v[:7])[0]
            wire_sections[key] = f32(v)
        elif key == "head":
            wire_sections[key] = f32(wire(value)[0])
        else:
            wire_sections[key] = f32(wire(value))
    data = encode_frame(
        seq=seq, t_ms=t_ms, wire_order=True, **{k: v for k, v in wire_sections.items()}
    )
    assert len(data) == FRAME_BYTES
    flags = int.from_bytes(data[16:20], "little")
    return {
        "name": name,
        "seq": seq,
        "t_ms": t_ms,
        "flags": flags,
        **wire_sections,
        "hex": data.hex(),
    }


def main() -> None:
    q_tilt = quat_from_axis_angle([1.0, 0.2, 0.0], 0.4)
    controller = np.concatenate(
        [[0.2, 1.1, -0.3], q_tilt, [1.0, 0.5, -0.25, 0.75, 1.0, 0.0, 0.0, 0.0]]
    )
    vectors = [
        vector(
            "both_hands_and_head",
            seq=1,
            t_ms=1700000000123.25,
            head=head_pose((0.0, 1.6, 0.0), 0.3),
            left_hand=synthetic_hand((-0.2, 1.2, -0.35), side="left"),
            right_hand=synthetic_hand((0.2, 1.2, -0.35), q_tilt, pinch=0.5),
            left_controller=None,
            right_controller=None,
        ),
        vector(
            "right_hand_only_seq_wraps",
            seq=4294967295,
            t_ms=5.5,
            head=None,
            left_hand=None,
            right_hand=synthetic_hand((0.1, 1.0, -0.4), pinch=1.0),
            left_controller=None,
            right_controller=None,
        ),
        vector(
            "controllers",
            seq=42,
            t_ms=1234.5,
            head=head_pose((0.1, 1.5, 0.2), -1.0),
            left_hand=None,
            right_hand=None,
            left_controller=None,
            right_controller=controller,
        ),
        vector(
            "nothing_tracked",
            seq=7,
            t_ms=0.0,
            head=None,
            left_hand=None,
            right_hand=None,
            left_controller=None,
            right_controller=None,
        ),
    ]
    doc = {
        "protocol": 1,
        "frame_bytes": FRAME_BYTES,
        "pose_order": "px py pz qx qy qz qw (wire order, WebXR local-floor)",
        "note": "A null section has its valid bit 0 and is zero-filled on the wire.",
        "vectors": vectors,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT} ({len(vectors)} vectors)")


if __name__ == "__main__":
    main()
