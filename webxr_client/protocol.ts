/**
 * Wire protocol v1, client side: the 1572-byte binary hand frame and the JSON messages.
 *
 * `LAYOUT` mirrors `server/protocol.py` LAYOUT (one table of offsets); the encoder writes into one
 * preallocated buffer so the XR frame loop allocates nothing per frame. Tested byte for byte against
 * the shared vectors in tests/data/hand_frames.json.
 */

export const PROTOCOL_VERSION = 1;
export const MAGIC = "XRH1";
export const FRAME_BYTES = 1572;
export const NUM_HAND_JOINTS = 25;
export const POSE_FLOATS = 7;
export const CONTROLLER_FLOATS = 15;
export const HEADER_BYTES = 24;

export const FLAG_LEFT_HAND = 1 << 0;
export const FLAG_RIGHT_HAND = 1 << 1;
export const FLAG_HEAD = 1 << 2;
export const FLAG_LEFT_CONTROLLER = 1 << 3;
export const FLAG_RIGHT_CONTROLLER = 1 << 4;

export type Section = "head" | "left_hand" | "right_hand" | "left_controller" | "right_controller";
export type Side = "left" | "right";

/** Section name → [byte offset, number of float32 values, flag bit]. */
export const LAYOUT: Readonly<Record<Section, readonly [number, number, number]>> = {
  head: [24, POSE_FLOATS, FLAG_HEAD],
  left_hand: [52, NUM_HAND_JOINTS * POSE_FLOATS, FLAG_LEFT_HAND],
  right_hand: [752, NUM_HAND_JOINTS * POSE_FLOATS, FLAG_RIGHT_HAND],
  left_controller: [1452, CONTROLLER_FLOATS, FLAG_LEFT_CONTROLLER],
  right_controller: [1512, CONTROLLER_FLOATS, FLAG_RIGHT_CONTROLLER],
};

/** WebXR Hand Input joint order (also the wire order). */
export const HAND_JOINTS: readonly XRHandJoint[] = [
  "wrist",
  "thumb-metacarpal",
  "thumb-phalanx-proximal",
  "thumb-phalanx-distal",
  "thumb-tip",
  "index-finger-metacarpal",
  "index-finger-phalanx-proximal",
  "index-finger-phalanx-intermediate",
  "index-finger-phalanx-distal",
  "index-finger-tip",
  "middle-finger-metacarpal",
  "middle-finger-phalanx-proximal",
  "middle-finger-phalanx-intermediate",
  "middle-finger-phalanx-distal",
  "middle-finger-tip",
  "ring-finger-metacarpal",
  "ring-finger-phalanx-proximal",
  "ring-finger-phalanx-intermediate",
  "ring-finger-phalanx-distal",
  "ring-finger-tip",
  "pinky-finger-metacarpal",
  "pinky-finger-phalanx-proximal",
  "pinky-finger-phalanx-intermediate",
  "pinky-finger-phalanx-distal",
  "pinky-finger-tip",
];

export const JOINT = {
  wrist: 0,
  thumbTip: 4,
  indexTip: 9,
  middleTip: 14,
  ringTip: 19,
  pinkyTip: 24,
  indexMetacarpal: 5,
  middleMetacarpal: 10,
  pinkyMetacarpal: 20,
} as const;

export function handSection(side: Side): Section {
  return side === "left" ? "left_hand" : "right_hand";
}

export function controllerSection(side: Side): Section {
  return side === "left" ? "left_controller" : "right_controller";
}

/**
 * Write a rigid 4×4 column-major matrix (as `XRFrame.fillPoses` gives) as a wire pose
 * `px py pz qx qy qz qw` into `out` at `at`. Quaternion from the rotation part (Shepperd's method),
 * normalised, with qw ≥ 0 so equal rotations give equal bytes.
 */
export function matrixToPose(m: ArrayLike<number>, mOffset: number, out: Float32Array | number[], at: number): void {
  const m00 = m[mOffset + 0]!, m10 = m[mOffset + 1]!, m20 = m[mOffset + 2]!;
  const m01 = m[mOffset + 4]!, m11 = m[mOffset + 5]!, m21 = m[mOffset + 6]!;
  const m02 = m[mOffset + 8]!, m12 = m[mOffset + 9]!, m22 = m[mOffset + 10]!;
  let qx: number, qy: number, qz: number, qw: number;
  const trace = m00 + m11 + m22;
  if (trace > 0) {
    const s = 0.5 / Math.sqrt(trace + 1.0);
    qw = 0.25 / s;
    qx = (m21 - m12) * s;
    qy = (m02 - m20) * s;
    qz = (m10 - m01) * s;
  } else if (m00 > m11 && m00 > m22) {
    const s = 2.0 * Math.sqrt(1.0 + m00 - m11 - m22);
    qw = (m21 - m12) / s;
    qx = 0.25 * s;
    qy = (m01 + m10) / s;
    qz = (m02 + m20) / s;
  } else if (m11 > m22) {
    const s = 2.0 * Math.sqrt(1.0 + m11 - m00 - m22);
    qw = (m02 - m20) / s;
    qx = (m01 + m10) / s;
    qy = 0.25 * s;
    qz = (m12 + m21) / s;
  } else {
    const s = 2.0 * Math.sqrt(1.0 + m22 - m00 - m11);
    qw = (m10 - m01) / s;
    qx = (m02 + m20) / s;
    qy = (m12 + m21) / s;
    qz = 0.25 * s;
  }
  let n = Math.hypot(qx, qy, qz, qw);
  if (!(n > 0)) n = 1;
  if (qw < 0) n = -n;
  out[at + 0] = m[mOffset + 12]!;
  out[at + 1] = m[mOffset + 13]!;
  out[at + 2] = m[mOffset + 14]!;
  out[at + 3] = qx / n;
  out[at + 4] = qy / n;
  out[at + 5] = qz / n;
  out[at + 6] = qw / n;
}

/**
 * One preallocated frame. Per XR frame: `begin(seq, tMs)`, then `set*` for each tracked section,
 * then send `buffer`. A section not set stays zero-filled with its valid bit 0.
 */
export class FrameEncoder {
  readonly buffer = new ArrayBuffer(FRAME_BYTES);
  private readonly view = new DataView(this.buffer);
  private readonly bytes = new Uint8Array(this.buffer);
  private readonly scratch = new Float32Array(NUM_HAND_JOINTS * POSE_FLOATS);
  private flags = 0;

  /** Start a frame: header written, every section zeroed and invalid. */
  begin(seq: number, tMs: number): void {
    this.bytes.fill(0);
    for (let i = 0; i < 4; i++) this.bytes[i] = MAGIC.charCodeAt(i);
    this.view.setUint32(4, seq >>> 0, true);
    this.view.setFloat64(8, tMs, true);
    this.flags = 0;
    this.view.setUint32(16, 0, true);
    this.view.setUint32(20, 0, true);
  }

  /** Write `values` (wire order, exactly the section's length) and mark the section valid. */
  setSection(section: Section, values: ArrayLike<number>, valuesOffset = 0): void {
    const [offset, count, bit] = LAYOUT[section];
    if (values.length - valuesOffset < count) {
      throw new RangeError(`${section} needs ${count} values, got ${values.length - valuesOffset}`);
    }
    for (let i = 0; i < count; i++) this.view.setFloat32(offset + 4 * i, values[valuesOffset + i]!, true);
    this.markValid(bit);
  }

  /** Head pose: position + orientation (xyzw) as WebXR gives them. */
  setHead(p: DOMPointReadOnly | { x: number; y: number; z: number }, q: { x: number; y: number; z: number; w: number }): void {
    const [offset, , bit] = LAYOUT.head;
    const v = this.view;
    v.setFloat32(offset, p.x, true);
    v.setFloat32(offset + 4, p.y, true);
    v.setFloat32(offset + 8, p.z, true);
    v.setFloat32(offset + 12, q.x, true);
    v.setFloat32(offset + 16, q.y, true);
    v.setFloat32(offset + 20, q.z, true);
    v.setFloat32(offset + 24, q.w, true);
    this.markValid(bit);
  }

  /** 25 joints from `fillPoses` output (25 column-major 4×4 matrices, 400 floats). */
  setHandFromMatrices(side: Side, matrices: ArrayLike<number>): void {
    for (let j = 0; j < NUM_HAND_JOINTS; j++) matrixToPose(matrices, 16 * j, this.scratch, POSE_FLOATS * j);
    this.setSection(handSection(side), this.scratch);
  }

  /** Controller: grip pose matrix (column-major 4×4) and the 8 button/axis values. */
  setControllerFromMatrix(side: Side, grip: ArrayLike<number>, buttons: ArrayLike<number>): void {
    matrixToPose(grip, 0, this.scratch, 0);
    for (let i = 0; i < CONTROLLER_FLOATS - POSE_FLOATS; i++) this.scratch[POSE_FLOATS + i] = buttons[i] ?? 0;
    this.setSection(controllerSection(side), this.scratch);
  }

  get currentFlags(): number {
    return this.flags;
  }

  private markValid(bit: number): void {
    this.flags |= bit;
    this.view.setUint32(16, this.flags, true);
  }
}

// ---- JSON messages -------------------------------------------------------------------------------

// The JSON messages are defined once, by the pydantic models of server/messages.py; their
// TypeScript types are generated into messages.gen.ts (`make messages`, docs/protocol.md).
import { SERVER_MESSAGE_TYPES, type Hello, type ServerMessage, type SideInput, type Status } from "./messages.gen";

export type { ClientMessage, ServerMessage, StatusMessage, VideoStatsCamera, WebrtcOffer } from "./messages.gen";
export { CLIENT_MESSAGE_TYPES, SERVER_MESSAGE_TYPES } from "./messages.gen";

export type TeleopState = Status["teleop"]["state"];

/** operator: this socket holds the lease; viewer: another one does; none: the lease is free
 * (the first tracked hand frame takes it). */
export type Role = Hello["role"];

/** `status.teleop.inputs[side]`: what drives one operator side (server/inputs.py). */
export type SideInputStatus = SideInput;

/** The fields of `GET /api/status` and of every `status` message. */
export type ServerStatus = Status;

/** Rejection codes of the binary frame (docs/protocol.md); an `error` with one means frames are refused. */
export const FRAME_REJECTION_CODES: ReadonlySet<string> = new Set([
  "bad_size",
  "bad_magic",
  "bad_flags",
  "non_finite",
  "out_of_range",
  "bad_quaternion",
  "stale_seq",
  "not_operator",
]);

const SERVER_TYPES: ReadonlySet<string> = new Set(SERVER_MESSAGE_TYPES);

/** Parse a text message from the server; null for anything that is not a JSON object with a type
 * this client knows (a client ignores message types it does not know, docs/protocol.md). */
export function parseServerMessage(text: string): ServerMessage | null {
  let value: unknown;
  try {
    value = JSON.parse(text);
  } catch {
    return null;
  }
  if (typeof value !== "object" || value === null) return null;
  const type = (value as { type?: unknown }).type;
  if (typeof type !== "string" || !SERVER_TYPES.has(type)) return null;
  return value as ServerMessage;
}
