/**
 * The twin's pose message from the server (magic `XRP1`), mirroring `server/twin/poses.py`; tested
 * against the shared vectors in tests/data/twin_poses.json. Poses are `px py pz qx qy qz qw` in the
 * MuJoCo world frame (+Z up); the conversion to WebXR happens once, in twin.ts (`ROBOT_TO_XR`).
 */

export const POSE_MAGIC = "XRP1";
export const POSE_HEADER_BYTES = 24;
export const TWIN_POSE_FLOATS = 7;
const POSE_BYTES = 4 * TWIN_POSE_FLOATS;

/** Byte offsets of the fixed header and of the sized sections (N bodies, M arms). */
export const POSE_LAYOUT = {
  magic: 0,
  seq: 4,
  tMs: 8,
  sceneId: 16,
  nBodies: 20,
  nArms: 22,
  targetMask: 23,
  bodies: POSE_HEADER_BYTES,
  targets: (n: number) => POSE_HEADER_BYTES + POSE_BYTES * n,
  limits: (n: number, m: number) => POSE_HEADER_BYTES + POSE_BYTES * (n + m),
  total: (n: number, m: number) => POSE_HEADER_BYTES + POSE_BYTES * (n + m) + n,
} as const;

export interface PoseMessage {
  seq: number;
  tMs: number;
  sceneId: number;
  nBodies: number;
  nArms: number;
  targetMask: number;
  /** 7 per body. */
  bodies: Float32Array;
  /** 7 per arm; an arm whose mask bit is 0 has zeros. */
  targets: Float32Array;
  /** 0 (far) … 255 (at a limit) per body. */
  limits: Uint8Array;
}

/** The 4-character kind of a server→client binary message ("" if shorter than 4 bytes). */
export function binaryKind(data: ArrayBuffer): string {
  if (data.byteLength < 4) return "";
  const b = new Uint8Array(data, 0, 4);
  return String.fromCharCode(b[0]!, b[1]!, b[2]!, b[3]!);
}

/** Decode an `XRP1` message (copies out of `data`); null when malformed. */
export function decodePoses(data: ArrayBuffer): PoseMessage | null {
  if (data.byteLength < POSE_HEADER_BYTES || binaryKind(data) !== POSE_MAGIC) return null;
  const v = new DataView(data);
  const n = v.getUint16(POSE_LAYOUT.nBodies, true);
  const m = v.getUint8(POSE_LAYOUT.nArms);
  if (data.byteLength !== POSE_LAYOUT.total(n, m)) return null;
  const bodies = new Float32Array(TWIN_POSE_FLOATS * n);
  for (let i = 0; i < bodies.length; i++) bodies[i] = v.getFloat32(POSE_LAYOUT.bodies + 4 * i, true);
  const targets = new Float32Array(TWIN_POSE_FLOATS * m);
  const t0 = POSE_LAYOUT.targets(n);
  for (let i = 0; i < targets.length; i++) targets[i] = v.getFloat32(t0 + 4 * i, true);
  return {
    seq: v.getUint32(POSE_LAYOUT.seq, true),
    tMs: v.getFloat64(POSE_LAYOUT.tMs, true),
    sceneId: v.getUint32(POSE_LAYOUT.sceneId, true),
    nBodies: n,
    nArms: m,
    targetMask: v.getUint8(POSE_LAYOUT.targetMask),
    bodies,
    targets,
    limits: new Uint8Array(data.slice(POSE_LAYOUT.limits(n, m), POSE_LAYOUT.limits(n, m) + n)),
  };
}
