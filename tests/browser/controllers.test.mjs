// End to end with IWER's emulated Touch controllers: the page's controller path drives the real
// server's sim robot (thumbstick press engages, grip held = follow, release = hold, trigger = gripper,
// A = precision), and the engage haptic pulse is played on the controller.
import { test } from "node:test";
import assert from "node:assert/strict";

import { TOKEN, artifactPath, browserSession, getStatus, missingPrerequisite, sleep, waitFor } from "./harness.mjs";

const skip = missingPrerequisite();
const session = browserSession({ skip });

const ee = async () => (await getStatus(session.server.base)).robot.end_effectors.right.position;
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

/** The end effector once it stopped moving (< 2 mm over 250 ms). */
async function settled() {
  return await waitFor(
    "the end effector to settle",
    async () => {
      const a = await ee();
      await sleep(250);
      const b = await ee();
      return dist(a, b) < 0.002 ? b : null;
    },
    8000,
  );
}

function button(id, value) {
  return session.page.evaluate(([id, value]) => window.xrteachEmulator.device.controllers.right.updateButtonValue(id, value), [id, value]);
}

/** Move the right controller from `start` by `dz` along z over about `ms` (smoothstep). */
function moveZ(start, dz, ms) {
  return session.page.evaluate(
    async ([x, y, z, dz, ms]) => {
      const c = window.xrteachEmulator.device.controllers.right;
      const t0 = performance.now();
      for (;;) {
        const a = Math.min(1, (performance.now() - t0) / ms);
        c.position.set(x, y, z + dz * a * a * (3 - 2 * a));
        if (a >= 1) break;
        await new Promise((r) => setTimeout(r, 16));
      }
    },
    [...start, dz, ms],
  );
}

test("controllers: stick press engages, grip held follows, release holds, trigger closes the gripper, A toggles precision", { skip: skip ?? false, timeout: 90000 }, async (t) => {
  try {
    await session.page.goto(`${session.server.base}/?emulate=1&devui=0&twin=0&input=controller&token=${TOKEN}`);
    await waitFor("the socket to open", () => session.page.evaluate(() => window.xrteach?.hud.connected));
    await waitFor("Enter XR to be enabled", () => session.page.locator("#enter-xr").isEnabled());
    await session.page.click("#enter-xr");
    await waitFor("the XR session", () => session.page.evaluate(() => window.xrteach.state.xr.active));
    const start = [0.2, 1.2, -0.35];
    await session.page.evaluate(([x, y, z]) => window.xrteachEmulator.device.controllers.right.position.set(x, y, z), start);
    const inputs = await waitFor("the server to see the right controller", async () => {
      const s = await getStatus(session.server.base);
      return s.teleop.inputs?.right?.source === "controller" ? s.teleop.inputs : null;
    });
    assert.equal(inputs.right.clutch, false);

    // Thumbstick press → engage (the page maps it onto the HUD's Engage action).
    await button("thumbstick", 1);
    await waitFor("engaged", async () => (await getStatus(session.server.base)).teleop.state === "engaged", 5000);
    await button("thumbstick", 0);
    await waitFor("the engage pulse", () => session.page.evaluate(() => window.xrteach.state.hapticPulses.some((p) => p.reason === "engage" && p.side === "right")), 3000);
    assert.match((await session.page.evaluate(() => window.xrteach.hud.lines)).join("\n"), /R controller/);

    // Grip not held: moving the controller moves nothing.
    const p0 = await settled();
    await moveZ(start, -0.05, 500);
    assert.ok(dist(await settled(), p0) < 0.002, "without the grip the arm holds");

    // Grip held: 10 cm forward (−Z) → robot +X 10 cm.
    await button("squeeze", 1);
    await waitFor("the clutch", async () => (await getStatus(session.server.base)).teleop.inputs.right.clutch === true, 3000);
    const p1 = await settled();
    await moveZ([start[0], start[1], start[2] - 0.05], -0.1, 1000);
    const p2 = await settled();
    const dx = p2[0] - p1[0];
    t.diagnostic(`grip held: end effector moved dx=${dx.toFixed(4)} dy=${(p2[1] - p1[1]).toFixed(4)} dz=${(p2[2] - p1[2]).toFixed(4)} m`);
    assert.ok(Math.abs(dx - 0.1) < 0.015, `EE x moved ${dx.toFixed(4)} m, want 0.100 ± 0.015`);
    assert.ok(Math.abs(p2[1] - p1[1]) < 0.015 && Math.abs(p2[2] - p1[2]) < 0.015);

    // Released: the controller goes back, the arm stays.
    await button("squeeze", 0);
    await waitFor("the clutch to open", async () => (await getStatus(session.server.base)).teleop.inputs.right.clutch === false, 3000);
    await moveZ([start[0], start[1], start[2] - 0.15], 0.1, 600);
    assert.ok(dist(await settled(), p2) < 0.002, "released grip: the arm holds");

    // Trigger → gripper closure, proportional.
    await button("trigger", 0.8);
    const g = await waitFor("the gripper to close to 0.8", async () => {
      const v = (await getStatus(session.server.base)).robot.grippers.right;
      return Math.abs(v - 0.8) < 0.1 ? v : null;
    }, 4000);
    t.diagnostic(`trigger 0.8 → gripper ${g.toFixed(3)}`);
    await button("trigger", 0);

    // A → precision (scale 0.3), confirmed on the HUD.
    await button("a-button", 1);
    await waitFor("scale 0.3", async () => Math.abs((await getStatus(session.server.base)).teleop.scale - 0.3) < 1e-6, 3000);
    await button("a-button", 0);
    assert.ok((await session.page.evaluate(() => window.xrteach.hud.lines)).some((l) => /right controller: scale/.test(l)));

    const final = await getStatus(session.server.base);
    assert.equal(final.input.frames_rejected, 0);
    assert.equal(final.teleop.state, "engaged");
    await session.page.screenshot({ path: artifactPath("controllers.png") });
  } catch (err) {
    console.log(session.consoleLines.slice(-30).join("\n"));
    if (session.page) console.log("page state:", JSON.stringify(await session.page.evaluate(() => window.xrteach?.state).catch(() => null)));
    if (session.server) console.log("status:", JSON.stringify((await getStatus(session.server.base).catch(() => null))?.teleop));
    if (session.server) console.log("server log:", session.server.log().slice(-3000));
    throw err;
  }
});
