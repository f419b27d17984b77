"""Writes tests/data/messages.json: shared vectors of the JSON messages (server/messages.py).

Run from the repository root: `.venv/bin/python tests/data/make_messages.py` (MENAGERIE_ROOT set on
an offline machine). The status vectors are real: a Panda simulation's `Runtime.status()`, plus a
copy with the optional fields (LIBERO's `task`, IK `targets`, dexterous `fingertips`, a camera's
viewer reports) filled in. The `rest` vectors are REST answers, each with the name of its model
(GET /api/telemetry and /api/recording from the same simulation). tests/test_messages.py decodes
every vector with the pydantic models and webxr_client/tests/messages.test.ts with the generated
types and the schema; `invalid` vectors give the error code the socket answers with.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path
from typing import Any

from server.config import Settings
from server.runtime import Runtime

OUT = Path(__file__).with_name("messages.json")
RECORDING_STATUS_KEYS = (
    "active",
    "episode_index",
    "frames",
    "task",
    "duration_s",
    "dropped",
    "error",
)


def no_negative_zero(value: Any) -> Any:
    """-0.0 → 0.0: JavaScript's JSON writes -0 as 0, and the vectors compare as text too."""
    if isinstance(value, float):
        return value + 0.0
    if isinstance(value, dict):
        return {k: no_negative_zero(v) for k, v in value.items()}
    if isinstance(value, list):
        return [no_negative_zero(v) for v in value]
    return value


def real_replies() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """A Panda simulation's status, GET /api/telemetry and GET /api/recording answers."""
    runtime = Runtime(Settings(robot="panda", cameras="scene"))
    runtime.start()
    try:
        time.sleep(0.5)
        status = runtime.status()
        telemetry = runtime.telemetry.detail()
        recording = runtime.recorder.detail()
    finally:
        runtime.stop()
    recording["dataset"] = "data/panda"  # not this machine's path
    status["server"]["uptime_s"] = 1.5  # stable numbers, so regenerating changes little
    status["robot"]["sim_time"] = 0.5
    status["robot"]["robot_time_s"] = 0.5
    status["control"]["deadline_misses"] = 0  # start-up misses: not what a vector should show
    telemetry["control"]["deadline_misses"] = 0
    return no_negative_zero(status), no_negative_zero(telemetry), recording


def main() -> None:
    status, telemetry, recording = real_replies()
    full = copy.deepcopy(status)
    robot = full["robot"]
    robot["task"] = {
        "name": "libero_90/0",
        "language": "close the top drawer of the cabinet",
        "episode": 1,
        "step": 120,
        "success": False,
        "success_step": -1,
        "objects": {"cabinet_1": [0.1, 0.3, 0.0]},
    }
    robot["targets"] = {"right": {"position": [0.5, 0.0, 0.4]}}
    robot["fingertips"] = {"right": {"thumb": [0.4, 0.05, 0.3], "index": [0.45, 0.0, 0.3]}}
    full["teleop"]["inputs"] = {
        "right": {
            "source": "controller",
            "clutch": True,
            "grip": 1.0,
            "trigger": 0.25,
            "at_limit": False,
            "limit_events": 2,
        }
    }
    for cam in full["video"]["cameras"].values():
        cam["displayed_fps"] = [29.8]
        cam["latency_ms"] = {"p50": 41.0, "p95": None}
    full["dashboard"] = {
        "url": "http://127.0.0.1:8080",
        "refused": 0,
        "clients": 1,
        "updates": 300,
        "update_ms_p50": 1.2,
        "update_ms_p99": 3.4,
    }
    client = [
        {"type": "engage"},
        {"type": "pause"},
        {"type": "scale", "scale": 0.3},
        {"type": "estop"},
        {"type": "estop_clear"},
        {"type": "take_over"},
        {"type": "robot_home", "confirm": True},
        {"type": "robot_recover", "confirm": True},
        {"type": "record_start", "task": "put the cube in the bowl"},
        {"type": "record_stop", "keep": False},
        {"type": "ping", "t_ms": 1234.5},
        {"type": "video_request"},
        {"type": "webrtc_answer", "sdp": "v=0\r\n"},
        {
            "type": "video_stats",
            "cameras": {
                "scene": {
                    "fps": 29.8,
                    "frames": 900,
                    "latency_p50_ms": 41.0,
                    "latency_p95_ms": 63.5,
                }
            },
        },
    ]
    server = [
        {"type": "hello", "protocol": 1, "role": "none", "setup": "panda"},
        {"type": "status", "role": "operator", **status},
        {"type": "status", "role": "viewer", **full},
        {"type": "error", "code": "bad_quaternion", "message": "normalise quaternions"},
        {"type": "ack", "request": "engage", "state": "engaged"},
        {
            "type": "ack",
            "request": "record_stop",
            "state": "paused",
            "recording": {"kept": False, "episode": None, "frames": 12, "dropped": 0},
        },
        {"type": "pong", "t_ms": 1234.5, "server_ns": 987654321},
        {"type": "pong", "t_ms": None, "server_ns": 987654322},
        {
            "type": "webrtc_offer",
            "sdp": "v=0\r\n",
            "cameras": [{"name": "scene", "mid": "0", "width": 640, "height": 480, "kind": "sim"}],
            "ice_servers": [],
            "server_ms": 1000.0,
        },
        {"type": "video_none", "message": "this server streams no cameras (--cameras)"},
        {"type": "video_closed", "reason": "no video_stats for 6 s"},
    ]
    invalid = [
        [{"type": "teleport"}, "unknown_type"],
        [{"type": "scale", "scale": "0.5"}, "bad_value"],
        [{"type": "scale", "scale": True}, "bad_value"],
        [{"type": "scale"}, "bad_value"],
        [{"type": "robot_home"}, "confirm_required"],
        [{"type": "robot_recover", "confirm": 1}, "confirm_required"],
        [{"type": "record_start", "task": 7}, "bad_task"],
        [{"type": "record_stop", "keep": "yes"}, "bad_value"],
    ]
    episode = {
        "index": 0,
        "task": "put the cube in the bowl",
        "length": 90,
        "duration_s": 3.0,
        "cameras": ["scene"],
        "success": True,
    }
    rest = [
        {"model": "TelemetryReply", "json": telemetry},
        {"model": "RecordingStatus", "json": {k: recording[k] for k in RECORDING_STATUS_KEYS}},
        {"model": "RecordingDetail", "json": recording},
        {
            "model": "RecordingStopped",
            "json": {
                "kept": True,
                "episode": episode,
                "frames": 90,
                "dropped": 0,
                "commit_s": 0.14,
            },
        },
        {
            "model": "RecordingStopped",
            "json": {"kept": False, "episode": None, "frames": 12, "dropped": 0},
        },
        {
            "model": "EpisodeList",
            "json": {
                "dataset": "data/panda",
                "fps": 30,
                "episodes": [episode],
                "dataset_error": None,
            },
        },
        {
            "model": "EpisodeDetail",
            "json": {
                **episode,
                "dataset_from_index": 0,
                "dataset_to_index": 90,
                "files": {
                    "data": "data/chunk-000/file-000.parquet",
                    "observation.images.scene": "videos/observation.images.scene/chunk-000/file-000.mp4",
                },
            },
        },
        {"model": "StateReply", "json": {"state": "engaged", "scale": 1.0, "reason": "engaged"}},
    ]
    doc = {
        "comment": "made by tests/data/make_messages.py; the models are server/messages.py",
        "client": client,
        "server": server,
        "invalid_client": [{"json": m, "error": code} for m, code in invalid],
        "rest": rest,
        # The socket is lenient here by design: a bad t_ms is echoed as null, bad camera entries
        # of a heartbeat are dropped. Each: what the client sent, what the model holds.
        "lenient_client": [
            {"json": {"type": "ping", "t_ms": "soon"}, "decoded": {"type": "ping", "t_ms": None}},
            {
                "json": {"type": "video_stats", "cameras": {"scene": "x", "s2": {"fps": "f"}}},
                "decoded": {"type": "video_stats", "cameras": {"s2": {}}},
            },
        ],
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
