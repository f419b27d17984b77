// The robot twin in the page: the scene GLB loads under the emulated Quest 3, the XRP1 poses move
// it, and after a short teleop the end effector the page draws matches /api/status within 5 mm.
import { test } from "node:test";
import assert from "node:assert/strict";

import {
  artifactPath,
  browserSession,
  getStatus,
  missingPrerequisite,
  post,
  sleep,
  TOKEN,
  waitFor,
} from "./harness.mjs";

const skip = missingPrerequisite();
const session = browserSession({ skip });

const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

test("the twin loads, follows the sim and its end effector matches /api/status within 5 mm", { skip: skip ?? false, timeout: 60000 }, async (t) => {
  try {
    await session.page.goto(`${session.server.base}/?emulate=1&devui=0&token=${TOKEN}`);
    const scene = await (await fetch(`${session.server.base}/api/scene`)).json();
    await waitFor("Enter XR to be enabled", () => session.page.locator("#enter-xr").isEnabled());
    await session.page.click("#enter-xr");
    await waitFor("the XR session", () => session.page.evaluate(() => window.xrteach.state.xr.active));
    const loaded = await waitFor(
      "the twin to load and show poses",
      async () => {
        const info = await session.page.evaluate(() => window.xrteach.debug.twin());
        return info.loaded && info.posesApplied > 0 && info.visible ? info : null;
      },
      20000,
    );
    assert.equal(loaded.error, null);
    assert.equal(loaded.sceneId, scene.scene_id);
    assert.equal(loaded.bodies, scene.bodies.length);
    assert.equal(loaded.nodesFound, scene.bodies.length, "every body of /api/scene is a node of the GLB");
    // Default placement: ahead of the head (the emulator looks along −Z), on the floor.
    assert.ok(loaded.anchor.z < -0.3 && Math.abs(loaded.anchor.y) < 1e-3, JSON.stringify(loaded.anchor));

    // Short synthetic teleop: hand at rest, engage, 8 cm forward. On this shared 2-core machine a
    // SwiftShader stall can trip the server's tracking-loss pause mid-move: then engage again.
    const hand = [0.2, 1.3, -0.35];
    await session.page.evaluate(([x, y, z]) => window.xrteachEmulator.device.hands.right.position.set(x, y, z), hand);
    await sleep(500);
    const eeBefore = (await getStatus(session.server.base)).robot.end_effectors.right.position;
    const messagesBeforeMove = (await session.page.evaluate(() => window.xrteach.debug.twin())).messages;
    const moveStart = Date.now();
    for (let attempt = 0; attempt < 3; attempt++) {
      assert.equal((await post(session.server.base, "/api/teleop/engage")).status, 200);
      await waitFor("engaged", async () => (await getStatus(session.server.base)).teleop.state === "engaged", 5000);
      await sleep(300);
      hand[2] = await session.page.evaluate(async ([x, y, z]) => {
        const h = window.xrteachEmulator.device.hands.right;
        const t0 = performance.now();
        for (;;) {
          const a = Math.min(1, (performance.now() - t0) / 800);
          h.position.set(x, y, z - 0.08 * a * a * (3 - 2 * a));
          if (a >= 1) return z - 0.08;
          await new Promise((r) => setTimeout(r, 16));
        }
      }, hand);
      const movedNow = await waitFor(
        "the arm to follow",
        async () => (await getStatus(session.server.base)).robot.end_effectors.right.position[0] - eeBefore[0] > 0.04,
        3000,
      ).catch(() => false);
      if (movedNow) break;
      const s = await getStatus(session.server.base);
      t.diagnostic(`attempt ${attempt + 1}: teleop ${s.teleop.state} (${JSON.stringify(s.teleop)}); moving again`);
    }
    const ghost = await session.page.evaluate(() => window.xrteach.debug.twin().ghostVisible);
    assert.deepEqual(ghost, [true], "the IK target's ghost shows while engaged");
    const messagesAfterMove = (await session.page.evaluate(() => window.xrteach.debug.twin())).messages;
    const moveMs = Date.now() - moveStart;
    // Compare once the arm has settled (the page's poses are at most a few frames behind).
    await waitFor(
      "the end effector to settle",
      async () => {
        const a = (await getStatus(session.server.base)).robot.end_effectors.right.position;
        await sleep(300);
        const b = (await getStatus(session.server.base)).robot.end_effectors.right.position;
        return dist(a, b) < 0.0005;
      },
      8000,
    );
    let last = null;
    const match = await waitFor(
      "the page's end effector to match /api/status",
      async () => {
        const s = (await getStatus(session.server.base)).robot.end_effectors.right.position;
        const drawn = (await session.page.evaluate(() => window.xrteach.debug.twinEe())).right;
        last = { status: s, drawn, d: dist(s, drawn) };
        return last.d < 0.005 ? last : null;
      },
      8000,
      150,
    );
    t.diagnostic(`end effector: status ${match.status.map((v) => v.toFixed(4))}, drawn ${match.drawn.map((v) => v.toFixed(4))}, ${(match.d * 1000).toFixed(2)} mm`);
    const moved = (await getStatus(session.server.base)).robot.end_effectors.right.position;
    const info = await session.page.evaluate(() => ({ twin: window.xrteach.debug.twin(), workMs: window.xrteach.state.frameWorkMaxMs }));
    const rate = ((messagesAfterMove - messagesBeforeMove) * 1000) / moveMs;
    t.diagnostic(`pose messages while moving: ${rate.toFixed(0)} Hz`);
    t.diagnostic(`twin: ${info.twin.messages} pose messages, GLB loaded in ${info.twin.loadMs.toFixed(0)} ms; frame work max ${info.workMs.toFixed(1)} ms`);
    assert.ok(moved[0] - eeBefore[0] > 0.04, `the arm moved forward: ${eeBefore} → ${moved}`);
    await session.page.screenshot({ path: artifactPath("twin.png") });
  } catch (err) {
    await session.page.screenshot({ path: artifactPath("twin-failure.png") }).catch(() => {});
    console.log(session.consoleLines.slice(-30).join("\n"));
    console.log(session.server.log().slice(-3000));
    throw err;
  }
});

test("a two-hand pinch-drag moves the twin, and the HUD toggle goes miniature, hidden, life-size", { skip: skip ?? false, timeout: 30000 }, async () => {
  assert.equal((await post(session.server.base, "/api/teleop/pause")).status, 200);
  await waitFor("paused", async () => (await session.page.evaluate(() => window.xrteach.state.teleop)) === "paused", 3000);
  const twin = () => session.page.evaluate(() => window.xrteach.debug.twin());
  const hands = (l, r) =>
    session.page.evaluate(([l, r]) => {
      const d = window.xrteachEmulator.device;
      d.hands.left.position.set(...l);
      d.hands.right.position.set(...r);
    }, [l, r]);
  const pinch = (v) =>
    session.page.evaluate((v) => {
      const d = window.xrteachEmulator.device;
      d.hands.left.updatePinchValue(v);
      d.hands.right.updatePinchValue(v);
    }, v);
  await hands([-0.2, 1.2, -0.4], [0.2, 1.2, -0.4]);
  await sleep(300);
  const before = (await twin()).anchor;
  const presses = (await session.page.evaluate(() => window.xrteach.hud.presses)).length;
  await pinch(1);
  await waitFor("the two-hand drag", async () => (await twin()).dragging, 3000);
  for (let k = 1; k <= 10; k++) {
    await hands([-0.2 + 0.02 * k, 1.2, -0.4], [0.2 + 0.02 * k, 1.2, -0.4]);
    await sleep(40);
  }
  await sleep(300);
  await pinch(0);
  await waitFor("the drag to end", async () => !(await twin()).dragging, 3000);
  const after = (await twin()).anchor;
  assert.ok(Math.abs(after.x - before.x - 0.2) < 0.01, `moved ${after.x - before.x} m along x`);
  assert.ok(Math.abs(after.z - before.z) < 0.01 && Math.abs(after.yaw - before.yaw) < 0.02, JSON.stringify({ before, after }));
  assert.equal((await session.page.evaluate(() => window.xrteach.hud.presses)).length, presses, "the pinches pressed no HUD button");

  const modes = [];
  for (let k = 0; k < 3; k++) {
    await session.page.evaluate(() => window.xrteach.press("twin"));
    await sleep(150);
    const info = await twin();
    modes.push([info.mode, info.visible]);
  }
  assert.deepEqual(modes, [["mini", true], ["hidden", false], ["life", true]]);
});
