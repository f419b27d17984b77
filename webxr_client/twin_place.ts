/**
 * Where the twin stands in the room (pure math, unit-tested): the default placement in front of
 * and below the head, and the two-hand pinch-drag that moves and turns it.
 *
 * An anchor is a position in local-floor metres and a yaw about +Y: the yaw at which the robot's
 * +X (through ROBOT_TO_XR in twin.ts) points along the operator's forward, as at engage.
 */

export type Vec3 = readonly [number, number, number];

export interface Anchor {
  x: number;
  y: number;
  z: number;
  /** Rotation about +Y [rad]; 0 = robot +X along local-floor −Z. */
  yaw: number;
}

export type TwinMode = "life" | "mini" | "hidden";

/** 1:1 by default; the miniature is a table-top model. */
export const MODE_SCALE: Record<TwinMode, number> = { life: 1, mini: 0.25, hidden: 1 };
/** How far in front of the head the robot's base goes [m], per mode. */
const AHEAD_M: Record<TwinMode, number> = { life: 0.5, mini: 0.4, hidden: 0.5 };
/** How far below the head [m]: life-size stands on the floor (head ~1.6 m), the miniature at the chest. */
const BELOW_M: Record<TwinMode, number> = { life: 1.6, mini: 0.45, hidden: 1.6 };

/** Heading of a head quaternion (xyzw): the yaw that turns −Z onto its horizontal forward. */
export function headingOf(q: readonly [number, number, number, number]): number {
  const [x, y, z, w] = q;
  // forward = R · (0, 0, −1)
  const fx = -2 * (x * z + w * y);
  const fz = -(1 - 2 * (x * x + y * y));
  return Math.atan2(-fx, -fz);
}

export function defaultAnchor(head: Vec3, headQuat: readonly [number, number, number, number], mode: TwinMode): Anchor {
  const yaw = headingOf(headQuat);
  const d = AHEAD_M[mode];
  return {
    x: head[0] - Math.sin(yaw) * d,
    y: Math.max(0, head[1] - BELOW_M[mode]),
    z: head[2] - Math.cos(yaw) * d,
    yaw,
  };
}

/**
 * Two-hand drag: while both hands pinch, the twin follows their midpoint and turns with the
 * horizontal line between them (like turning a tray held in both hands).
 */
export class TwoHandDrag {
  private start: { mid: Vec3; angle: number; anchor: Anchor } | null = null;

  get active(): boolean {
    return this.start !== null;
  }

  begin(left: Vec3, right: Vec3, anchor: Anchor): void {
    this.start = { mid: midpoint(left, right), angle: lineAngle(left, right), anchor: { ...anchor } };
  }

  /** The anchor for the hands' current positions (null when not dragging). */
  update(left: Vec3, right: Vec3): Anchor | null {
    const s = this.start;
    if (!s) return null;
    const mid = midpoint(left, right);
    const turn = lineAngle(left, right) - s.angle;
    // Rotate the anchor about the starting midpoint, then carry it with the midpoint.
    const dx = s.anchor.x - s.mid[0];
    const dz = s.anchor.z - s.mid[2];
    const c = Math.cos(turn);
    const sn = Math.sin(turn);
    return {
      x: mid[0] + c * dx + sn * dz,
      y: s.anchor.y + (mid[1] - s.mid[1]),
      z: mid[2] - sn * dx + c * dz,
      yaw: s.anchor.yaw + turn,
    };
  }

  end(): void {
    this.start = null;
  }
}

function midpoint(a: Vec3, b: Vec3): Vec3 {
  return [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2];
}

/** Angle of the left→right line in the horizontal plane, as a rotation about +Y. */
function lineAngle(left: Vec3, right: Vec3): number {
  return Math.atan2(-(right[2] - left[2]), right[0] - left[0]);
}
