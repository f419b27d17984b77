/** The session controls, one behaviour for HUD buttons, gestures, DOM buttons and tests. */

import type { GestureName } from "./gestures";
import type { ButtonId } from "./hud_layout";
import type { ClientMessage } from "./protocol";
import type { ClientState } from "./state";

/** After an e-stop, its button cannot clear it for this long (no double-poke release) [ms]. */
export const ESTOP_CLEAR_LOCKOUT_MS = 1000;
/** While the robot is in a fault, Engage becomes Recover: a second press within this confirms [ms]. */
export const RECOVER_CONFIRM_MS = 3000;

export class Actions {
  private estopAtMs = -Infinity;
  private recoverArmedMs = -Infinity;
  /** The twin toggle is local to the page (nothing is sent): main.ts sets this. */
  onTwinToggle: (() => void) | null = null;

  constructor(
    private readonly state: ClientState,
    private readonly send: (msg: ClientMessage) => boolean,
    private readonly taskName: () => string,
    private readonly now: () => number = () => performance.now(),
  ) {}

  press(id: ButtonId): ClientMessage | null {
    const s = this.state;
    let msg: ClientMessage | null = null;
    if (id === "twin") {
      this.onTwinToggle?.();
      return null;
    }
    switch (id) {
      case "engage":
        if (s.robotFault !== null && s.teleop !== "engaged") {
          if (this.now() - this.recoverArmedMs > RECOVER_CONFIRM_MS) {
            this.recoverArmedMs = this.now();
            s.message = "robot fault: check the robot is clear, then press Recover again";
            return null;
          }
          this.recoverArmedMs = -Infinity;
          msg = { type: "robot_recover", confirm: true };
          break;
        }
        msg = s.teleop === "engaged" ? { type: "pause" } : { type: "engage" };
        break;
      case "precision":
        msg = { type: "scale", scale: s.scale < 0.99 ? 1.0 : s.precisionScale };
        break;
      case "record":
        msg = s.recording ? { type: "record_stop", keep: true } : { type: "record_start", task: this.taskName() };
        break;
      case "discard":
        if (!s.recording) {
          s.message = "not recording: nothing to discard";
          return null;
        }
        msg = { type: "record_stop", keep: false };
        break;
      case "estop":
        if (s.teleop === "estopped") {
          if (this.now() - this.estopAtMs < ESTOP_CLEAR_LOCKOUT_MS) return null;
          msg = { type: "estop_clear" };
        } else {
          this.estopAtMs = this.now();
          msg = { type: "estop" };
        }
        break;
    }
    if (!this.send(msg)) {
      s.message = `not connected: "${msg.type}" was not sent`;
      return null;
    }
    return msg;
  }

  gesture(name: GestureName): ClientMessage | null {
    return this.press(name === "toggle_engage" ? "engage" : "precision");
  }
}
