/**
 * What the page knows about the session: connection, the server's status, errors, local rates.
 * Pure data + reducers, shared by the DOM overlay, the in-XR HUD and `window.xrteach`.
 */

import {
  FRAME_REJECTION_CODES,
  type Role,
  type ServerMessage,
  type ServerStatus,
  type Side,
  type SideInputStatus,
  type TeleopState,
} from "./protocol";

/** The Precision toggle's scale until the server's status says its `--precision-scale`. */
export const PRECISION_SCALE = 0.3;

export type ConnectionState = "connecting" | "open" | "closed";
export type HandLook = "engaged" | "idle" | "rejected" | "estopped";

/** How long after a frame-rejection error the hands stay red [ms]. */
export const REJECTION_SHOW_MS = 1500;
/** A status older than this means the server stopped talking [ms]. */
export const STATUS_STALE_MS = 1500;

export interface ClientState {
  connection: ConnectionState;
  /** Reconnect attempts since the last successful open. */
  reconnects: number;
  role: Role | null;
  setup: string | null;
  teleop: TeleopState | "unknown";
  /** Why the session is in its state (status `teleop.reason`), e.g. "input stale: …". */
  reason: string;
  scale: number;
  precisionScale: number;
  /** What drives each operator side, as the server sees it (hand / controller, clutch, limit). */
  inputs: Partial<Record<Side, SideInputStatus>> | null;
  /** Haptic pulses played so far (the last 20, oldest first), for tests and the console. */
  hapticPulses: { side: Side; reason: string; atMs: number }[];
  /** The last action a controller button took (the HUD confirms it for a moment). */
  controllerAction: { text: string; atMs: number } | null;
  serverRateHz: number;
  framesAccepted: number;
  framesRejected: number;
  latencyP50: number;
  latencyP99: number;
  recording: boolean;
  recordingFrames: number;
  episodeIndex: number | null;
  lastError: { code: string; message: string; atMs: number } | null;
  lastRejectionMs: number;
  lastStatusMs: number;
  /** Frames sent / dropped (socket busy) by this page. */
  framesSent: number;
  framesDropped: number;
  sendRateHz: number;
  /** Longest gap between two XR frames in the last full second [ms]. */
  frameGapMaxMs: number;
  /** Valid-section flags of the last frame sent (bit0 left hand … bit4 right controller). */
  lastFlags: number;
  /** The robot twin's display mode (twin.ts): life-size, miniature or hidden. */
  twinMode: "life" | "mini" | "hidden";
  /** Longest time spent in our own frame callback in the last full second [ms]. */
  frameWorkMaxMs: number;
  /** The camera feeds in one line (video.ts): fps and capture→display p50/p95 per camera. */
  videoLine: string;
  /** XR session facts. */
  xr: { active: boolean; mode: string | null; handTracking: boolean | null; referenceSpace: string | null };
  message: string | null;
  /** What the robot's fault is (status robot.health), null while it is fine. */
  robotFault: string | null;
  homing: boolean;
  /** The setup's task (status robot.task): its instruction and whether its check passed. */
  task: { language: string; success: boolean; step: number; successStep: number } | null;
}

export function initialState(): ClientState {
  return {
    connection: "connecting",
    reconnects: 0,
    role: null,
    setup: null,
    teleop: "unknown",
    reason: "",
    scale: 1.0,
    precisionScale: PRECISION_SCALE,
    inputs: null,
    hapticPulses: [],
    controllerAction: null,
    serverRateHz: 0,
    framesAccepted: 0,
    framesRejected: 0,
    latencyP50: 0,
    latencyP99: 0,
    recording: false,
    recordingFrames: 0,
    episodeIndex: null,
    lastError: null,
    lastRejectionMs: -Infinity,
    lastStatusMs: -Infinity,
    framesSent: 0,
    framesDropped: 0,
    sendRateHz: 0,
    frameGapMaxMs: 0,
    lastFlags: 0,
    twinMode: "life",
    frameWorkMaxMs: 0,
    videoLine: "",
    xr: { active: false, mode: null, handTracking: null, referenceSpace: null },
    message: null,
    robotFault: null,
    homing: false,
    task: null,
  };
}

function applyStatus(s: ClientState, st: ServerStatus, nowMs: number): void {
  s.teleop = st.teleop?.state ?? s.teleop;
  s.reason = st.teleop?.reason ?? s.reason;
  s.scale = st.teleop?.scale ?? s.scale;
  s.precisionScale = st.teleop?.precision_scale ?? s.precisionScale;
  s.inputs = st.teleop?.inputs ?? null;
  s.serverRateHz = st.input?.rate_hz ?? 0;
  s.framesAccepted = st.input?.frames_accepted ?? 0;
  s.framesRejected = st.input?.frames_rejected ?? 0;
  s.latencyP50 = st.latency_ms?.pipeline_p50 ?? 0;
  s.latencyP99 = st.latency_ms?.pipeline_p99 ?? 0;
  s.recording = st.recording?.active ?? false;
  s.recordingFrames = st.recording?.frames ?? 0;
  s.episodeIndex = st.recording?.episode_index ?? null;
  s.setup = st.robot?.setup ?? s.setup;
  const health = st.robot?.health;
  s.robotFault = health && !health.ok ? (health.fault_text ?? health.last_error ?? "robot not connected") : null;
  s.homing = st.robot?.homing ?? false;
  const task = st.robot?.task;
  s.task = task
    ? { language: task.language || task.name, success: task.success, step: task.step, successStep: task.success_step }
    : null;
  s.lastStatusMs = nowMs;
}

/** Fold one server message into the state. */
export function applyMessage(s: ClientState, msg: ServerMessage, nowMs: number): void {
  switch (msg.type) {
    case "hello":
      s.role = msg.role;
      s.setup = msg.setup;
      break;
    case "status":
      applyStatus(s, msg, nowMs);
      if (msg.role) s.role = msg.role;
      break;
    case "ack":
      if (msg.state) s.teleop = msg.state;
      break;
    case "error":
      s.lastError = { code: msg.code, message: msg.message, atMs: nowMs };
      if (FRAME_REJECTION_CODES.has(msg.code)) s.lastRejectionMs = nowMs;
      break;
    default:
      break;
  }
}

export function connectionChanged(s: ClientState, connection: ConnectionState): void {
  if (connection === "open") {
    s.reconnects = 0;
  } else if (connection === "closed" && s.connection !== "closed") {
    s.role = null;
    s.teleop = "unknown";
  }
  if (connection === "connecting" && s.connection === "closed") s.reconnects += 1;
  s.connection = connection;
}

/** Hand sphere colour: red while the server rejects frames, then by teleop state. */
export function handLook(s: ClientState, nowMs: number): HandLook {
  if (nowMs - s.lastRejectionMs < REJECTION_SHOW_MS) return "rejected";
  if (s.teleop === "engaged") return "engaged";
  if (s.teleop === "estopped") return "estopped";
  return "idle";
}

/** The task line of the HUD (and the page): empty when the setup has no task. */
export function taskText(s: ClientState): string {
  if (!s.task) return "";
  const what = s.task.success ? `SUCCESS at step ${s.task.successStep}` : `in progress, step ${s.task.step}`;
  return `task: ${what} (${s.task.language})`;
}

/** How long a refused engage (`no_input`) keeps the stale-input notice up [ms]. */
export const NO_INPUT_SHOW_MS = 10000;
/** The server's pause reason when no tracked frame came within its `--stale-after-ms`. */
export const STALE_REASON = "input stale";

/**
 * Why the robot stopped or would not engage when input went stale (the server paused, or refused
 * an engage with `no_input`), with this page's measured frame rate and the flag that tunes the
 * limit: a slow desktop (software rendering, a few XR frames a second) trips it. Null otherwise.
 */
export function staleNotice(s: ClientState, nowMs: number): string | null {
  let what: string;
  if (s.teleop === "paused" && s.reason.startsWith(STALE_REASON)) {
    what = `Paused: ${s.reason}.`;
  } else if (s.lastError?.code === "no_input" && nowMs - s.lastError.atMs < NO_INPUT_SHOW_MS && s.teleop !== "engaged") {
    what = "Engage refused: no fresh tracked input.";
  } else {
    return null;
  }
  const rate = s.sendRateHz > 0 ? `${s.sendRateHz.toFixed(1)} frames/s` : "no frames yet";
  const gap = s.frameGapMaxMs > 0 ? `, gaps up to ${s.frameGapMaxMs.toFixed(0)} ms` : "";
  return (
    `${what} This page renders ${rate}${gap}. If that is slower than the server's limit, ` +
    "start the server with a longer one, e.g. --stale-after-ms 1000 (or XRTEACH_STALE_AFTER_MS=1000), then engage again."
  );
}

/** One line for humans: what the connection is doing. */
export function connectionText(s: ClientState, nowMs: number): string {
  switch (s.connection) {
    case "open":
      if (nowMs - s.lastStatusMs > STATUS_STALE_MS && s.lastStatusMs > -Infinity) return "connected, server silent";
      return s.role === "viewer" ? "connected (viewer: another operator is active)" : "connected";
    case "connecting":
      return s.reconnects > 0 ? `server unreachable, reconnecting (try ${s.reconnects})` : "connecting…";
    case "closed":
      return "server unreachable, retrying";
  }
}
