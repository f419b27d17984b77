"""The dataset's features (LeRobot v3 `info.json` entries) for a robot setup and its cameras."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from retarget.controller import VALUE_NAMES
from robots.spec import RobotSpec, TaskState
from server.inputs import SOURCES
from server.protocol import NUM_HAND_JOINTS

POSE_NAMES = ["px", "py", "pz", "qw", "qx", "qy", "qz"]  # position [m], then wxyz
TELEOP_STATES = ["idle", "engaged", "paused", "estopped"]
# A controller sample: grip pose, then the xr-standard values (retarget/controller.py).
CONTROLLER_NAMES = POSE_NAMES + list(VALUE_NAMES)
INDEX_FEATURES = ("frame_index", "episode_index", "index", "task_index")
VIDEO_PREFIX = "observation.images."
ENVIRONMENT_KEY = "observation.environment_state"


@dataclass(frozen=True)
class VideoOptions:
    """How camera streams are encoded. `h264` plays everywhere; `av1` is LeRobot's default."""

    codec: str = "h264"  # "h264" | "av1"
    g: int = 2  # keyframe every 2 frames: cheap random access for training loaders
    crf: int = 23
    # Live encoding favours CPU over size (every second frame is a keyframe anyway, g=2).
    preset: str = "ultrafast"

    @property
    def encoder(self) -> str:
        return "libx264" if self.codec == "h264" else "libsvtav1"

    def encoder_options(self) -> dict[str, str]:
        if self.codec == "h264":
            # zerolatency: no B-frames and no look-ahead, so packet order is frame order and a
            # crashed episode can be cut at any frame without re-encoding.
            return {
                "g": str(self.g),
                "crf": str(self.crf),
                "preset": self.preset,
                "tune": "zerolatency",
                "bf": "0",
            }
        return {"g": str(self.g), "crf": str(self.crf + 7), "preset": "12"}


def _vector(names: list[str], dtype: str = "float32") -> dict[str, Any]:
    return {"dtype": dtype, "shape": [len(names)], "names": names}


def _scalar(dtype: str, name: str) -> dict[str, Any]:
    return {"dtype": dtype, "shape": [1], "names": [name]}


def state_names(spec: RobotSpec) -> list[str]:
    """Joint positions, then one closure (0 open … 1 closed) per gripper (LIBERO: its 8-D)."""
    if spec.dataset_layout == "libero":
        from robots.libero.dataset import STATE_NAMES

        return list(STATE_NAMES)
    return list(spec.joint_names) + [f"{g}_gripper" for g in spec.gripper_names]


def action_names(spec: RobotSpec) -> list[str]:
    """The action's names: the state's (joint targets), or LIBERO's 7-D OSC delta."""
    if spec.dataset_layout == "libero":
        from robots.libero.dataset import ACTION_NAMES

        return list(ACTION_NAMES)
    return state_names(spec)


def ee_names(spec: RobotSpec) -> list[str]:
    return [f"{arm.name}.{n}" for arm in spec.arms for n in POSE_NAMES]


def camera_key(camera: str, layout: str = "joints") -> str:
    """The video feature of a camera; on the LIBERO layout the sim cameras get the keys of
    LeRobot's LIBERO datasets (scene → observation.images.image, wrist → .image2)."""
    if layout == "libero":
        from robots.libero.dataset import IMAGE_KEYS

        if camera in IMAGE_KEYS:
            return IMAGE_KEYS[camera]
    return VIDEO_PREFIX + camera


def camera_image(rgb: np.ndarray, layout: str = "joints") -> np.ndarray:
    """A camera frame as the layout stores it: as rendered, except on the LIBERO layout, whose
    images follow the public LIBERO datasets' orientation (robots/libero/dataset.py)."""
    if layout == "libero":
        from robots.libero.dataset import public_image

        return public_image(rgb)
    return rgb


def environment_names(objects: tuple[str, ...]) -> list[str]:
    """`observation.environment_state`'s names: per object (in the task's order), its position
    [m, world frame] then its orientation quaternion wxyz (`cube.px` … `cube.qz`)."""
    return [f"{obj}.{n}" for obj in objects for n in POSE_NAMES]


def environment_state(task: TaskState | None, objects: tuple[str, ...]) -> np.ndarray:
    """The task objects' poses as `environment_names(objects)` orders them; an object the
    state lacks (no task yet) is zeros."""
    out = np.zeros(len(objects) * len(POSE_NAMES), dtype=np.float32)
    if task is None:
        return out
    for i, obj in enumerate(objects):
        pose = task.objects.get(obj)
        if pose is not None:
            k = i * len(POSE_NAMES)
            out[k : k + 3] = pose.position
            out[k + 3 : k + 7] = pose.wxyz
    return out


def build_features(
    spec: RobotSpec,
    cameras: dict[str, tuple[int, int]],
    fps: int,
    video: VideoOptions,
    *,
    objects: tuple[str, ...] = (),
) -> dict[str, dict[str, Any]]:
    """Every feature of a sample, in column order. `cameras` maps name → (height, width);
    `objects`: the task's objects, whose poses make `observation.environment_state`."""
    hand = {
        "dtype": "float32",
        "shape": [NUM_HAND_JOINTS, len(POSE_NAMES)],
        "names": ["joints", "pose"],
        "info": {"frame": "WebXR local-floor", "pose": POSE_NAMES},
    }
    controller = {
        **_vector(CONTROLLER_NAMES),
        "info": {"frame": "WebXR local-floor (grip space)", "pose": POSE_NAMES},
    }
    features: dict[str, dict[str, Any]] = {
        "observation.state": _vector(state_names(spec)),
        "action": _vector(action_names(spec)),
        "observation.velocity": _vector(list(spec.joint_names)),
        "observation.ee_pose": _vector(ee_names(spec)),
        "observation.ee_target": _vector(ee_names(spec)),
        "observation.hand.left": hand,
        "observation.hand.right": dict(hand),
        "observation.head": {
            **_vector(list(POSE_NAMES)),
            "info": {"frame": "WebXR local-floor"},
        },
        "observation.input_valid": _vector(["left_hand", "right_hand", "head"]),
        # Controllers (docs/recording.md): grip pose + buttons/axes, and what drove each side.
        "observation.controller.left": controller,
        "observation.controller.right": dict(controller),
        "observation.controller_valid": _vector(["left_controller", "right_controller"]),
        "observation.input_source": {
            "dtype": "int64",
            "shape": [2],
            "names": ["left", "right"],
            "info": {"values": list(SOURCES), "clutch": "observation.input_clutch"},
        },
        "observation.input_clutch": _vector(["left", "right"]),
        "observation.teleop.state": {
            **_scalar("int64", "state"),
            "info": {"values": TELEOP_STATES},
        },
        "observation.teleop.scale": _scalar("float32", "scale"),
        "observation.capture_time": _scalar("float64", "unix_time_s"),
        # The robot's own clock of the measurement (libfranka's, the SDK's, sim time) [s].
        "observation.robot_time": _scalar("float64", "robot_time_s"),
        "observation.hand.capture_time": _scalar("float64", "unix_time_s"),
        # Not `action.*`: LeRobot makes every `action*` key a policy output (ACTION feature).
        "observation.command_time": _scalar("float64", "unix_time_s"),  # 0: never commanded
    }
    if objects:  # LeRobot's name for the scene's state (what state-based policies read)
        features[ENVIRONMENT_KEY] = {
            **_vector(environment_names(objects)),
            "info": {"frame": "world", "pose": POSE_NAMES, "objects": list(objects)},
        }
    if spec.task_success:  # LeRobot's name: the task's success check passed (LIBERO)
        features["next.success"] = _scalar("bool", "success")
    if spec.dataset_layout == "libero":  # where in the robot episode: for `xrteach replay`
        features["observation.libero.init_state"] = _scalar("int64", "init_state")
        features["observation.libero.step"] = _scalar("int64", "step")
        # The OSC action the worker applied at that step: replay steps these exactly.
        features["observation.libero.applied_action"] = _vector(
            ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
        )
    for name in cameras:
        features[f"observation.camera_time.{name}"] = _scalar("float64", "unix_time_s")
    for name, (height, width) in cameras.items():
        features[camera_key(name, spec.dataset_layout)] = {
            "dtype": "video",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": height,
                "video.width": width,
                "video.codec": video.codec,
                "video.pix_fmt": "yuv420p",
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
                "video.g": video.g,
                "video.crf": video.crf,
                "video.video_backend": "pyav",
                "is_depth_map": False,
            },
        }
    features["timestamp"] = _scalar("float32", "timestamp")
    for name in INDEX_FEATURES:
        features[name] = _scalar("int64", name)
    return features


def video_keys(features: dict[str, dict[str, Any]]) -> list[str]:
    return [k for k, f in features.items() if f["dtype"] == "video"]


def data_keys(features: dict[str, dict[str, Any]]) -> list[str]:
    """Features stored in the data parquet (everything but videos)."""
    return [k for k, f in features.items() if f["dtype"] != "video"]


# An `image` feature's column: Hugging Face `datasets`' Image (encoded bytes, e.g. PNG).
IMAGE_TYPE = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])


def arrow_type(feature: dict[str, Any]) -> pa.DataType:
    """The Arrow column type LeRobot expects: scalar for [1], fixed-size lists otherwise; an
    `image` feature (images in the data parquet, as HuggingFaceVLA/libero stores them) is
    `datasets`' Image struct."""
    if feature["dtype"] == "image":
        return IMAGE_TYPE
    base = pa.from_numpy_dtype(feature["dtype"])
    shape = list(feature["shape"])
    if shape == [1]:
        return base
    t = base
    for n in reversed(shape):
        t = pa.list_(t, n)
    return t


def arrow_schema(features: dict[str, dict[str, Any]]) -> pa.Schema:
    return pa.schema([pa.field(k, arrow_type(features[k])) for k in data_keys(features)])


def comparable(features: dict[str, dict[str, Any]]) -> dict[str, tuple[str, tuple[int, ...]]]:
    """What must match between a dataset and the running setup: keys, dtypes and shapes."""
    out = {}
    for k, f in features.items():
        out[k] = (str(f["dtype"]), tuple(int(v) for v in f["shape"]))
    return out


def describe_mismatch(
    existing: dict[str, dict[str, Any]], wanted: dict[str, dict[str, Any]]
) -> str | None:
    """None when the features agree; otherwise a message that says what differs."""
    a, b = comparable(existing), comparable(wanted)
    if a == b:
        names_differ = [
            k for k in a if existing[k].get("names") != wanted[k].get("names") and k in wanted
        ]
        if not names_differ:
            return None
        return f"feature names differ for {', '.join(names_differ)}"
    parts = []
    missing = sorted(set(b) - set(a))
    extra = sorted(set(a) - set(b))
    if missing:
        parts.append(f"the running setup adds {', '.join(missing)}")
    if extra:
        parts.append(f"the dataset has {', '.join(extra)} which the running setup lacks")
    changed = sorted(k for k in set(a) & set(b) if a[k] != b[k])
    for k in changed:
        parts.append(
            f"{k} is {a[k][0]}{list(a[k][1])} in the dataset, {b[k][0]}{list(b[k][1])} now"
        )
    return "; ".join(parts)
