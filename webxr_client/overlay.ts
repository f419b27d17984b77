/** The plain DOM overlay (outside XR): connection, teleop state, errors, and the same buttons. */

import type { Actions } from "./actions";
import { hudView } from "./hud";
import type { ButtonId } from "./hud_layout";
import { connectionText, staleNotice, type ClientState } from "./state";

function el<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`index.html lacks #${id}`);
  return e as T;
}

function setText(e: HTMLElement, text: string): void {
  if (e.textContent !== text) e.textContent = text;
}

const BUTTON_IDS: readonly ButtonId[] = ["engage", "precision", "record", "discard", "estop"];

export class Overlay {
  private readonly connection = el("hud-connection");
  private readonly teleop = el("hud-state");
  private readonly scale = el("hud-scale");
  private readonly rate = el("hud-rate");
  private readonly latency = el("hud-latency");
  private readonly recording = el("hud-recording");
  private readonly error = el("hud-error");
  private readonly message = el("xr-message");
  private readonly stale = el("stale-notice");
  private readonly buttons: Record<ButtonId, HTMLButtonElement>;

  constructor(
    private readonly state: ClientState,
    actions: Actions,
  ) {
    this.buttons = Object.fromEntries(BUTTON_IDS.map((id) => [id, el<HTMLButtonElement>(`btn-${id}`)])) as Record<
      ButtonId,
      HTMLButtonElement
    >;
    for (const id of BUTTON_IDS) this.buttons[id].addEventListener("click", () => actions.press(id));
  }

  render(nowMs: number): void {
    const s = this.state;
    setText(this.connection, connectionText(s, nowMs));
    this.connection.dataset.state = s.connection;
    setText(this.teleop, s.teleop);
    this.teleop.dataset.state = s.teleop;
    setText(this.scale, s.scale.toFixed(2));
    setText(
      this.rate,
      `${s.serverRateHz.toFixed(0)} Hz at server · ${s.sendRateHz.toFixed(0)} Hz sent · ${s.framesSent} sent, ${s.framesDropped} dropped`,
    );
    setText(this.latency, `p50 ${s.latencyP50.toFixed(1)} ms · p99 ${s.latencyP99.toFixed(1)} ms`);
    setText(this.recording, s.recording ? `recording episode ${s.episodeIndex ?? "?"}: ${s.recordingFrames} frames` : "off");
    setText(this.error, s.lastError ? `${s.lastError.code}: ${s.lastError.message}` : "");
    setText(this.message, s.message ?? "");
    const stale = staleNotice(s, nowMs);
    setText(this.stale, stale ?? "");
    this.stale.hidden = stale === null;
    const labels = hudView(s, nowMs, 0).labels;
    for (const id of BUTTON_IDS) setText(this.buttons[id], labels[id]);
  }
}

/** Why there is no WebXR here, and the two ways to fix it. */
export function explainNoXr(): string {
  if (!window.isSecureContext) {
    return (
      "WebXR needs a secure page. Either open the https:// address the server printed and accept its " +
      "certificate (Advanced › Proceed), or connect the headset by USB, run `adb reverse tcp:8443 tcp:8443`, " +
      "start the server with --http and open http://localhost:8443."
    );
  }
  return (
    "This browser has no WebXR. Open this page in the Meta Quest Browser (or another WebXR headset " +
    "browser), or add ?emulate=1 to the address for the emulated headset."
  );
}
