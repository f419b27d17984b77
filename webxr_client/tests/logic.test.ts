// Pure client logic: gestures, HUD hit-testing and poke, client state, reconnect backoff.
import { test } from "node:test";
import assert from "node:assert/strict";

import { backoffDelayMs, BACKOFF_MAX_MS } from "../backoff";
import { GESTURE_HOLD_MS, GestureDetector } from "../gestures";
import { buttonAt, localToUv, onDragBar, PANEL_HEIGHT_M, PANEL_WIDTH_M, PokeDetector } from "../hud_layout";
import { hudView } from "../hud";
import { JOINT, POSE_FLOATS, type ServerMessage, type ServerStatus } from "../protocol";
import {
  applyMessage,
  connectionChanged,
  connectionText,
  handLook,
  initialState,
  NO_INPUT_SHOW_MS,
  staleNotice,
  taskText,
} from "../state";
import { socketUrl } from "../transport";
import { statusVector } from "./vectors";

/** A left hand with every fingertip 8 cm from the thumb tip, then chosen tips moved onto the thumb. */
function hand(touching: number[]): Float32Array {
  const joints = new Float32Array(25 * POSE_FLOATS);
  for (let j = 0; j < 25; j++) {
    joints[j * POSE_FLOATS + 0] = -0.2 + 0.01 * j;
    joints[j * POSE_FLOATS + 1] = 1.2;
    joints[j * POSE_FLOATS + 2] = -0.4;
    joints[j * POSE_FLOATS + 6] = 1;
  }
  const thumb = JOINT.thumbTip * POSE_FLOATS;
  joints[thumb + 1] = 1.28; // 8 cm above the row of joints
  for (const tip of touching) {
    joints[tip * POSE_FLOATS + 0] = joints[thumb]! + 0.005;
    joints[tip * POSE_FLOATS + 1] = 1.28;
  }
  return joints;
}

test("thumb–middle pinch fires toggle_engage once after being held 0.5 s", () => {
  const g = new GestureDetector();
  const pinch = hand([JOINT.middleTip]);
  assert.equal(g.update(0, hand([])), null);
  assert.equal(g.update(10, pinch), null);
  assert.equal(g.update(10 + GESTURE_HOLD_MS - 20, pinch), null);
  assert.ok(g.progress("toggle_engage", 10 + GESTURE_HOLD_MS - 20) > 0.9);
  assert.equal(g.update(10 + GESTURE_HOLD_MS + 1, pinch), "toggle_engage");
  assert.equal(g.update(2000, pinch), null, "fires once per hold");
  assert.equal(g.update(2100, hand([])), null);
  assert.equal(g.update(2200, pinch), null);
  assert.equal(g.update(2200 + GESTURE_HOLD_MS, pinch), "toggle_engage", "fires again after release");
});

test("thumb–ring pinch fires toggle_precision", () => {
  const g = new GestureDetector();
  const pinch = hand([JOINT.ringTip]);
  g.update(0, pinch);
  assert.equal(g.update(GESTURE_HOLD_MS, pinch), "toggle_precision");
});

test("a gesture never counts while the index tip also touches the thumb (system / gripper pinch)", () => {
  const g = new GestureDetector();
  const both = hand([JOINT.middleTip, JOINT.indexTip]);
  g.update(0, both);
  assert.equal(g.update(GESTURE_HOLD_MS * 3, both), null);
  const index = hand([JOINT.indexTip]);
  g.update(5000, index);
  assert.equal(g.update(5000 + GESTURE_HOLD_MS * 3, index), null);
});

test("losing tracking mid-hold cancels the gesture", () => {
  const g = new GestureDetector();
  const pinch = hand([JOINT.middleTip]);
  g.update(0, pinch);
  g.update(200, null);
  g.update(300, pinch);
  assert.equal(g.update(GESTURE_HOLD_MS + 100, pinch), null);
  assert.equal(g.update(300 + GESTURE_HOLD_MS, pinch), "toggle_engage");
});

test("panel hit-testing: centre of each button maps back to it; the drag bar is the top strip", () => {
  const { u, v } = localToUv(PANEL_WIDTH_M * 0.37, -PANEL_HEIGHT_M * 0.35); // u 0.87, v 0.85
  assert.ok(Math.abs(u - 0.87) < 1e-9 && Math.abs(v - 0.85) < 1e-9);
  assert.equal(buttonAt(u, v), "estop");
  assert.equal(buttonAt(0.1, 0.85), "engage");
  assert.equal(buttonAt(0.5, 0.4), null);
  assert.ok(onDragBar(0.5, 0.05));
  assert.ok(!onDragBar(0.5, 0.5));
});

test("poke presses once per approach from the front, never from behind or sideways", () => {
  const p = new PokeDetector();
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.003 }), null, "not armed: finger started on the face");
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.05 }), null);
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.01 }), null);
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.002 }), "engage");
  assert.equal(p.update({ u: 0.1, v: 0.85, z: -0.01 }), null, "one press per approach");
  p.update({ u: 0.1, v: 0.85, z: -0.2 });
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.0 }), null, "coming from behind does not press");
  p.update({ u: 3, v: 0.85, z: 0.05 });
  assert.equal(p.update({ u: 0.1, v: 0.85, z: 0.0 }), null, "arming off the panel does not count");
});

test("client state follows status, acks and errors; hands turn red on frame rejections", () => {
  const s = initialState();
  const base = statusVector();
  connectionChanged(s, "open");
  applyMessage(s, { type: "hello", protocol: 1, role: "none", setup: "panda" }, 0);
  assert.equal(s.role, "none");
  assert.equal(connectionText(s, 0), "connected");
  applyMessage(
    s,
    {
      ...base,
      role: "operator",
      teleop: { ...base.teleop, state: "engaged", scale: 0.3, operator_connected: true },
      input: { ...base.input, frames_accepted: 10, frames_rejected: 1, rate_hz: 71.5 },
      latency_ms: { ...base.latency_ms, pipeline_p50: 2.5, pipeline_p99: 9.0 },
      recording: { ...base.recording, active: true, episode_index: 3, frames: 40 },
    },
    100,
  );
  assert.equal(s.teleop, "engaged");
  assert.equal(s.role, "operator", "status messages carry the socket's role");
  assert.equal(s.scale, 0.3);
  assert.equal(s.serverRateHz, 71.5);
  assert.equal(s.recordingFrames, 40);
  assert.equal(handLook(s, 100), "engaged");
  applyMessage(s, { type: "error", code: "bad_quaternion", message: "x" }, 200);
  assert.equal(handLook(s, 300), "rejected");
  assert.equal(handLook(s, 2000), "engaged");
  applyMessage(s, { type: "error", code: "unknown_type", message: "no recording" }, 2100);
  assert.equal(handLook(s, 2200), "engaged", "a request error is not a frame rejection");
  assert.equal(s.lastError?.code, "unknown_type");
  applyMessage(s, { type: "ack", request: "estop", state: "estopped" }, 2300);
  assert.equal(handLook(s, 2300), "estopped");
  connectionChanged(s, "closed");
  assert.equal(s.teleop, "unknown");
  connectionChanged(s, "connecting");
  assert.match(connectionText(s, 3000), /unreachable.*try 1/);
});

test("the task's success from status robot.task shows on the HUD (green line), absent without a task", () => {
  const s = initialState();
  const base = statusVector();
  const { task: _noTask, ...robot } = base.robot;
  const status = (task: ServerStatus["robot"]["task"]): ServerMessage => ({
    ...base,
    robot: { ...robot, setup: "libero", backend: "libero", ...(task ? { task } : {}) },
    teleop: { ...base.teleop, state: "engaged", scale: 1, operator_connected: true },
    recording: { ...base.recording, active: true, episode_index: 0, frames: 10 },
  });
  const task = {
    name: "libero_90/0",
    language: "close the top drawer of the cabinet",
    episode: 0,
    step: 40,
    success: false,
    success_step: -1,
    objects: {},
  };
  applyMessage(s, status(task), 0);
  assert.equal(taskText(s), "task: in progress, step 40 (close the top drawer of the cabinet)");
  assert.ok(hudView(s, 0, 0).lines.includes(taskText(s)));
  applyMessage(s, status({ ...task, step: 130, success: true, success_step: 118 }), 50);
  assert.deepEqual(s.task, { language: task.language, success: true, step: 130, successStep: 118 });
  assert.match(hudView(s, 50, 0).lines.join("|"), /task: SUCCESS at step 118 \(close the top drawer/);
  applyMessage(s, status(undefined), 100);
  assert.equal(s.task, null);
  assert.equal(taskText(s), "");
});

test("stale input says so, with this page's frame rate and the flag that tunes the limit", () => {
  const s = initialState();
  const base = statusVector();
  const teleop = (state: "engaged" | "paused" | "idle", reason: string): ServerMessage => ({
    ...base,
    teleop: { ...base.teleop, state, reason, operator_connected: true },
  });
  s.sendRateHz = 2.5;
  s.frameGapMaxMs = 612;
  applyMessage(s, teleop("engaged", "engaged"), 0);
  assert.equal(staleNotice(s, 0), null);
  applyMessage(s, teleop("paused", "input stale: no tracked hand or controller for 150 ms"), 10);
  const notice = staleNotice(s, 10) ?? "";
  assert.match(notice, /^Paused: input stale: no tracked hand or controller for 150 ms\./);
  assert.match(notice, /renders 2\.5 frames\/s, gaps up to 612 ms/);
  assert.match(notice, /--stale-after-ms 1000/);
  assert.match(hudView(s, 10, 0).lines.join("|"), /input stale at 2\.5 frames\/s: serve with --stale-after-ms/);
  applyMessage(s, teleop("paused", "paused from the REST API"), 20); // another pause: no notice
  assert.equal(staleNotice(s, 20), null);
  // An engage refused because no fresh frame came: the same hint, for a while.
  applyMessage(s, { type: "error", code: "no_input", message: "no tracked hand …" }, 30);
  assert.match(staleNotice(s, 40) ?? "", /^Engage refused: no fresh tracked input\..*--stale-after-ms/);
  assert.equal(staleNotice(s, 30 + NO_INPUT_SHOW_MS), null);
});

test("backoff doubles from 250 ms to at most 4 s with ±20 % jitter", () => {
  assert.equal(backoffDelayMs(0, () => 0.5), 250);
  assert.equal(backoffDelayMs(1, () => 0.5), 500);
  assert.equal(backoffDelayMs(10, () => 0.5), BACKOFF_MAX_MS);
  assert.equal(backoffDelayMs(0, () => 0), 200);
  assert.equal(backoffDelayMs(0, () => 1), 300);
});

test("socket URL follows the page's scheme", () => {
  assert.equal(socketUrl({ protocol: "https:", host: "10.0.0.5:8443" }), "wss://10.0.0.5:8443/ws");
  assert.equal(socketUrl({ protocol: "http:", host: "localhost:8443" }), "ws://localhost:8443/ws");
  const store = new Map<string, string>();
  const storage = { getItem: (k: string) => store.get(k) ?? null, setItem: (k: string, v: string) => void store.set(k, v) };
  assert.equal(
    socketUrl({ protocol: "https:", host: "h:1", search: "?emulate=1&token=a%2Bb" }, storage),
    "wss://h:1/ws?token=a%2Bb",
  );
  // A reload without ?token= still connects with the remembered one.
  assert.equal(socketUrl({ protocol: "https:", host: "h:1", search: "" }, storage), "wss://h:1/ws?token=a%2Bb");
});
