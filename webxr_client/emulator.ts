/**
 * `?emulate=1`: an emulated Meta Quest 3 (IWER) with tracked hands, for desktop browsers and tests.
 * `&devui=0` leaves out the on-screen controls of @iwer/devui (e.g. for headless tests).
 * `&stereo=1` renders two views (IWER's stereo mode: left eye | right eye on the canvas).
 */

import { DevUI } from "@iwer/devui";
import { metaQuest3, P_HAND_INPUT, XRDevice } from "iwer";

declare global {
  interface Window {
    /** For tests: the emulated device, and the symbol that reaches a hand's pose table (custom poses). */
    xrteachEmulator?: { device: XRDevice; P_HAND_INPUT: typeof P_HAND_INPUT };
  }
}

export function installEmulator(params: URLSearchParams): XRDevice {
  const device = new XRDevice(metaQuest3, { stereoEnabled: params.get("stereo") === "1" });
  // Chromium already exposes a native navigator.xr (with no hardware behind it): override it.
  device.installRuntime({ forceInstall: true });
  device.primaryInputMode = params.get("input") === "controller" ? "controller" : "hand";
  if (params.get("devui") !== "0") device.installDevUI(DevUI);
  window.xrteachEmulator = { device, P_HAND_INPUT };
  return device;
}
