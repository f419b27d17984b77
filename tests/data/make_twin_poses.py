"""Writes tests/data/twin_poses.json: shared test vectors of the twin's `XRP1` pose message.

Run from the repository root: `.venv/bin/python tests/data/make_twin_poses.py`. Numbers are
rounded to float32 first, so the JSON values are exactly what the wire carries; every decoder
(server/twin/poses.py, webxr_client/twin_protocol.ts) must read `hex` back to them, and the
encoder must reproduce `hex` byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from server.twin.poses import HEADER_BYTES, MAGIC, PoseEncoder, message_bytes

OUT = Path(__file__).with_name("twin_poses.json")


def f32(values: np.ndarray) -> list:
    return np.asarray(values, dtype=np.float32).astype(np.float64).tolist()


def unit_quat(axis: Any, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([a * np.sin(angle / 2), [np.cos(angle / 2)]])  # xyzw


def vector(name: str, seq: int, t_ms: float, scene_id: int, bodies, targets, limits) -> dict:
    bodies = f32(bodies)
    targets = [None if t is None else f32(t) for t in targets]
    enc = PoseEncoder(scene_id, len(bodies), len(targets))
    data = enc.encode(seq, t_ms, np.array(bodies).reshape(-1, 7), targets, limits)
    assert len(data) == message_bytes(len(bodies), len(targets))
    return {
        "name": name,
        "seq": seq,
        "t_ms": t_ms,
        "scene_id": scene_id,
        "bodies": bodies,
        "targets": targets,
        "limits": [int(v) for v in limits],
        "hex": data.hex(),
    }


def main() -> None:
    rng = np.random.default_rng(9)
    three = [
        np.concatenate([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]),
        np.concatenate([[0.0, 0.0, 0.333], unit_quat([0, 0, 1], 0.5)]),
        np.concatenate([[0.31, -0.12, 0.58], unit_quat([1, 2, 3], -2.0)]),
    ]
    many = [
        np.concatenate(
            [rng.uniform(-1.5, 1.5, 3), unit_quat(rng.normal(size=3), rng.uniform(-3, 3))]
        )
        for _ in range(40)
    ]
    vectors = [
        vector("one_arm_with_target", 1, 1700000000123.25, 0x1234ABCD, three,
               [np.concatenate([[0.45, 0.05, 0.3], unit_quat([1, 0, 0], np.pi)])], [0, 40, 255]),
        vector("one_arm_no_target", 0xFFFFFFFF, 0.0, 7, three, [None], [0, 0, 0]),
        vector("two_arms_second_target_only", 42, 1700000000999.5, 0xFFFFFFFF, many,
               [None, np.concatenate([[-0.2, 0.3, 0.9], unit_quat([0, 1, 0], 1.0)])],
               [int(v) for v in rng.integers(0, 256, 40)]),
        vector("no_arms", 3, 12.5, 0, three[:1], [], [9]),
    ]  # fmt: skip
    doc = {
        "magic": MAGIC.decode(),
        "header_bytes": HEADER_BYTES,
        "pose_order": "px py pz qx qy qz qw (MuJoCo world frame: +Z up, metres)",
        "note": "targets: one entry per arm, null when that arm has no IK target (mask bit 0).",
        "vectors": vectors,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {len(vectors)} vectors to {OUT}")


if __name__ == "__main__":
    main()
