/* Generated from server/messages.py by `make messages` (webxr_client/gen_messages.mjs,
 * json-schema-to-typescript). Do not edit: change the pydantic models and regenerate. */

/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ClientMessage".
 */
export type ClientMessage =
  | Engage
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
  | VideoStats;
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ServerMessage".
 */
export type ServerMessage =
  Hello | StatusMessage | ErrorMessage | Ack | Pong | WebrtcOffer | VideoNone | VideoClosed;

/**
 * A request was carried out.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Ack".
 */
export interface Ack {
  type: "ack";
  request: string;
  state: "idle" | "engaged" | "paused" | "estopped";
  recording?: RecordingStatus | RecordingStopped | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RecordingStatus".
 */
export interface RecordingStatus {
  active: boolean;
  episode_index: number | null;
  frames: number;
  task: string | null;
  duration_s: number;
  dropped: number;
  error: string | null;
}
/**
 * What POST /api/recording/stop (and the socket's record_stop) did.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RecordingStopped".
 */
export interface RecordingStopped {
  kept: boolean;
  episode: EpisodeInfo | null;
  frames: number;
  dropped: number;
  commit_s?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "EpisodeInfo".
 */
export interface EpisodeInfo {
  index: number;
  task: string;
  length: number;
  duration_s: number;
  cameras: string[];
  success: boolean | null;
  seed?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "CameraLatency".
 */
export interface CameraLatency {
  p50: number | null;
  p95: number | null;
}
/**
 * idle/paused → engaged (needs a tracked hand or controller in the last 150 ms).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Engage".
 */
export interface Engage {
  type: "engage";
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Pause".
 */
export interface Pause {
  type: "pause";
}
/**
 * The motion scale (1.0 = hand motion 1:1; 0.3 = precision).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Scale".
 */
export interface Scale {
  type: "scale";
  scale: number;
}
/**
 * Any client, any state → estopped; the robot holds.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Estop".
 */
export interface Estop {
  type: "estop";
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "EstopClear".
 */
export interface EstopClear {
  type: "estop_clear";
}
/**
 * This client becomes the operator; the previous one a viewer; engaged → paused.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "TakeOver".
 */
export interface TakeOver {
  type: "take_over";
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RobotHome".
 */
export interface RobotHome {
  type: "robot_home";
  confirm: true;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RobotRecover".
 */
export interface RobotRecover {
  type: "robot_recover";
  confirm: true;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RecordStart".
 */
export interface RecordStart {
  type: "record_start";
  task: string;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RecordStop".
 */
export interface RecordStop {
  type: "record_stop";
  keep?: boolean;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Ping".
 */
export interface Ping {
  type: "ping";
  t_ms?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoRequest".
 */
export interface VideoRequest {
  type: "video_request";
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "WebrtcAnswer".
 */
export interface WebrtcAnswer {
  type: "webrtc_answer";
  sdp: string;
}
/**
 * Once a second per watching page: also the heartbeat of its peer (never refused).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoStats".
 */
export interface VideoStats {
  type: "video_stats";
  cameras?: {
    [k: string]: VideoStatsCamera | undefined;
  } | null;
}
/**
 * What the page measures for one camera (fields it cannot measure are left out).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoStatsCamera".
 */
export interface VideoStatsCamera {
  fps?: number | null;
  frames?: number | null;
  latency_p50_ms?: number | null;
  latency_p95_ms?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ConfirmBody".
 */
export interface ConfirmBody {
  /**
   * true: the operator checked that the robot's surroundings are clear
   */
  confirm?: boolean;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ControlStatus".
 */
export interface ControlStatus {
  rate_hz: number;
  ik_failures: number;
  wrist_jumps?: number;
  deadline_misses: number;
  last_error: string | null;
  core?: CoreInfo | null;
}
/**
 * Where the control core runs (docs/architecture.md).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "CoreInfo".
 */
export interface CoreInfo {
  mode: "process" | "thread";
  alive: boolean;
  pid?: number | null;
  scheduling?: string | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ControlTelemetry".
 */
export interface ControlTelemetry {
  ticks: number;
  deadline_misses: number;
  ik_failures: number;
  wrist_jumps?: number;
  frames_commanded: number;
  period_ms: Percentiles;
  work_ms: Percentiles;
  estop_ms: Percentiles;
  recent_misses?: MissedDeadline[];
}
/**
 * One measured quantity over its newest samples (at most its ring's size) [ms].
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Percentiles".
 */
export interface Percentiles {
  n: number;
  p50: number;
  p90: number;
  p99: number;
  max: number;
}
/**
 * A control tick that came more than 1.5 periods after the one before.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "MissedDeadline".
 */
export interface MissedDeadline {
  t_ms: number;
  gap_ms: number;
  stage: "wake" | "retarget" | "ik" | "command" | "step" | "publish";
  stage_ms: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "DashboardInfo".
 */
export interface DashboardInfo {
  url: string | null;
  refused: number;
  clients: number;
  updates: number;
  update_ms_p50: number;
  update_ms_p99: number;
}
/**
 * GET /api/episodes/{index}: the episode, its rows of the dataset and its files.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "EpisodeDetail".
 */
export interface EpisodeDetail {
  index: number;
  task: string;
  length: number;
  duration_s: number;
  cameras: string[];
  success: boolean | null;
  seed?: number | null;
  dataset_from_index: number;
  dataset_to_index: number;
  files: {
    [k: string]: string | undefined;
  };
}
/**
 * GET /api/episodes.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "EpisodeList".
 */
export interface EpisodeList {
  dataset: string;
  fps: number;
  episodes: EpisodeInfo[];
  dataset_error: string | null;
}
/**
 * A rejected frame (at most one per code per second) or request.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ErrorMessage".
 */
export interface ErrorMessage {
  type: "error";
  code: string;
  message: string;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "EstopBody".
 */
export interface EstopBody {
  reason?: string;
}
/**
 * The backend's health (docs/real-robots.md).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Health".
 */
export interface Health {
  ok: boolean;
  connected: boolean;
  fault: boolean;
  fault_code: number | string | null;
  fault_text: string | null;
  faults: number;
  last_error: string | null;
  command_latency_ms: number | null;
}
/**
 * Once after connect.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Hello".
 */
export interface Hello {
  type: "hello";
  protocol: number;
  role: "operator" | "viewer" | "none";
  setup: string;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "InputStatus".
 */
export interface InputStatus {
  frames_accepted: number;
  frames_rejected: number;
  frames_skipped: number;
  rejected_by_code: {
    [k: string]: number | undefined;
  };
  rate_hz: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "LatencyStatus".
 */
export interface LatencyStatus {
  pipeline_p50: number;
  pipeline_p99: number;
  ik_p50: number;
  ik_p99: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "OfferCamera".
 */
export interface OfferCamera {
  name: string;
  mid: string;
  width: number;
  height: number;
  kind: string;
  layout?: "mono" | "side_by_side";
  baseline_m?: number | null;
  hfov_deg?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Pong".
 */
export interface Pong {
  type: "pong";
  t_ms: number | null;
  server_ns: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Pose".
 */
export interface Pose {
  position: number[];
  wxyz: number[];
}
/**
 * GET /api/recording: the status's `recording` plus the dataset.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RecordingDetail".
 */
export interface RecordingDetail {
  active: boolean;
  episode_index: number | null;
  frames: number;
  task: string | null;
  duration_s: number;
  dropped: number;
  error: string | null;
  dataset: string;
  fps: number;
  cameras: string[];
  episodes: number;
  total_frames: number;
  dataset_error: string | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "RobotStatus".
 */
export interface RobotStatus {
  setup: string;
  backend: string;
  simulated: boolean;
  health: Health;
  homing: boolean;
  joint_names: string[];
  q: number[];
  end_effectors: {
    [k: string]: Pose | undefined;
  };
  grippers: {
    [k: string]: number | undefined;
  };
  fingertips?: {
    [k: string]:
      | {
          [k: string]: number[] | undefined;
        }
      | undefined;
  } | null;
  sim_time: number;
  robot_time_s: number;
  workspace: Workspace;
  task?: TaskStatus | null;
  targets?: {
    [k: string]: Target | undefined;
  } | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Workspace".
 */
export interface Workspace {
  min: number[];
  max: number[];
}
/**
 * The setup's task and its success check (HUD, dashboard): LIBERO's and our scenes'.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "TaskStatus".
 */
export interface TaskStatus {
  name: string;
  language: string;
  episode: number;
  seed?: number;
  step: number;
  success: boolean;
  success_step: number;
  objects: {
    [k: string]: number[] | undefined;
  };
  object_wxyz?: {
    [k: string]: number[] | undefined;
  };
  touching?: {
    [k: string]: string[] | undefined;
  };
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Target".
 */
export interface Target {
  position: number[];
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ScaleBody".
 */
export interface ScaleBody {
  /**
   * motion scale (1.0 = 1:1)
   */
  scale: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "ServerInfo".
 */
export interface ServerInfo {
  uptime_s: number;
  scheme: string;
  event_loop?: string;
  status_builds?: number;
}
/**
 * 10 times a second: the fields of GET /api/status and this socket's role.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StatusMessage".
 */
export interface StatusMessage {
  protocol: number;
  robot: RobotStatus;
  teleop: TeleopStatus;
  input: InputStatus;
  latency_ms: LatencyStatus;
  recording: RecordingStatus;
  control: ControlStatus;
  server: ServerInfo;
  dashboard: DashboardInfo | null;
  video: VideoStatus;
  type: "status";
  role: "operator" | "viewer" | "none";
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "TeleopStatus".
 */
export interface TeleopStatus {
  state: "idle" | "engaged" | "paused" | "estopped";
  scale: number;
  operator_connected: boolean;
  reason: string;
  precision_scale: number;
  inputs: {
    [k: string]: SideInput | undefined;
  };
}
/**
 * What drives one operator side (server/inputs.py).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "SideInput".
 */
export interface SideInput {
  source: ("hand" | "controller") | null;
  clutch: boolean;
  grip: number | null;
  trigger: number | null;
  at_limit: boolean;
  limit_events: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoStatus".
 */
export interface VideoStatus {
  cameras: {
    [k: string]: VideoCamera | undefined;
  };
  viewers: number;
  codec: string;
  viewer_codecs: (string | null)[];
  reaped: number;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoCamera".
 */
export interface VideoCamera {
  kind: string;
  size: number[];
  state: "ok" | "idle" | "starting" | "no_signal";
  fps: number;
  frames: number;
  error: string | null;
  viewers: number;
  displayed_fps?: number[] | null;
  latency_ms?: CameraLatency | null;
  stereo?: StereoInfo | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StereoInfo".
 */
export interface StereoInfo {
  baseline_m: number;
  hfov_deg: number;
}
/**
 * The offer: one send-only video transceiver per camera; `mid` maps a track to a camera.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "WebrtcOffer".
 */
export interface WebrtcOffer {
  type: "webrtc_offer";
  sdp: string;
  cameras: OfferCamera[];
  ice_servers: string[];
  server_ms: number;
}
/**
 * Instead of an offer: this server streams no cameras.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoNone".
 */
export interface VideoNone {
  type: "video_none";
  message: string;
}
/**
 * The server closed this socket's peer; send video_request to start again.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "VideoClosed".
 */
export interface VideoClosed {
  type: "video_closed";
  reason: string;
}
/**
 * A commanded frame's way, stage by stage (server/telemetry.py `STAGES`).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StagesTelemetry".
 */
export interface StagesTelemetry {
  loop: Percentiles;
  decode: Percentiles;
  post: Percentiles;
  wake: Percentiles;
  retarget: Percentiles;
  ik: Percentiles;
  command: Percentiles;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StartBody".
 */
export interface StartBody {
  /**
   * what the demonstration shows, e.g. 'put the cube in the bowl'
   */
  task: string;
  /**
   * reset the simulation to this seed's start first (pauses teleop); absent: record from the scene as it is
   */
  seed?: number | null;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StateReply".
 */
export interface StateReply {
  state: "idle" | "engaged" | "paused" | "estopped";
  scale: number;
  reason: string;
}
/**
 * Live state of robot, session, input, latency and recording (docs/rest.md).
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "Status".
 */
export interface Status {
  protocol: number;
  robot: RobotStatus;
  teleop: TeleopStatus;
  input: InputStatus;
  latency_ms: LatencyStatus;
  recording: RecordingStatus;
  control: ControlStatus;
  server: ServerInfo;
  dashboard: DashboardInfo | null;
  video: VideoStatus;
}
/**
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "StopBody".
 */
export interface StopBody {
  /**
   * false discards the episode (nothing is written)
   */
  keep?: boolean;
}
/**
 * GET /api/telemetry: percentiles of the pipeline, of each stage and of the control loop.
 *
 * This interface was referenced by `Messages`'s JSON-Schema
 * via the `definition` "TelemetryReply".
 */
export interface TelemetryReply {
  pipeline_ms: Percentiles;
  stages_ms: StagesTelemetry;
  control: ControlTelemetry;
}

/** Every `type` a client may send (server/messages.py ClientMessage). */
export const CLIENT_MESSAGE_TYPES = ["engage","estop","estop_clear","pause","ping","record_start","record_stop","robot_home","robot_recover","scale","take_over","video_request","video_stats","webrtc_answer"] as const;
/** Every `type` the server sends (server/messages.py ServerMessage). */
export const SERVER_MESSAGE_TYPES = ["ack","error","hello","pong","status","video_closed","video_none","webrtc_offer"] as const;
