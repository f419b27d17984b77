"""One definition of every JSON message: the socket's both ways, the REST bodies, the status.

The WebSocket (server/ws.py) validates what clients send through `CLIENT_MESSAGE` and builds what
it sends from these models; the REST routes take and return them; `Runtime.status()` returns a
`Status`. The TypeScript types of the headset page (webxr_client/messages.gen.ts) are generated
from the JSON Schema these models give (webxr_client/messages.schema.json):

    make messages        # python -m server.messages --schema, then json-schema-to-typescript

tests/test_messages.py fails when either checked-in file differs from what the models produce,
and decodes the shared vectors of tests/data/messages.json (as webxr_client/tests do). See
docs/protocol.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from typing import Annotated, Any, Literal, TypeAlias

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    model_validator,
)
from pydantic.json_schema import GenerateJsonSchema
from pydantic_core import PydanticCustomError

from server.session import MAX_SCALE, MIN_SCALE
from server.text import TextError, client_text

SEED_MAX = 2**31 - 1  # the largest seed a reset takes (a JSON-safe int32; also `--seed`'s)

__all__ = [
    "CLIENT_MESSAGE",
    "SERVER_MESSAGE",
    "Ack",
    "ClientMessage",
    "ConfirmBody",
    "ControlTelemetry",
    "EpisodeDetail",
    "EpisodeInfo",
    "EpisodeList",
    "ErrorMessage",
    "EstopBody",
    "Hello",
    "LayerBody",
    "MessageError",
    "Percentiles",
    "Pong",
    "RecordingDetail",
    "RecordingStatus",
    "RecordingStopped",
    "Role",
    "ScaleBody",
    "ServerMessage",
    "StagesTelemetry",
    "StartBody",
    "StateReply",
    "Status",
    "StatusMessage",
    "StopBody",
    "TaskStatus",
    "TelemetryReply",
    "TeleopStateName",
    "VideoClosed",
    "VideoNone",
    "WebrtcOffer",
    "check_field",
    "decode_client",
    "json_schema",
    "refusal",
]

MAX_ABS_NUMBER = 1e9  # JSON integers beyond this are refused before any float() of them
# Text from clients (server/text.py's `client_text`: UTF-8 without surrogates or control
# characters), its size in UTF-8 bytes.
MAX_TASK_BYTES = 500
MAX_REASON_BYTES = 200

TeleopStateName: TypeAlias = Literal["idle", "engaged", "paused", "estopped"]
# operator: this socket holds the lease; viewer: another one does; none: the lease is free.
Role: TypeAlias = Literal["operator", "viewer", "none"]
Vec: TypeAlias = list[float]


def finite_number(value: object) -> bool:
    """A plain finite JSON number (no bool, no huge integer, no NaN/inf)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if isinstance(value, int):
        return abs(value) <= MAX_ABS_NUMBER
    return math.isfinite(value)


def _finite(value: object) -> object:
    if not finite_number(value):
        raise ValueError("must be a finite number")
    return value


def _finite_or_none(value: object) -> object:
    return value if finite_number(value) else None


def _exactly_true(value: object) -> object:
    if value is not True:
        raise ValueError("must be true")
    return value


def _text(field: str, max_bytes: int) -> Any:
    def check(value: object) -> str:
        try:
            return client_text(value, field, max_bytes=max_bytes)
        except TextError as exc:
            raise PydanticCustomError("client_text", exc.message) from None

    return BeforeValidator(check)


# `"confirm": true`: the operator checked the robot is clear (1 or "yes" do not count).
Confirm = Annotated[Literal[True], BeforeValidator(_exactly_true)]
# JSON true or false only (1, "no", "off" are refused), on every door.
StrictBool = Annotated[bool, Field(strict=True)]
TaskText = Annotated[
    str, _text("task", MAX_TASK_BYTES), Field(json_schema_extra={"maxBytes": MAX_TASK_BYTES})
]
ReasonText = Annotated[
    str, _text("reason", MAX_REASON_BYTES), Field(json_schema_extra={"maxBytes": MAX_REASON_BYTES})
]
FiniteNumber = Annotated[float, BeforeValidator(_finite)]
# ping's t_ms: echoed when it is a plain finite number, else null (never an error).
EchoNumber = Annotated[float | None, BeforeValidator(_finite_or_none)]


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Message(Model):
    """A socket message: `type` is always sent, even though it has its default."""

    model_config = ConfigDict(extra="ignore")  # clients may add fields; servers ignore them

    @model_validator(mode="after")
    def _type_is_set(self) -> Message:
        self.__pydantic_fields_set__.add("type")
        return self


# ---- client → server --------------------------------------------------------------------------
class Engage(Message):
    """idle/paused → engaged (needs a tracked hand or controller in the last 150 ms)."""

    type: Literal["engage"] = "engage"


class Pause(Message):
    type: Literal["pause"] = "pause"


class Scale(Message):
    """The motion scale (1.0 = hand motion 1:1; 0.3 = precision)."""

    type: Literal["scale"] = "scale"
    scale: FiniteNumber = Field(json_schema_extra={"minimum": MIN_SCALE, "maximum": MAX_SCALE})


class Estop(Message):
    """Any client, any state → estopped; the robot holds."""

    type: Literal["estop"] = "estop"


class EstopClear(Message):
    type: Literal["estop_clear"] = "estop_clear"


class TakeOver(Message):
    """This client becomes the operator; the previous one a viewer; engaged → paused."""

    type: Literal["take_over"] = "take_over"


class RobotHome(Message):
    type: Literal["robot_home"] = "robot_home"
    confirm: Confirm


class RobotRecover(Message):
    type: Literal["robot_recover"] = "robot_recover"
    confirm: Confirm


class RecordStart(Message):
    type: Literal["record_start"] = "record_start"
    task: TaskText


class RecordStop(Message):
    type: Literal["record_stop"] = "record_stop"
    keep: StrictBool = True


class Ping(Message):
    type: Literal["ping"] = "ping"
    t_ms: EchoNumber = None


class VideoRequest(Message):
    type: Literal["video_request"] = "video_request"


class WebrtcAnswer(Message):
    type: Literal["webrtc_answer"] = "webrtc_answer"
    sdp: Any = Field(json_schema_extra={"type": "string"})  # checked by the video service


class VideoStatsCamera(BaseModel):
    """What the page measures for one camera (fields it cannot measure are left out)."""

    fps: float | None = None
    frames: float | None = None
    latency_p50_ms: float | None = None
    latency_p95_ms: float | None = None


def _camera_stats(value: object) -> object:
    """Keep what is well formed: a bad entry is dropped, the heartbeat still counts."""
    if not isinstance(value, dict):
        return None
    return {
        str(name): {k: v for k, v in stats.items() if finite_number(v)}
        for name, stats in value.items()
        if isinstance(stats, dict)
    }


class VideoStats(Message):
    """Once a second per watching page: also the heartbeat of its peer (never refused)."""

    type: Literal["video_stats"] = "video_stats"
    cameras: Annotated[dict[str, VideoStatsCamera] | None, BeforeValidator(_camera_stats)] = None


ClientMessage: TypeAlias = Annotated[
    Engage
    | Pause
    | Scale
    | Estop
    | EstopClear
    | TakeOver
    | RobotHome
    | RobotRecover
    | RecordStart
    | RecordStop
    | Ping
    | VideoRequest
    | WebrtcAnswer
    | VideoStats,
    Field(discriminator="type"),
]
CLIENT_MESSAGE: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)


class MessageError(Exception):
    """A client message the server refuses: `code` and `message` go into an `error` message."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


# A value that fails its field, on any door (a socket message, a REST body, a dashboard event):
# the code and words it gets. None: the field's own check says why (text, server/text.py).
FIELD_ERRORS: dict[str, tuple[str, str | None]] = {
    "scale": ("bad_value", f'"scale" must be a finite number from {MIN_SCALE} to {MAX_SCALE}'),
    "keep": ("bad_value", '"keep" must be true or false (a JSON boolean)'),
    "visible": ("bad_value", '"visible" must be true or false (a JSON boolean)'),
    "confirm": (
        "confirm_required",
        '{kind} needs "confirm": true (the operator checked the robot is clear)',
    ),
    "task": ("bad_task", None),
    "reason": ("bad_text", None),
}


def refusal(kind: str, error: Mapping[str, Any]) -> MessageError:
    """The error for a value of `kind` (a message type or a REST action) that failed its model."""
    field = str(error["loc"][0]) if error["loc"] else ""
    code, words = FIELD_ERRORS.get(field, ("bad_value", None))
    if words is not None:
        return MessageError(code, words.format(kind=kind))
    if error["type"] == "client_text":
        return MessageError(code, error["msg"])
    if field in FIELD_ERRORS:  # a text field that is missing
        return MessageError(code, f'"{field}" must be a non-empty string')
    return MessageError(code, f"{kind}.{field}: {error['msg']}; see docs/protocol.md")


def check_field(model: type[BaseModel], field: str, value: object, kind: str) -> Any:
    """`value` as `model`'s `field` takes it (the dashboard's events), else `MessageError`."""
    try:
        return getattr(model.model_validate({field: value}), field)
    except ValidationError as exc:
        raise refusal(kind, exc.errors(include_url=False)[0]) from None


def decode_client(message: dict[str, Any]) -> ClientMessage:
    """A parsed JSON object with a `type` string as its model; raises `MessageError`."""
    kind = message["type"]
    if kind not in CLIENT_TYPES:
        raise MessageError("unknown_type", f"unknown message type {kind!r}; see docs/protocol.md")
    try:
        return CLIENT_MESSAGE.validate_python(message)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        # The union's tag comes first in `loc`: ("record_start", "task").
        raise refusal(kind, {**first, "loc": first["loc"][1:]}) from None


CLIENT_TYPES: tuple[str, ...] = tuple(
    m.model_fields["type"].default
    for m in (
        Engage,
        Pause,
        Scale,
        Estop,
        EstopClear,
        TakeOver,
        RobotHome,
        RobotRecover,
        RecordStart,
        RecordStop,
        Ping,
        VideoRequest,
        WebrtcAnswer,
        VideoStats,
    )
)


# ---- status (GET /api/status, the socket's status message, the dashboard) ----------------------
class Health(Model):
    """The backend's health (docs/real-robots.md)."""

    ok: bool
    connected: bool
    fault: bool
    fault_code: int | str | None
    fault_text: str | None
    faults: int
    last_error: str | None
    command_latency_ms: float | None


class Pose(Model):
    position: Vec
    wxyz: Vec


class Target(Model):
    position: Vec


class Workspace(Model):
    min: Vec
    max: Vec


class TaskStatus(Model):
    """The setup's task and its success check (HUD, dashboard): LIBERO's and our scenes'."""

    name: str
    language: str
    episode: int
    # The seed the episode's start was drawn from (POST /api/sim/reset, `--seed`); -1: the
    # objects started where the scene puts them (no seed given since the server started).
    seed: int = -1
    step: int
    success: bool
    success_step: int
    objects: dict[str, Vec]  # positions [m, world frame]
    object_wxyz: dict[str, Vec] = {}  # their orientations (quaternion w, x, y, z)
    # Our scenes: per object, the bodies touching it now (empty for LIBERO).
    touching: dict[str, list[str]] = {}


class RobotStatus(Model):
    setup: str
    backend: str
    simulated: bool
    health: Health
    homing: bool
    joint_names: list[str]
    q: Vec
    end_effectors: dict[str, Pose]
    grippers: dict[str, float]
    fingertips: dict[str, dict[str, Vec]] | None = None  # dexterous hands only
    sim_time: float
    robot_time_s: float
    workspace: Workspace
    task: TaskStatus | None = None  # LIBERO only
    targets: dict[str, Target] | None = None  # while the IK has targets


class SideInput(Model):
    """What drives one operator side (server/inputs.py)."""

    source: Literal["hand", "controller"] | None
    clutch: bool  # the side's arm follows now (a hand while engaged; a controller's grip held)
    grip: float | None  # null for a hand
    trigger: float | None
    at_limit: bool  # at a workspace or joint limit (haptic pulse)
    limit_events: int


class TeleopStatus(Model):
    state: TeleopStateName
    scale: float
    operator_connected: bool
    reason: str
    precision_scale: float  # the server's --precision-scale: what the Precision toggle sets
    inputs: dict[str, SideInput]  # per operator side ("right"; "left" too on two-arm setups)


class InputStatus(Model):
    frames_accepted: int
    frames_rejected: int
    frames_skipped: int
    rejected_by_code: dict[str, int]
    rate_hz: float


class LatencyStatus(Model):
    pipeline_p50: float
    pipeline_p99: float
    ik_p50: float
    ik_p99: float


class RecordingStatus(Model):
    active: bool
    episode_index: int | None
    frames: int
    task: str | None
    duration_s: float
    dropped: int
    error: str | None


class CoreInfo(Model):
    """Where the control core runs (docs/architecture.md)."""

    mode: Literal["process", "thread"]
    alive: bool
    pid: int | None = None
    # How the control thread is scheduled: "SCHED_FIFO 20" (--rt-priority), or "normal"
    # (with why real-time was not allowed); None before the core started.
    scheduling: str | None = None


class ControlStatus(Model):
    rate_hz: float
    ik_failures: int
    # How often the jump guard held a tracked wrist that leapt between two frames (a tracking
    # glitch, or frames late in a burst) until it settled: once per leap.
    wrist_jumps: int = 0
    deadline_misses: int
    last_error: str | None
    core: CoreInfo | None = None


class ServerInfo(Model):
    uptime_s: float
    scheme: str
    # How the event loop that reads the operator's frames is scheduled ("SCHED_FIFO 10", or
    # "normal" with why real-time was not allowed; --rt-priority).
    event_loop: str = "normal"
    # Statuses built since the start: one per period (STATUS_PERIOD_S), shared by every socket,
    # REST call and the dashboard however many watch.
    status_builds: int = 0


class DashboardInfo(Model):
    url: str | None
    refused: int
    clients: int
    updates: int
    update_ms_p50: float
    update_ms_p99: float


class CameraLatency(Model):
    p50: float | None
    p95: float | None


class StereoInfo(Model):
    baseline_m: float
    hfov_deg: float


class VideoCamera(Model):
    kind: str
    size: list[int]
    state: Literal["ok", "idle", "starting", "no_signal"]
    fps: float
    frames: int
    error: str | None
    viewers: int
    displayed_fps: list[float] | None = None  # while pages report video_stats
    latency_ms: CameraLatency | None = None
    stereo: StereoInfo | None = None  # a side-by-side stereo camera (docs/video.md, "Stereo")


class VideoStatus(Model):
    cameras: dict[str, VideoCamera]
    viewers: int
    codec: str
    viewer_codecs: list[str | None]
    reaped: int


class Status(Model):
    """Live state of robot, session, input, latency and recording (docs/rest.md)."""

    protocol: int
    robot: RobotStatus
    teleop: TeleopStatus
    input: InputStatus
    latency_ms: LatencyStatus
    recording: RecordingStatus
    control: ControlStatus
    server: ServerInfo
    dashboard: DashboardInfo | None
    video: VideoStatus


# ---- server → client ----------------------------------------------------------------------------
class Hello(Message):
    """Once after connect."""

    type: Literal["hello"] = "hello"
    protocol: int
    role: Role
    setup: str


class StatusMessage(Message, Status):
    """10 times a second: the fields of GET /api/status and this socket's role."""

    model_config = ConfigDict(extra="forbid")
    type: Literal["status"] = "status"
    role: Role


class ErrorMessage(Message):
    """A rejected frame (at most one per code per second) or request."""

    type: Literal["error"] = "error"
    code: str
    message: str


class EpisodeInfo(Model):
    index: int
    task: str
    length: int
    duration_s: float
    cameras: list[str]
    success: bool | None  # the task's success check passed (null: the setup has no task)
    # The seed of the start it was recorded from (null: no task, or recorded before seeds).
    seed: int | None = None


class RecordingStopped(Model):
    """What POST /api/recording/stop (and the socket's record_stop) did."""

    kept: bool
    episode: EpisodeInfo | None
    frames: int
    dropped: int
    commit_s: float | None = None


class Ack(Message):
    """A request was carried out."""

    type: Literal["ack"] = "ack"
    request: str
    state: TeleopStateName
    recording: RecordingStatus | RecordingStopped | None = None  # record_start / record_stop


class Pong(Message):
    type: Literal["pong"] = "pong"
    t_ms: float | None  # the ping's, when it was a finite number
    server_ns: int  # the server's monotonic clock [ns]


class OfferCamera(Model):
    name: str
    mid: str
    width: int  # of the frame: a side-by-side stereo frame is two eyes wide
    height: int
    kind: str
    layout: Literal["mono", "side_by_side"] = "mono"  # side_by_side: left eye | right eye
    baseline_m: float | None = None  # stereo: between the eyes' optical centres [m]
    hfov_deg: float | None = None  # stereo: one eye's horizontal field of view [deg]


class WebrtcOffer(Message):
    """The offer: one send-only video transceiver per camera; `mid` maps a track to a camera."""

    type: Literal["webrtc_offer"] = "webrtc_offer"
    sdp: str
    cameras: list[OfferCamera]
    ice_servers: list[str]
    server_ms: float


class VideoNone(Message):
    """Instead of an offer: this server streams no cameras."""

    type: Literal["video_none"] = "video_none"
    message: str


class VideoClosed(Message):
    """The server closed this socket's peer; send video_request to start again."""

    type: Literal["video_closed"] = "video_closed"
    reason: str


ServerMessage: TypeAlias = Annotated[
    Hello | StatusMessage | ErrorMessage | Ack | Pong | WebrtcOffer | VideoNone | VideoClosed,
    Field(discriminator="type"),
]
SERVER_MESSAGE: TypeAdapter[ServerMessage] = TypeAdapter(ServerMessage)


def dump_json(message: BaseModel) -> str:
    """A message as sent: compact JSON, optional fields that were not set left out."""
    return message.model_dump_json(exclude_unset=True)


# ---- REST bodies and replies (docs/rest.md) -----------------------------------------------------
# The REST bodies take the socket's field types: the same strictness on every door.
class ScaleBody(Model):
    scale: FiniteNumber = Field(
        ..., ge=MIN_SCALE, le=MAX_SCALE, description="motion scale (1.0 = 1:1)"
    )


class EstopBody(Model):
    reason: ReasonText = "e-stop from the REST API"


class ConfirmBody(Model):
    confirm: StrictBool = Field(
        False, description="true: the operator checked that the robot's surroundings are clear"
    )


class SimResetBody(Model):
    seed: int | None = Field(
        None,
        ge=0,
        le=SEED_MAX,
        strict=True,
        description="where the task's objects start (the same seed, the same start); "
        "absent: the next seed",
    )


class StateReply(Model):
    state: TeleopStateName
    scale: float
    reason: str


class StartBody(Model):
    task: TaskText = Field(
        ..., description="what the demonstration shows, e.g. 'put the cube in the bowl'"
    )
    seed: int | None = Field(
        None,
        ge=0,
        le=SEED_MAX,
        strict=True,
        description="reset the simulation to this seed's start first (pauses teleop); "
        "absent: record from the scene as it is",
    )


class StopBody(Model):
    keep: StrictBool = Field(True, description="false discards the episode (nothing is written)")


class LayerBody(Model):
    """A dashboard Show checkbox's value."""

    visible: StrictBool


class Percentiles(Model):
    """One measured quantity over its newest samples (at most its ring's size) [ms]."""

    n: int
    p50: float
    p90: float
    p99: float
    max: float


class StagesTelemetry(Model):
    """A commanded frame's way, stage by stage (server/telemetry.py `STAGES`)."""

    loop: Percentiles  # the socket read → the event loop hands it to the socket's handler
    decode: Percentiles  # → decoded and validated
    post: Percentiles  # → written to the core's slot
    wake: Percentiles  # → the control thread starts on it
    retarget: Percentiles  # → arm and finger targets
    ik: Percentiles  # → joint targets
    command: Percentiles  # → handed to the robot


MissStage: TypeAlias = Literal["wake", "retarget", "ik", "command", "step", "publish"]


class MissedDeadline(Model):
    """A control tick that came more than 1.5 periods after the one before."""

    t_ms: float  # the late tick's time (the server's monotonic clock) [ms]
    gap_ms: float  # how long after the tick before it [ms]
    # The part of that gap that took longest: `wake` (the control thread woke late: the OS or
    # the host), or a part of the tick before (`retarget`, `ik`, `command`, `step`, `publish`).
    stage: MissStage
    stage_ms: float  # how long it took [ms]


class ControlTelemetry(Model):
    ticks: int
    deadline_misses: int
    ik_failures: int
    wrist_jumps: int = 0
    frames_commanded: int
    period_ms: Percentiles  # control period
    work_ms: Percentiles  # work per tick
    estop_ms: Percentiles  # e-stop request → the robot's halt returned
    recent_misses: list[MissedDeadline] = []  # the newest missed deadlines (at most 32)


class TelemetryReply(Model):
    """GET /api/telemetry: percentiles of the pipeline, of each stage and of the control loop."""

    pipeline_ms: Percentiles
    stages_ms: StagesTelemetry
    control: ControlTelemetry


class RecordingDetail(RecordingStatus):
    """GET /api/recording: the status's `recording` plus the dataset."""

    dataset: str  # its folder
    fps: int
    cameras: list[str]  # recorded with every episode
    episodes: int
    total_frames: int
    dataset_error: str | None  # the dataset cannot take episodes of this setup: why


class EpisodeList(Model):
    """GET /api/episodes."""

    dataset: str
    fps: int
    episodes: list[EpisodeInfo]
    dataset_error: str | None


class EpisodeDetail(EpisodeInfo):
    """GET /api/episodes/{index}: the episode, its rows of the dataset and its files."""

    dataset_from_index: int
    dataset_to_index: int  # exclusive
    files: dict[str, str]  # "data" and each video key → path inside the dataset folder


# ---- JSON Schema --------------------------------------------------------------------------------
class _Schema(GenerateJsonSchema):
    """No per-field titles: the TypeScript generator would make a named type of each."""

    def field_title_should_be_set(self, schema: Any) -> bool:
        return False


class _All(BaseModel):
    """Every definition the page uses, so one schema (one generated file) holds them all."""

    client_message: ClientMessage
    server_message: ServerMessage
    status: Status
    scale_body: ScaleBody
    estop_body: EstopBody
    confirm_body: ConfirmBody
    state_reply: StateReply
    start_body: StartBody
    stop_body: StopBody
    recording_stopped: RecordingStopped
    telemetry_reply: TelemetryReply
    recording_detail: RecordingDetail
    episode_list: EpisodeList
    episode_detail: EpisodeDetail


def json_schema() -> dict[str, Any]:
    """The JSON Schema of every message (webxr_client/messages.schema.json)."""
    schema = _All.model_json_schema(schema_generator=_Schema)
    defs: dict[str, Any] = schema.pop("$defs")
    props = schema["properties"]
    # Name the unions (the generator names a definition by its key).
    defs["ClientMessage"] = props["client_message"]
    defs["ServerMessage"] = props["server_message"]
    for d in defs.values():  # a message's `type` is always there, though it has a default
        if "const" in d.get("properties", {}).get("type", {}):
            d["properties"]["type"].pop("default", None)
            required = d.setdefault("required", [])
            if "type" not in required:
                required.insert(0, "type")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "xrteach messages",
        "description": "Generated by `python -m server.messages --schema` (docs/protocol.md).",
        "$defs": dict(sorted(defs.items())),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--schema", action="store_true", help="print the JSON Schema")
    args = parser.parse_args(argv)
    if not args.schema:
        parser.print_help()
        return 2
    sys.stdout.write(json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
