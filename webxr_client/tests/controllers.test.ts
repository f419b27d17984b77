// Controllers on the page: face buttons → actions (rising edges), haptic pulse planning, HUD line.
import { test } from "node:test";
import assert from "node:assert/strict";

import {
  ControllerButtons,
  HapticsPlanner,
  inputsLine,
  LIMIT_REPEAT_MS,
  PULSE,
  playPulse,
  VALUE,
  type Pulse,
} from "../controllers";
import { hudView, CONFIRM_MS } from "../hud";
import type { SideInputStatus } from "../protocol";
import { applyMessage, initialState } from "../state";
import { statusVector } from "./vectors";

function values(set: Partial<Record<keyof typeof VALUE, number>>): Float32Array {
  const v = new Float32Array(8);
  for (const [k, x] of Object.entries(set)) v[VALUE[k as keyof typeof VALUE]] = x;
  return v;
}

test("A/X, B/Y and the thumbstick press fire once per press, per side", () => {
  const b = new ControllerButtons();
  assert.deepEqual(b.update("right", values({ ax: 1 })), ["precision"]);
  assert.deepEqual(b.update("right", values({ ax: 1 })), [], "held: no repeat");
  assert.deepEqual(b.update("right", values({ ax: 0.5 })), [], "hysteresis: still held above 0.4");
  assert.deepEqual(b.update("right", values({ ax: 0 })), []);
  assert.deepEqual(b.update("right", values({ ax: 1, by: 1 })), ["precision", "record"]);
  assert.deepEqual(b.update("left", values({ by: 1 })), ["record"], "sides are independent");
  assert.deepEqual(b.update("left", values({ stickPress: 1 })), ["engage"]);
  assert.deepEqual(b.update("left", null), [], "controller put down: everything released");
  assert.deepEqual(b.update("left", values({ by: 1 })), ["record"]);
  // Trigger, grip and stick axes are the server's (in the frame): they press nothing here.
  assert.deepEqual(b.update("right", values({ trigger: 1, squeeze: 1, stickX: 1, stickY: -1 })), []);
});

const ctl = (clutch: boolean, at_limit = false): SideInputStatus => ({
  source: "controller",
  clutch,
  grip: clutch ? 1 : 0,
  trigger: 0,
  at_limit,
  limit_events: 0,
});
const both = { left: true, right: true };
const reasons = (p: Pulse[]) => p.map((x) => `${x.side}:${x.reason}`);

test("haptics: a pulse when a side starts following, at a limit (repeating), at an e-stop", () => {
  const h = new HapticsPlanner();
  assert.deepEqual(h.update(0, "idle", { right: ctl(false) }, both), []);
  // Session engage: both controllers confirm it.
  assert.deepEqual(reasons(h.update(10, "engaged", { left: ctl(false), right: ctl(false) }, both)), ["left:engage", "right:engage"]);
  assert.deepEqual(h.update(20, "engaged", { left: ctl(false), right: ctl(false) }, both), []);
  // The right grip closes: the right arm follows now.
  assert.deepEqual(reasons(h.update(30, "engaged", { left: ctl(false), right: ctl(true) }, both)), ["right:engage"]);
  assert.deepEqual(h.update(40, "engaged", { left: ctl(false), right: ctl(true) }, both), []);
  // A limit: at once, then every LIMIT_REPEAT_MS while it lasts; leaving it re-arms it.
  assert.deepEqual(reasons(h.update(50, "engaged", { right: ctl(true, true) }, both)), ["right:limit"]);
  assert.deepEqual(h.update(50 + LIMIT_REPEAT_MS - 1, "engaged", { right: ctl(true, true) }, both), []);
  assert.deepEqual(reasons(h.update(50 + LIMIT_REPEAT_MS, "engaged", { right: ctl(true, true) }, both)), ["right:limit"]);
  h.update(700, "engaged", { right: ctl(true, false) }, both);
  assert.deepEqual(reasons(h.update(710, "engaged", { right: ctl(true, true) }, both)), ["right:limit"]);
  // E-stop: a long pulse on every held controller, once.
  const stop = h.update(800, "estopped", { right: ctl(true) }, both);
  assert.deepEqual(reasons(stop), ["left:estop", "right:estop"]);
  assert.equal(stop[0]!.durationMs, PULSE.estop[1]);
  assert.deepEqual(h.update(810, "estopped", { right: ctl(true) }, both), []);
});

test("haptics: nothing for a side without a controller, nor while not engaged", () => {
  const h = new HapticsPlanner();
  h.update(0, "idle", null, { left: false, right: true });
  const p = h.update(10, "engaged", { left: { ...ctl(true), source: "hand" }, right: ctl(false) }, { left: false, right: true });
  assert.deepEqual(reasons(p), ["right:engage"]);
  assert.deepEqual(h.update(20, "paused", { right: ctl(true, true) }, { left: false, right: true }), [], "paused: a limit is no pulse");
});

test("playPulse uses the first haptic actuator and survives browsers without one", () => {
  const calls: [number, number][] = [];
  const gamepad = { hapticActuators: [{ pulse: (v: number, d: number) => (calls.push([v, d]), Promise.resolve(true)) }] };
  const p: Pulse = { side: "right", intensity: 0.9, durationMs: 70, reason: "limit" };
  assert.equal(playPulse(gamepad, p), true);
  assert.deepEqual(calls, [[0.9, 70]]);
  assert.equal(playPulse({ hapticActuators: [] }, p), false);
  assert.equal(playPulse(null, p), false);
  assert.equal(playPulse({ hapticActuators: [{ pulse: () => { throw new Error("no"); } }] }, p), false);
});

test("the HUD shows each side's input and confirms a controller action for a moment", () => {
  const s = initialState();
  const base = statusVector();
  applyMessage(
    s,
    {
      ...base,
      teleop: {
        ...base.teleop,
        state: "engaged",
        scale: 1,
        operator_connected: true,
        inputs: {
          left: { source: "hand", clutch: true, grip: null, trigger: null, at_limit: false, limit_events: 0 },
          right: ctl(true),
        },
      },
      input: { ...base.input, frames_accepted: 1, frames_rejected: 0, rate_hz: 90 },
      recording: { ...base.recording, active: false, episode_index: null, frames: 0 },
    },
    0,
  );
  const lines = hudView(s, 0, 0).lines;
  assert.ok(lines.includes("inputs: L hand · R controller (grip)"), lines.join(" | "));
  assert.equal(inputsLine(null), "inputs: L – · R –");
  s.controllerAction = { text: "right controller: record start", atMs: 100 };
  assert.ok(hudView(s, 100 + CONFIRM_MS - 1, 0).lines.includes("right controller: record start"));
  assert.ok(!hudView(s, 100 + CONFIRM_MS + 1, 0).lines.includes("right controller: record start"));
});
