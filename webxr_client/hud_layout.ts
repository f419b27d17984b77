/**
 * Geometry and hit-testing of the in-XR HUD panel, without three.js (unit-tested).
 * Panel coordinates: u right, v down, both 0…1 over the panel face; z metres in front of it.
 */

export const PANEL_WIDTH_M = 0.32;
export const PANEL_HEIGHT_M = 0.2;
/** The strip at the top that a pinch-ray grabs to move the panel (v < DRAG_BAR_V). */
export const DRAG_BAR_V = 0.14;

export type ButtonId = "engage" | "precision" | "record" | "discard" | "estop" | "twin";

export interface ButtonRect {
  id: ButtonId;
  u0: number;
  v0: number;
  u1: number;
  v1: number;
}

/** Bottom row of five buttons (E-stop the widest, on the right), and the twin toggle. */
export const BUTTONS: readonly ButtonRect[] = [
  { id: "engage", u0: 0.02, v0: 0.72, u1: 0.21, v1: 0.97 },
  { id: "precision", u0: 0.22, v0: 0.72, u1: 0.41, v1: 0.97 },
  { id: "record", u0: 0.42, v0: 0.72, u1: 0.58, v1: 0.97 },
  { id: "discard", u0: 0.59, v0: 0.72, u1: 0.73, v1: 0.97 },
  { id: "estop", u0: 0.74, v0: 0.72, u1: 0.98, v1: 0.97 },
  // The robot twin: life-size → miniature → hidden (top right, away from the session controls).
  { id: "twin", u0: 0.8, v0: 0.16, u1: 0.98, v1: 0.3 },
];

/** Panel-local metres (x right, y up, origin at the centre) → u, v. */
export function localToUv(x: number, y: number): { u: number; v: number } {
  return { u: x / PANEL_WIDTH_M + 0.5, v: 0.5 - y / PANEL_HEIGHT_M };
}

export function buttonAt(u: number, v: number): ButtonId | null {
  for (const b of BUTTONS) if (u >= b.u0 && u <= b.u1 && v >= b.v0 && v <= b.v1) return b.id;
  return null;
}

export function onDragBar(u: number, v: number): boolean {
  return u >= 0 && u <= 1 && v >= 0 && v < DRAG_BAR_V;
}

/** A fingertip must come from at least this far in front… [m] */
export const POKE_ARM_M = 0.02;
/** …and reach this close to the face to press [m]; deeper than POKE_BEHIND_M behind does not count. */
export const POKE_PRESS_M = 0.006;
export const POKE_BEHIND_M = 0.04;

/**
 * Index-finger poke on the panel: a press is the fingertip moving from in front of the panel onto
 * a button. One press per approach; the finger must withdraw to press again.
 */
export class PokeDetector {
  private armed = false;

  /** Feed the fingertip in panel coordinates (null when not tracked); returns a pressed button. */
  update(p: { u: number; v: number; z: number } | null): ButtonId | null {
    if (p === null || p.u < -0.1 || p.u > 1.1 || p.v < -0.1 || p.v > 1.1) {
      this.armed = false;
      return null;
    }
    if (p.z > POKE_ARM_M) {
      this.armed = true;
      return null;
    }
    if (this.armed && p.z < POKE_PRESS_M && p.z > -POKE_BEHIND_M) {
      this.armed = false;
      return buttonAt(p.u, p.v);
    }
    return null;
  }
}
