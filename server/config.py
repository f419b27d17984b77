"""One typed settings object: CLI flags and XRTEACH_* environment variables map onto it."""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def new_token() -> str:
    """16 URL-safe characters; never a leading '-', which a command line would read as a flag."""
    token = secrets.token_urlsafe(12)
    return token if token[0] != "-" else "x" + token[1:]


# What --robot libero changes when the flag (or its XRTEACH_ variable) is not given.
LIBERO_DEFAULTS: dict[str, object] = {
    "fps": 20,
    "camera_size": "256x256",
    "camera_fps": 20.0,
    "cameras": "all",
    "camera_mesh_faces": 1500,
}


# The default `--help` and docs/configuration.md show where it is not a plain value.
DEFAULT_TEXT: dict[str, str] = {
    "robot_host": "none",
    "task": "the setup's first",
    "libero_task": "none",
    "host": "all interfaces (127.0.0.1 with --http)",
    "token": "a new random one each start",
    "cert_dir": "$XDG_CONFIG_HOME/xrteach (~/.config/xrteach)",
    "dataset": "./data/<setup>",
    "camera_devices": "none",
    "stereo_device": "none",
    "seed": "none (the scene as modelled)",
    "ice_servers": "none (same LAN)",
    "dashboard_port": "0 (any free one)",
}


def default_text(name: str) -> str:
    """A setting's default as `--help` and docs/configuration.md show it: `off`, `8443`,
    `30 (libero: 20)`, or the words of `DEFAULT_TEXT`."""
    text = DEFAULT_TEXT.get(name)
    if text is None:
        value = Settings.model_fields[name].default
        text = "off" if value is False else str(value)
    if name in LIBERO_DEFAULTS:
        text += f" (libero: {LIBERO_DEFAULTS[name]})"
    return text


def env_name(name: str) -> str:
    """The environment variable of setting `name`: XRTEACH_PORT for `port`."""
    return "XRTEACH_" + name.upper()


class Settings(BaseSettings):
    """Everything `xrteach serve` can be told. Printed at start-up."""

    model_config = SettingsConfigDict(env_prefix="XRTEACH_", extra="forbid")

    robot: str = Field("panda", description="robot setup to serve (see `xrteach robots`)")
    # Real robots (docs/real-robots.md): which backend drives the setup, and where it is.
    backend: str = Field(
        "sim",
        pattern=r"^[a-z0-9_\-]+$",
        description="sim, or a driver the setup lists (franka, xarm; see `xrteach robots`)",
    )
    robot_host: str = Field(
        "", description="the robot's address for a driver backend (two arms: LEFT_IP,RIGHT_IP)"
    )
    # Franka driver (--backend franka, robots/drivers/franka.py; defaults in FrankaOptions).
    franka_dynamics_factor: float = Field(
        1.0, gt=0.0, le=1.0, description="Franka: franky's relative dynamics factor (0 … 1]"
    )
    franka_velocity_gain: float = Field(
        10.0, gt=0.0, le=50.0, description="Franka: pull towards the joint target [1/s]"
    )
    franka_stream_hold_ms: int = Field(
        40, ge=5, le=200, description="Franka: a streamed velocity ramps to 0 after this [ms]"
    )
    franka_limit_margin: float = Field(
        0.05, ge=0.0, le=0.3, description="Franka: keep targets this far inside the limits [rad]"
    )
    franka_lost_after_ms: float = Field(
        500.0, ge=50.0, le=5000.0, description="Franka: robot clock frozen this long = lost [ms]"
    )
    franka_gripper_speed: float = Field(0.1, gt=0.0, le=0.2, description="Franka Hand speed [m/s]")
    franka_gripper_force: float = Field(
        20.0, gt=0.0, le=70.0, description="Franka Hand grasp force [N]"
    )
    franka_no_realtime: bool = Field(
        False, description="Franka: do not require a realtime kernel (franky-sim only)"
    )
    # UFACTORY xArm driver (--backend xarm, robots/drivers/xarm.py).
    xarm_gripper: Literal["xarm", "none"] = Field(
        "xarm", description="xArm: drive the xArm Gripper through the SDK, or none"
    )
    xarm_gripper_speed: int = Field(3000, ge=1, le=5000, description="xArm Gripper speed [r/min]")
    xarm_max_joint_speed: float = Field(
        2.0, gt=0, le=3.1416, description="xArm: streamed joint targets move at most this [rad/s]"
    )
    core: Literal["process", "thread"] = Field(
        "process",
        description="run control loop, session and robot in their own process (or a thread)",
    )
    rt_priority: int = Field(
        20,
        ge=0,
        le=99,
        description="real-time priority (SCHED_FIFO) of the control core's control and e-stop "
        "threads, and half of it for the event loop that reads the operator's frames, where the "
        "system allows it (root or CAP_SYS_NICE); 0: none (nice only)",
    )
    home_speed: float = Field(
        0.3, gt=0.0, le=1.0, description="joint speed of the Home motion [rad/s]"
    )
    task: str = Field(
        "",
        description="the setup's task: a name `xrteach robots` lists (allegro/peg_lift), or for "
        "--robot libero SUITE/INDEX or its language",
    )
    libero_task: str = Field("", description="older spelling of --task for --robot libero")
    seed: int | None = Field(
        None,
        ge=0,
        le=2**31 - 1,  # server/messages.py SEED_MAX
        description="where the task's objects start: without it where the scene puts them; with "
        "it the first episode's is drawn from it (LIBERO: which init state), and each sim reset "
        "without a seed takes the next",
    )
    host: str | None = Field(None, description="interface to bind")
    token: str | None = Field(None, description="access token for /ws and mutating REST calls")
    port: int = Field(8443, ge=1, le=65535, description="HTTPS (or HTTP) port")
    http: bool = Field(False, description="plain HTTP (for `adb reverse` to localhost)")
    cert_dir: Path | None = Field(None, description="where the self-signed certificate is kept")
    dataset: Path | None = Field(None, description="dataset folder the recorder writes")
    fps: int = Field(30, ge=1, le=120, description="recording rate of the dataset [samples/s]")
    video_codec: Literal["h264", "av1"] = Field(
        "h264", description="the recording's video codec (h264 plays everywhere; av1 is smaller)"
    )
    synthetic_cameras: int = Field(
        0, ge=0, le=8, description="add N synthetic test-pattern cameras (tests, benchmarks)"
    )
    synthetic_camera_size: str = Field(
        "320x240", pattern=r"^\d{2,4}x\d{2,4}$", description="WIDTHxHEIGHT of synthetic cameras"
    )
    synthetic_stereo: bool = Field(
        False,
        description="add a synthetic side-by-side stereo camera 'synthetic_stereo' (each eye "
        "--synthetic-camera-size; tests, benchmarks)",
    )
    # Camera feeds (docs/video.md): sim cameras of the setup and/or OpenCV devices, over WebRTC.
    cameras: str = Field(
        "scene",
        pattern=r"^[A-Za-z0-9_,\-]*$",
        description="sim cameras to stream and record: 'all' (the setup's), 'none', or names a,b",
    )
    camera_devices: str = Field(
        "", description="real cameras through OpenCV: name=index-or-path[,name=...]"
    )
    camera_size: str = Field(
        "640x480", pattern=r"^\d{2,4}x\d{2,4}$", description="WIDTHxHEIGHT of every camera"
    )
    # Stereo (docs/video.md, "Stereo"): frames are left | right, each eye --camera-size.
    stereo_baseline: float = Field(
        0.063,
        gt=0.0,
        le=1.0,
        description="--cameras stereo: distance between the sim stereo camera's eyes [m]",
    )
    stereo_device: str = Field(
        "",
        description="a real side-by-side stereo camera through OpenCV (one frame = left|right): "
        "name=index-or-path",
    )
    stereo_device_baseline: float = Field(
        0.063, gt=0.0, le=1.0, description="the real stereo camera's baseline [m]"
    )
    stereo_device_fov: float = Field(
        90.0, gt=10.0, lt=180.0, description="the real stereo camera's horizontal FOV per eye [deg]"
    )
    camera_fps: float = Field(30.0, gt=0, le=60, description="camera frame rate [frames/s]")
    camera_quality: Literal["fast", "full"] = Field(
        "fast", description="sim rendering: fast (no MSAA/shadows/reflections/skybox) or full"
    )
    camera_mesh_faces: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="sim rendering: meshes over this many triangles are simplified for the "
        "cameras (0 = as they are; software GL pays per triangle)",
    )
    stream_codec: Literal["vp8", "h264"] = Field(
        "vp8", description="the headset stream's preferred WebRTC codec (the other is offered too)"
    )
    ice_servers: str = Field("", description="comma-separated STUN/TURN URLs for WebRTC")
    webrtc_loopback: bool = Field(
        False, description="WebRTC on 127.0.0.1 only (tests: loopback-only ICE candidates)"
    )
    no_dashboard: bool = Field(False, description="do not start the viser dashboard")
    dashboard_port: int = Field(
        0,
        ge=0,
        le=65535,
        description="viser's private loopback port; browsers use /dashboard/",
    )
    scale: float = Field(1.0, gt=0.0, le=2.0, description="initial motion scale")
    precision_scale: float = Field(0.3, gt=0.0, le=2.0, description="scale of precision mode")
    gripper_mode: Literal["continuous", "toggle"] = Field(
        "continuous", description="pinch → gripper: width follows the pinch, or each pinch toggles"
    )
    controller_clutch: Literal["hold", "session"] = Field(
        "hold",
        description="controllers: hold = an arm follows only while its grip is held; "
        "session = whenever engaged, like a hand",
    )
    facing_operator: bool = Field(False, description="the robot faces the operator (mirror map)")
    filter: bool = Field(False, description="One Euro filter on the end-effector target")
    max_ee_speed: float = Field(1.0, gt=0, le=5.0, description="end-effector speed limit [m/s]")
    max_ee_angular_speed: float = Field(
        4.0, gt=0, le=20.0, description="end-effector rotation speed limit [rad/s]"
    )
    stale_after_ms: float = Field(150.0, gt=0, description="auto-pause after this long w/o input")
    request_timeout: float = Field(
        10.0, gt=0, le=300, description="seconds a client has for a request's headers, and its body"
    )
    log_level: Literal["debug", "info", "warning", "error"] = Field(
        "info",
        description="debug also logs every HTTP request and the tracebacks behind start-up errors",
    )

    @model_validator(mode="after")
    def _setup_defaults(self) -> Settings:
        """--robot libero records like LeRobot's LIBERO datasets unless told otherwise: at the
        control rate (20 Hz), both cameras (agentview, wrist), 256×256 (docs/libero.md)."""
        if self.robot == "libero":
            given = self.model_fields_set
            for name, value in LIBERO_DEFAULTS.items():
                if name not in given:
                    setattr(self, name, value)
        return self

    def bind_host(self) -> str:
        if self.host is not None:
            return self.host
        return "127.0.0.1" if self.http else "0.0.0.0"

    def scheme(self) -> str:
        return "http" if self.http else "https"

    def dataset_dir(self) -> Path:
        return self.dataset if self.dataset is not None else Path("data") / self.robot
