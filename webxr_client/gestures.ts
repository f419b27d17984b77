/**
 * Deliberate left-hand gestures for session control, held for a moment so they never fire by accident.
 *
 * - thumb–middle pinch held 0.5 s → toggle engage / pause
 * - thumb–ring pinch held 0.5 s → toggle precision (scale 1.0 ↔ 0.3)
 *
 * They avoid the Meta system gesture (left palm-up thumb–index pinch opens the system menu) and the
 * gripper (right thumb–index pinch): a gesture only counts while the thumb is clearly away from the
 * index tip. Pure: fed joint poses in wire order (px py pz qx qy qz qw per joint) and a time.
 */

import { JOINT, POSE_FLOATS } from "./protocol";

export type GestureName = "toggle_engage" | "toggle_precision";

export const GESTURE_HOLD_MS = 500;
/** Fingertip distance that starts a pinch [m]. */
export const PINCH_ON_M = 0.018;
/** Fingertip distance that ends it (hysteresis) [m]. */
export const PINCH_OFF_M = 0.03;
/** The thumb must be at least this far from the index tip, so an index pinch never counts [m]. */
export const INDEX_CLEAR_M = 0.03;

interface Hold {
  readonly name: GestureName;
  readonly fingerTip: number;
  pinched: boolean;
  sinceMs: number;
  fired: boolean;
}

function tipDistance(joints: ArrayLike<number>, a: number, b: number): number {
  const ia = a * POSE_FLOATS;
  const ib = b * POSE_FLOATS;
  return Math.hypot(joints[ia]! - joints[ib]!, joints[ia + 1]! - joints[ib + 1]!, joints[ia + 2]! - joints[ib + 2]!);
}

export class GestureDetector {
  private readonly holds: Hold[] = [
    { name: "toggle_engage", fingerTip: JOINT.middleTip, pinched: false, sinceMs: 0, fired: false },
    { name: "toggle_precision", fingerTip: JOINT.ringTip, pinched: false, sinceMs: 0, fired: false },
  ];

  /**
   * Feed one frame of the left hand (null when not tracked); returns the gesture that completed on
   * this frame, if any. A gesture fires once per hold; release it to fire again.
   */
  update(tMs: number, leftJoints: ArrayLike<number> | null): GestureName | null {
    let fired: GestureName | null = null;
    const indexDistance = leftJoints ? tipDistance(leftJoints, JOINT.thumbTip, JOINT.indexTip) : 0;
    for (const hold of this.holds) {
      if (!leftJoints) {
        hold.pinched = false;
        hold.fired = false;
        continue;
      }
      const d = tipDistance(leftJoints, JOINT.thumbTip, hold.fingerTip);
      const clear = indexDistance > INDEX_CLEAR_M;
      if (!hold.pinched) {
        if (d < PINCH_ON_M && clear) {
          hold.pinched = true;
          hold.sinceMs = tMs;
          hold.fired = false;
        }
      } else if (d > PINCH_OFF_M || !clear) {
        hold.pinched = false;
        hold.fired = false;
      }
      if (hold.pinched && !hold.fired && tMs - hold.sinceMs >= GESTURE_HOLD_MS) {
        hold.fired = true;
        fired ??= hold.name;
      }
    }
    return fired;
  }

  /** 0…1 progress of a hold in progress (for HUD feedback); 0 when not pinched or already fired. */
  progress(name: GestureName, tMs: number): number {
    const hold = this.holds.find((h) => h.name === name)!;
    if (!hold.pinched || hold.fired) return 0;
    return Math.min(1, (tMs - hold.sinceMs) / GESTURE_HOLD_MS);
  }
}
