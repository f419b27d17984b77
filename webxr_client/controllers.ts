/**
 * Touch controllers on the page side (pure, unit-tested): buttons → session actions, and the haptic
 * pulses that confirm what the server did.
 *
 * The grip (hold-to-move), the trigger (gripper) and the thumbstick (Stretch base) travel in every
 * frame and are read by the server; the page only maps the face buttons onto the same actions as the
 * HUD: A/X → precision, B/Y → record / keep, thumbstick press → engage / pause.
 * Haptics (where the browser has `GamepadHapticActuator.pulse`) follow the server's status:
 * a short pulse when a side starts following (session engage, or a grip clutch-in), a firm one at a
 * workspace or joint limit (repeated while it stays there), a long one at an e-stop.
 */

import type { ButtonId } from "./hud_layout";
import type { Side, SideInputStatus, TeleopState } from "./protocol";

/** The page's 8 controller values (wire order): trigger, squeeze, stick x, y, A/X, B/Y, stick press, 0. */
export const VALUE = { trigger: 0, squeeze: 1, stickX: 2, stickY: 3, ax: 4, by: 5, stickPress: 6 } as const;

/** Face buttons and what they press (the same actions as the HUD buttons). */
export const BUTTON_ACTIONS: readonly { value: number; action: ButtonId; label: string }[] = [
  { value: VALUE.ax, action: "precision", label: "A/X" },
  { value: VALUE.by, action: "record", label: "B/Y" },
  { value: VALUE.stickPress, action: "engage", label: "thumbstick press" },
];

/** A button counts as pressed above this value and released below RELEASE (digital buttons are 0/1). */
export const PRESS = 0.6;
export const RELEASE = 0.4;

/** Turns controller values into actions on rising edges, one per press, per side. */
export class ControllerButtons {
  private readonly down: Record<Side, boolean[]> = {
    left: BUTTON_ACTIONS.map(() => false),
    right: BUTTON_ACTIONS.map(() => false),
  };

  /** Feed one frame of a side's values (null: no controller); returns the actions pressed now. */
  update(side: Side, values: ArrayLike<number> | null): ButtonId[] {
    const down = this.down[side];
    const pressed: ButtonId[] = [];
    BUTTON_ACTIONS.forEach((b, i) => {
      const v = values ? values[b.value] ?? 0 : 0;
      if (!down[i] && v >= PRESS) {
        down[i] = true;
        pressed.push(b.action);
      } else if (down[i] && v < RELEASE) {
        down[i] = false;
      }
    });
    return pressed;
  }
}

export type PulseReason = "engage" | "limit" | "estop";

export interface Pulse {
  side: Side;
  /** 0 … 1 */
  intensity: number;
  durationMs: number;
  reason: PulseReason;
}

/** [intensity, duration ms] per reason. */
export const PULSE: Readonly<Record<PulseReason, readonly [number, number]>> = {
  engage: [0.4, 40],
  limit: [0.9, 70],
  estop: [1.0, 250],
};
/** While an arm stays at a limit, the pulse repeats this often [ms]. */
export const LIMIT_REPEAT_MS = 500;

const SIDES: readonly Side[] = ["left", "right"];

/** Decides the pulses from successive statuses; `controllers` says which sides hold one now. */
export class HapticsPlanner {
  private teleop: TeleopState | "unknown" = "unknown";
  private readonly following: Record<Side, boolean> = { left: false, right: false };
  private readonly lastLimitMs: Record<Side, number> = { left: -Infinity, right: -Infinity };

  update(
    nowMs: number,
    teleop: TeleopState | "unknown",
    inputs: Partial<Record<Side, SideInputStatus | null>> | null,
    controllers: Readonly<Record<Side, boolean>>,
  ): Pulse[] {
    const pulses: Pulse[] = [];
    const was = this.teleop;
    this.teleop = teleop;
    for (const side of SIDES) {
      const input = inputs?.[side] ?? null;
      const has = controllers[side];
      const following = teleop === "engaged" && input?.source === "controller" && input.clutch === true;
      const startsFollowing = following && !this.following[side];
      this.following[side] = following;
      if (!has) continue;
      if (teleop === "estopped" && was !== "estopped") {
        pulses.push(pulse(side, "estop"));
        continue;
      }
      const atLimit = teleop === "engaged" && input?.at_limit === true;
      if (atLimit && nowMs - this.lastLimitMs[side] >= LIMIT_REPEAT_MS) {
        this.lastLimitMs[side] = nowMs;
        pulses.push(pulse(side, "limit"));
        continue;
      }
      if (!atLimit) this.lastLimitMs[side] = -Infinity; // the next limit pulses at once
      if (startsFollowing || (teleop === "engaged" && was !== "engaged" && was !== "unknown")) {
        pulses.push(pulse(side, "engage"));
      }
    }
    return pulses;
  }
}

function pulse(side: Side, reason: PulseReason): Pulse {
  const [intensity, durationMs] = PULSE[reason];
  return { side, intensity, durationMs, reason };
}

/** The minimal shape of a haptic actuator (WebXR: `gamepad.hapticActuators[0]`). */
export interface PulseActuator {
  pulse(value: number, duration: number): Promise<boolean> | boolean | void;
}

/** Fire a pulse on a gamepad's first actuator, where the browser has one; false when it has none. */
export function playPulse(gamepad: { hapticActuators?: readonly unknown[]; vibrationActuator?: unknown } | null | undefined, p: Pulse): boolean {
  const actuator = (gamepad?.hapticActuators?.[0] ?? gamepad?.vibrationActuator ?? null) as PulseActuator | null;
  if (!actuator || typeof actuator.pulse !== "function") return false;
  try {
    const result = actuator.pulse(p.intensity, p.durationMs);
    if (result instanceof Promise) result.catch(() => undefined);
  } catch {
    return false; // a browser that refuses haptics must not break the frame loop
  }
  return true;
}

/** One HUD line: what drives each side. */
export function inputsLine(inputs: Partial<Record<Side, SideInputStatus | null>> | null): string {
  const part = (side: Side): string => {
    const i = inputs?.[side];
    if (!i || !i.source) return `${side[0]!.toUpperCase()} –`;
    if (i.source === "hand") return `${side[0]!.toUpperCase()} hand`;
    return `${side[0]!.toUpperCase()} controller${i.clutch ? " (grip)" : ""}${i.at_limit ? " LIMIT" : ""}`;
  };
  return `inputs: ${part("left")} · ${part("right")}`;
}
