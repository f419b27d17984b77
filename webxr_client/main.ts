/**
 * The headset page: connects to the server, offers "Enter XR", streams hand frames, shows the HUD.
 * `window.xrteach` exposes the live state for tests and the curious.
 */

import { Actions } from "./actions";
import { installEmulator } from "./emulator";
import { hudView, type HudView } from "./hud";
import { BUTTONS, type ButtonId } from "./hud_layout";
import { explainNoXr, Overlay } from "./overlay";
import { applyMessage, connectionChanged, handLook, initialState, type ClientState, type HandLook } from "./state";
import { socketUrl, Transport } from "./transport";
import { Twin } from "./twin";
import { VideoClient } from "./video";
import { exposeVideoApi, VideoPanels } from "./video_panels";
import { XrApp } from "./xr";

interface XrteachWindowApi {
  state: ClientState;
  readonly hud: HudView & {
    state: string;
    connected: boolean;
    connection: string;
    inputHz: number;
    sendHz: number;
    latencyP50: number;
    latencyP99: number;
    recording: boolean;
    recordingFrames: number;
    handLook: HandLook;
    placed: boolean;
    lastPress: { id: ButtonId; by: string } | null;
    presses: { id: ButtonId; by: string }[];
  };
  press(id: ButtonId): void;
  enter(): Promise<void>;
  /** Geometry for tests: the index fingertips and points on the HUD, in local-floor metres. */
  debug: {
    indexTip(side: "left" | "right"): [number, number, number] | null;
    targetRay(side: "left" | "right"): { origin: number[]; direction: number[] } | null;
    hudPoint(u: number, v: number, z: number): [number, number, number];
    buttons: typeof BUTTONS;
    /** The robot twin: load state, poses applied, anchor, ghost and workspace visibility. */
    twin(): Record<string, unknown>;
    /** Each arm's end-effector site as drawn by the twin, in the robot frame [m]. */
    twinEe(): Record<string, [number, number, number]>;
  };
}

declare global {
  interface Window {
    xrteach?: XrteachWindowApi;
  }
}

const params = new URLSearchParams(location.search);
if (params.get("emulate") === "1") {
  installEmulator(params);
  document.body.classList.add("emulate");
  // @iwer/devui's layers cover the window in XR: Enter/Exit and the page's message join the
  // controls in the dock above them (style.css).
  document.getElementById("dock")?.prepend(document.getElementById("enter-xr")!, document.getElementById("xr-message")!);
}

const state = initialState();
// Camera feeds over WebRTC (video.ts), shown as panels in the XR scene (video_panels.ts).
const video = new VideoClient(
  (msg) => transport.send(msg),
  (line) => (state.videoLine = line),
);
function tokenStore(): Storage | null {
  try {
    return window.localStorage;
  } catch {
    return null; // storage refused (private mode): the URL's token still works
  }
}

const twin = new Twin();
const transport = new Transport(socketUrl(location, tokenStore()), {
  onMessage: (msg) => {
    applyMessage(state, msg, performance.now());
    video.message(msg);
  },
  onConnection: (c) => {
    connectionChanged(state, c);
    video.connection(c);
  },
  onBinary: (kind, data) => {
    if (kind === "XRP1") twin.onMessage(data);
  },
});
const taskInput = document.getElementById("task") as HTMLInputElement | null;
if (taskInput && params.get("task")) taskInput.value = params.get("task")!;
const actions = new Actions(
  state,
  (msg) => transport.send(msg),
  () => taskInput?.value.trim() || "demo",
);
const overlay = new Overlay(state, actions);
const app = new XrApp(state, transport, actions, twin);
actions.onTwinToggle = () => {
  const head = app.headPose();
  state.twinMode = twin.cycleMode(head.position, head.quaternion);
};
const enterButton = document.getElementById("enter-xr") as HTMLButtonElement;
let mode: XRSessionMode | null = null;

async function enter(): Promise<void> {
  if (app.active) {
    await app.exit();
    return;
  }
  if (!mode) {
    state.message = explainNoXr();
    return;
  }
  enterButton.disabled = true;
  try {
    await app.enter(mode);
  } catch (err) {
    state.message = `could not start the XR session: ${err instanceof Error ? err.message : String(err)}`;
  } finally {
    enterButton.disabled = false;
  }
}

enterButton.addEventListener("click", () => void enter());

async function detect(): Promise<void> {
  if (!navigator.xr) {
    state.message = explainNoXr();
    enterButton.disabled = true;
    enterButton.textContent = "WebXR unavailable";
    return;
  }
  mode = await XrApp.supportedMode();
  if (!mode) {
    state.message = "this browser has WebXR but no immersive mode (no headset found)";
    enterButton.disabled = true;
    return;
  }
  enterButton.disabled = false;
  enterButton.dataset.mode = mode;
}

window.xrteach = {
  state,
  get hud() {
    const now = performance.now();
    return {
      ...hudView(state, now, 0),
      state: state.teleop,
      connected: state.connection === "open",
      connection: state.connection,
      inputHz: state.serverRateHz,
      sendHz: state.sendRateHz,
      latencyP50: state.latencyP50,
      latencyP99: state.latencyP99,
      recording: state.recording,
      recordingFrames: state.recordingFrames,
      handLook: handLook(state, now),
      placed: app.hud.isPlaced,
      lastPress: app.hud.lastPress,
      presses: [...app.hud.presses],
    };
  },
  press: (id) => void actions.press(id),
  enter,
  debug: {
    indexTip: (side) => app.indexTip(side),
    targetRay: (side) => app.targetRay(side),
    hudPoint: (u, v, z) => app.hud.worldPoint(u, v, z),
    buttons: BUTTONS,
    twin: () => twin.info(),
    twinEe: () => twin.eeInRobotFrame(),
  },
};

setInterval(() => {
  overlay.render(performance.now());
  enterButton.textContent = app.active ? "Exit XR" : mode === "immersive-vr" ? "Enter VR" : "Enter XR";
  document.body.classList.toggle("in-xr", app.active);
}, 100);
const videoPanels = new VideoPanels();
app.addLayer(videoPanels);
video.onFeedsChanged = (feeds) => videoPanels.setFeeds(feeds);
exposeVideoApi(video, videoPanels);
transport.start();
// ?twin=0: no robot twin at all (nothing fetched or drawn), e.g. for a real robot on a slow headset.
if (params.get("twin") !== "0") void twin.load();
void detect();
