// Session controls: one behaviour for HUD buttons, gestures and DOM buttons.
import { test } from "node:test";
import assert from "node:assert/strict";

import { Actions, ESTOP_CLEAR_LOCKOUT_MS, RECOVER_CONFIRM_MS } from "../actions";
import type { ClientMessage } from "../protocol";
import { applyMessage, initialState } from "../state";

function setup(connected = true) {
  const state = initialState();
  const sent: ClientMessage[] = [];
  let now = 0;
  const actions = new Actions(
    state,
    (m) => {
      if (connected) sent.push(m);
      return connected;
    },
    () => "pick cube",
    () => now,
  );
  return { state, sent, actions, advance: (ms: number) => (now += ms) };
}

test("engage toggles with the server's teleop state; precision toggles the scale", () => {
  const { state, sent, actions } = setup();
  state.teleop = "idle";
  actions.press("engage");
  state.teleop = "engaged";
  actions.press("engage");
  actions.gesture("toggle_precision");
  state.scale = 0.3;
  actions.gesture("toggle_precision");
  assert.deepEqual(sent, [
    { type: "engage" },
    { type: "pause" },
    { type: "scale", scale: 0.3 },
    { type: "scale", scale: 1.0 },
  ]);
});

test("precision switches to the server's --precision-scale once status reports it", () => {
  const { state, sent, actions } = setup();
  applyMessage(state, { type: "status", teleop: { state: "engaged", scale: 1.0, operator_connected: true, precision_scale: 0.2 } } as never, 0);
  actions.press("precision");
  assert.deepEqual(sent, [{ type: "scale", scale: 0.2 }]);
});

test("record starts with the task name, then keeps or discards", () => {
  const { state, sent, actions } = setup();
  assert.equal(actions.press("discard"), null, "nothing to discard while not recording");
  actions.press("record");
  state.recording = true;
  actions.press("record");
  actions.press("discard");
  assert.deepEqual(sent, [
    { type: "record_start", task: "pick cube" },
    { type: "record_stop", keep: true },
    { type: "record_stop", keep: false },
  ]);
});

test("the e-stop button clears only after a lockout, so a double poke cannot release it", () => {
  const { state, sent, actions, advance } = setup();
  state.teleop = "engaged";
  actions.press("estop");
  state.teleop = "estopped";
  advance(ESTOP_CLEAR_LOCKOUT_MS / 2);
  assert.equal(actions.press("estop"), null);
  advance(ESTOP_CLEAR_LOCKOUT_MS);
  actions.press("estop");
  assert.deepEqual(sent, [{ type: "estop" }, { type: "estop_clear" }]);
});

test("while disconnected nothing is queued and the page says so", () => {
  const { state, actions } = setup(false);
  assert.equal(actions.press("engage"), null);
  assert.match(state.message ?? "", /not connected/);
});

test("a robot fault turns Engage into Recover, sent only on a second press within the window", () => {
  const { state, sent, actions, advance } = setup();
  const status = (ok: boolean) =>
    applyMessage(
      state,
      {
        type: "status",
        teleop: { state: "paused", scale: 1.0, operator_connected: true },
        robot: { setup: "fr3", backend: "franka", end_effectors: {}, grippers: {}, health: { ok, fault_text: ok ? null : "reflex: joint 4 torque", last_error: null } },
      } as never,
      0,
    );
  status(false);
  assert.equal(state.robotFault, "reflex: joint 4 torque");
  assert.equal(actions.press("engage"), null); // the first press only asks to confirm
  assert.match(state.message ?? "", /press Recover again/);
  advance(RECOVER_CONFIRM_MS + 1);
  assert.equal(actions.press("engage"), null); // too late: asks again
  advance(500);
  actions.press("engage");
  assert.deepEqual(sent, [{ type: "robot_recover", confirm: true }]);
  status(true);
  assert.equal(state.robotFault, null);
  actions.press("engage");
  assert.deepEqual(sent.at(-1), { type: "engage" });
});
