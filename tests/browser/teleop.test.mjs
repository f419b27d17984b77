// End to end: the headset page under the emulated Quest 3 (IWER) drives the real server's sim robot.
import { test } from "node:test";
import assert from "node:assert/strict";

import {
  TOKEN,
  artifactPath,
  browserSession,
  getStatus,
  missingPrerequisite,
  post,
  sleep,
  startServer,
  waitFor,
} from "./harness.mjs";

const skip = missingPrerequisite();
const session = browserSession({ skip });

function rightHand(position) {
  return session.page.evaluate(([x, y, z]) => {
    window.xrteachEmulator.device.hands.right.position.set(x, y, z);
  }, position);
}

/** Move the emulated left hand so its index fingertip pokes a HUD button, then take it back. */
async function pokeHudButton(id) {
  await session.page.evaluate(async (id) => {
    const api = window.xrteach.debug;
    const hand = window.xrteachEmulator.device.hands.left;
    const b = api.buttons.find((x) => x.id === id);
    const u = (b.u0 + b.u1) / 2;
    const v = (b.v0 + b.v1) / 2;
    const home = [hand.position.x, hand.position.y, hand.position.z];
    const tip = api.indexTip("left");
    const wait = (ms) => new Promise((r) => setTimeout(r, ms));
    const putTipAt = (p) => hand.position.set(home[0] + p[0] - tip[0], home[1] + p[1] - tip[1], home[2] + p[2] - tip[2]);
    putTipAt(api.hudPoint(u, v, 0.06));
    await wait(300);
    for (let z = 0.05; z >= -0.01; z -= 0.01) {
      putTipAt(api.hudPoint(u, v, z));
      await wait(60);
    }
    await wait(200);
    putTipAt(api.hudPoint(u, v, 0.06));
    await wait(200);
    hand.position.set(...home);
  }, id);
}

test("emulated hands stream, engage, move the end effector 10 cm and pinch the gripper", { skip: skip ?? false, timeout: 90000 }, async (t) => {
  try {
    await session.page.goto(`${session.server.base}/?emulate=1&devui=0&twin=0&token=${TOKEN}`);
    await waitFor("the socket to open", () => session.page.evaluate(() => window.xrteach?.hud.connected));
    await waitFor("Enter XR to be enabled", () => session.page.locator("#enter-xr").isEnabled());
    await session.page.click("#enter-xr");
    await waitFor("the XR session", () => session.page.evaluate(() => window.xrteach.state.xr.active));
    const space = await session.page.evaluate(() => window.xrteach.state.xr);
    assert.equal(space.referenceSpace, "local-floor");
    assert.equal(space.handTracking, true);

    // Put the right hand somewhere comfortable, then let frames flow.
    const start = [0.2, 1.3, -0.35];
    await rightHand(start);
    const s0 = await getStatus(session.server.base);
    const s1 = await waitFor(
      "frames to be accepted",
      async () => {
        const s = await getStatus(session.server.base);
        return s.input.frames_accepted >= s0.input.frames_accepted + 20 ? s : null;
      },
      15000,
    );
    assert.equal(s1.input.frames_rejected, 0, "the server rejects none of our frames");

    // Engage by poking the in-XR HUD's Engage button with the left index finger: the whole client
    // path (HUD hit-testing, JSON on the socket, server session) is under test, not REST.
    await pokeHudButton("engage");
    assert.deepEqual(await session.page.evaluate(() => window.xrteach.hud.lastPress), { id: "engage", by: "poke-left" });
    await waitFor("engaged", async () => (await getStatus(session.server.base)).teleop.state === "engaged", 5000);
    await waitFor("#hud-state = engaged", async () => (await session.page.textContent("#hud-state")) === "engaged", 3000);
    assert.equal(await session.page.evaluate(() => window.xrteach.hud.state), "engaged");
    assert.equal(await session.page.evaluate(() => window.xrteach.hud.handLook), "engaged");
    await sleep(300);
    const before = (await getStatus(session.server.base)).robot.end_effectors.right.position;

    // 10 cm forward (−Z in local-floor), smoothly over about 1 s.
    await session.page.evaluate(async ([x, y, z]) => {
      const hand = window.xrteachEmulator.device.hands.right;
      const t0 = performance.now();
      for (;;) {
        const a = Math.min(1, (performance.now() - t0) / 1000);
        const s = a * a * (3 - 2 * a);
        hand.position.set(x, y, z - 0.1 * s);
        if (a >= 1) break;
        await new Promise((r) => setTimeout(r, 16));
      }
    }, start);
    const moved = await waitFor(
      "the end effector to settle",
      async () => {
        const a = (await getStatus(session.server.base)).robot.end_effectors.right.position;
        await sleep(250);
        const b = (await getStatus(session.server.base)).robot.end_effectors.right.position;
        return Math.hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]) < 0.002 && b[0] - before[0] > 0.05 ? b : null;
      },
      8000,
    );
    const dx = moved[0] - before[0];
    const dy = moved[1] - before[1];
    const dz = moved[2] - before[2];
    t.diagnostic(`end effector moved dx=${dx.toFixed(4)} dy=${dy.toFixed(4)} dz=${dz.toFixed(4)} m`);
    assert.ok(Math.abs(dx - 0.1) < 0.015, `EE x moved ${dx.toFixed(4)} m, want 0.100 ± 0.015`);
    assert.ok(Math.abs(dy) < 0.015 && Math.abs(dz) < 0.015, `EE y/z drifted ${dy.toFixed(4)}/${dz.toFixed(4)} m`);

    // Pinch closes the gripper, release opens it.
    await session.page.evaluate(() => window.xrteachEmulator.device.hands.right.updatePinchValue(1));
    const tPinch = Date.now();
    await waitFor("gripper > 0.8", async () => (await getStatus(session.server.base)).robot.grippers.right > 0.8, 2500);
    t.diagnostic(`gripper closed in ${Date.now() - tPinch} ms`);
    await session.page.evaluate(() => window.xrteachEmulator.device.hands.right.updatePinchValue(0));
    const tRelease = Date.now();
    await waitFor("gripper < 0.2", async () => (await getStatus(session.server.base)).robot.grippers.right < 0.2, 2500);
    t.diagnostic(`gripper opened in ${Date.now() - tRelease} ms`);

    const final = await getStatus(session.server.base);
    const hud = await session.page.evaluate(() => window.xrteach.hud);
    t.diagnostic(
      `server input ${final.input.rate_hz.toFixed(1)} Hz, page sent ${hud.sendHz.toFixed(1)} Hz, ` +
        `pipeline p50 ${final.latency_ms.pipeline_p50} ms p99 ${final.latency_ms.pipeline_p99} ms, ` +
        `accepted ${final.input.frames_accepted} rejected ${final.input.frames_rejected}, ` +
        `longest XR frame gap / frame work in the last second ` +
        `${await session.page.evaluate(() => window.xrteach.state.frameGapMaxMs.toFixed(0) + " / " + window.xrteach.state.frameWorkMaxMs.toFixed(0))} ms`,
    );
    assert.equal(final.input.frames_rejected, 0);
    assert.ok(hud.placed, "the in-XR HUD was placed");
    assert.equal(hud.state, "engaged");
    // panda's task from status robot.task, not solved by this motion: on the HUD as in progress.
    assert.ok(hud.lines.some((l) => /^task: in progress, step \d+ \(put the cube in the bowl\)$/.test(l)), hud.lines.join(" | "));
    await session.page.screenshot({ path: artifactPath("teleop.png") });
  } catch (err) {
    console.log(session.consoleLines.slice(-30).join("\n"));
    if (session.page) console.log("page state:", JSON.stringify(await session.page.evaluate(() => window.xrteach?.state).catch(() => null)));
    if (session.page) console.log("presses:", JSON.stringify(await session.page.evaluate(() => window.xrteach?.hud.presses).catch(() => null)));
    if (session.server) console.log("status:", JSON.stringify((await getStatus(session.server.base).catch(() => null))?.teleop));
    if (session.server) console.log("server log:", session.server.log().slice(-3000));
    if (session.page) await session.page.screenshot({ path: artifactPath("teleop-failure.png") }).catch(() => {});
    throw err;
  }
});

/**
 * Hold a left-hand pose for `ms`, then relax. `finger` is "middle" or "ring": a custom IWER pose (a
 * copy of the relaxed one) with that fingertip moved onto the thumb tip; the index stays away.
 */
async function holdLeftPinch(finger, ms) {
  await session.page.evaluate(
    async ([finger, ms]) => {
      const { device, P_HAND_INPUT } = window.xrteachEmulator;
      const hand = device.hands.left;
      const poses = hand[P_HAND_INPUT].poses;
      const name = `xrteach-${finger}`;
      if (!poses[name]) {
        const base = poses.default;
        const jointTransforms = {};
        for (const [joint, t] of Object.entries(base.jointTransforms)) {
          jointTransforms[joint] = { offsetMatrix: new Float32Array(t.offsetMatrix), radius: t.radius };
        }
        const thumb = jointTransforms["thumb-tip"].offsetMatrix;
        const tip = jointTransforms[`${finger}-finger-tip`].offsetMatrix;
        tip[12] = thumb[12] + 0.004;
        tip[13] = thumb[13];
        tip[14] = thumb[14];
        poses[name] = { jointTransforms, gripOffsetMatrix: base.gripOffsetMatrix };
      }
      hand.poseId = name;
      await new Promise((r) => setTimeout(r, ms));
      hand.poseId = "default";
      await new Promise((r) => setTimeout(r, 300));
    },
    [finger, ms],
  );
}

const teleop = async () => (await getStatus(session.server.base)).teleop;

test("left-hand gestures pause, re-engage and toggle precision; the HUD E-stop holds the robot", { skip: skip ?? false, timeout: 60000 }, async () => {
  // Start engaged. The previous test leaves it so, but on a loaded machine a long gap between
  // emulated XR frames can trip the stale-input pause in between; engaging is not what this tests.
  if ((await teleop()).state !== "engaged") {
    await waitFor("engaged before the gestures", async () => (await post(session.server.base, "/api/teleop/engage")).status === 200, 5000);
  }
  assert.equal((await teleop()).state, "engaged");
  await holdLeftPinch("middle", 900);
  await waitFor("paused by the thumb–middle gesture", async () => (await teleop()).state === "paused", 3000);
  assert.equal(await session.page.evaluate(() => window.xrteach.hud.handLook), "idle");
  await holdLeftPinch("middle", 900);
  await waitFor("engaged again", async () => (await teleop()).state === "engaged", 3000);
  // A short touch (under the 0.5 s hold) must not toggle anything.
  await holdLeftPinch("middle", 150);
  await sleep(500);
  assert.equal((await teleop()).state, "engaged", "a 150 ms pinch is not a gesture");

  await holdLeftPinch("ring", 900);
  await waitFor("precision scale 0.3", async () => Math.abs((await teleop()).scale - 0.3) < 1e-6, 3000);
  await holdLeftPinch("ring", 900);
  await waitFor("scale back to 1.0", async () => Math.abs((await teleop()).scale - 1.0) < 1e-6, 3000);

  await pokeHudButton("estop");
  await waitFor("estopped", async () => (await teleop()).state === "estopped", 3000);
  await waitFor("#hud-state = estopped", async () => (await session.page.textContent("#hud-state")) === "estopped", 3000);
  assert.equal(await session.page.evaluate(() => window.xrteach.hud.handLook), "estopped");
  await sleep(1100); // the clear lockout
  await pokeHudButton("estop");
  await waitFor("idle after clearing the e-stop", async () => (await teleop()).state === "idle", 3000);
});

/** Turn the emulated left hand so its target ray points at HUD point (u, v). */
async function aimLeftRayAt(u, v) {
  await session.page.evaluate(
    async ([u, v]) => {
      const api = window.xrteach.debug;
      const hand = window.xrteachEmulator.device.hands.left;
      const wait = (ms) => new Promise((r) => setTimeout(r, ms));
      for (let i = 0; i < 3; i++) {
        const ray = api.targetRay("left");
        const target = api.hudPoint(u, v, 0);
        const d = ray.direction;
        let e = [target[0] - ray.origin[0], target[1] - ray.origin[1], target[2] - ray.origin[2]];
        const n = Math.hypot(...e);
        e = e.map((x) => x / n);
        // Shortest-arc rotation d → e, applied in the world frame: q' = r * q.
        let r = [d[1] * e[2] - d[2] * e[1], d[2] * e[0] - d[0] * e[2], d[0] * e[1] - d[1] * e[0], 1 + d[0] * e[0] + d[1] * e[1] + d[2] * e[2]];
        const rn = Math.hypot(...r);
        r = r.map((x) => x / rn);
        const q = [hand.quaternion.x, hand.quaternion.y, hand.quaternion.z, hand.quaternion.w];
        const out = [
          r[3] * q[0] + r[0] * q[3] + r[1] * q[2] - r[2] * q[1],
          r[3] * q[1] - r[0] * q[2] + r[1] * q[3] + r[2] * q[0],
          r[3] * q[2] + r[0] * q[1] - r[1] * q[0] + r[2] * q[3],
          r[3] * q[3] - r[0] * q[0] - r[1] * q[1] - r[2] * q[2],
        ];
        hand.quaternion.set(...out);
        await wait(250);
      }
    },
    [u, v],
  );
}

async function leftPinch(value) {
  await session.page.evaluate((v) => window.xrteachEmulator.device.hands.left.updatePinchValue(v), value);
  await sleep(400);
}

test("pinch-ray presses HUD buttons and pinch-dragging the top bar moves the panel", { skip: skip ?? false, timeout: 30000 }, async () => {
  const scale0 = (await teleop()).scale;
  await aimLeftRayAt(0.315, 0.845); // Precision
  await leftPinch(1);
  await leftPinch(0);
  await waitFor("precision toggled by the ray", async () => Math.abs((await teleop()).scale - scale0) > 0.5, 3000);
  const presses = await session.page.evaluate(() => window.xrteach.hud.presses);
  assert.deepEqual(presses.at(-1), { id: "precision", by: "ray-left" });
  await aimLeftRayAt(0.315, 0.845);
  await leftPinch(1);
  await leftPinch(0);
  await waitFor("precision back", async () => Math.abs((await teleop()).scale - scale0) < 1e-6, 3000);

  const centre0 = await session.page.evaluate(() => window.xrteach.debug.hudPoint(0.5, 0.5, 0));
  await aimLeftRayAt(0.5, 0.07); // the drag bar
  await leftPinch(1);
  await session.page.evaluate(async () => {
    const hand = window.xrteachEmulator.device.hands.left;
    const x0 = hand.position.x;
    const t0 = performance.now();
    for (;;) {
      const a = Math.min(1, (performance.now() - t0) / 600);
      hand.position.set(x0 + 0.1 * a, hand.position.y, hand.position.z);
      if (a >= 1) break;
      await new Promise((r) => setTimeout(r, 16));
    }
  });
  await sleep(300);
  await leftPinch(0);
  const centre1 = await session.page.evaluate(() => window.xrteach.debug.hudPoint(0.5, 0.5, 0));
  const dx = centre1[0] - centre0[0];
  assert.ok(Math.abs(dx - 0.1) < 0.03, `the panel moved ${dx.toFixed(3)} m in x, want 0.10 ± 0.03`);
  assert.equal((await session.page.evaluate(() => window.xrteach.hud.presses)).length, presses.length + 1, "dragging pressed no button");
});

test("HUD Record starts an episode and Discard drops it (or the server says recording is not there yet)", { skip: skip ?? false, timeout: 30000 }, async (t) => {
  await pokeHudButton("record");
  const outcome = await waitFor(
    "recording to start or an unknown_type error",
    async () => {
      const s = await getStatus(session.server.base);
      if (s.recording.active) return "recording";
      const err = await session.page.evaluate(() => window.xrteach.state.lastError);
      return err?.code === "unknown_type" ? "unknown_type" : null;
    },
    5000,
  );
  t.diagnostic(`record: ${outcome}`);
  if (outcome === "recording") {
    await waitFor("the HUD to show recording", () => session.page.evaluate(() => window.xrteach.hud.recording), 3000);
    await pokeHudButton("discard");
    await waitFor("recording to stop", async () => !(await getStatus(session.server.base)).recording.active, 5000);
  } else {
    assert.match(await session.page.textContent("#hud-error"), /unknown_type/);
  }
});

test("the page reconnects by itself when the server restarts (no reload)", { skip: skip ?? false, timeout: 60000 }, async () => {
  await session.page.evaluate(() => {
    window.__sameDocument = true;
  });
  const port = session.server.port;
  await session.server.stop();
  await waitFor(
    "the page to notice",
    async () => /unreachable/.test((await session.page.textContent("#hud-connection")) ?? ""),
    5000,
  );
  assert.equal(await session.page.evaluate(() => window.xrteach.hud.connected), false);
  session.server = await startServer(port);
  await waitFor("reconnected", () => session.page.evaluate(() => window.xrteach.hud.connected), 10000);
  const s = await waitFor(
    "frames on the new server",
    async () => {
      const st = await getStatus(session.server.base);
      return st.input.frames_accepted > 10 ? st : null;
    },
    10000,
  );
  assert.equal(s.input.frames_rejected, 0);
  assert.equal(await session.page.evaluate(() => window.__sameDocument === true && window.xrteach.state.xr.active), true);
  await session.page.screenshot({ path: artifactPath("reconnected.png") });
});

test("with controllers instead of hands, frames carry the controller sections", { skip: skip ?? false, timeout: 30000 }, async () => {
  await session.page.close();
  session.page = await session.browser.context.newPage();
  await session.page.goto(`${session.server.base}/?emulate=1&devui=0&twin=0&input=controller&token=${TOKEN}`);
  await waitFor("the socket to open", () => session.page.evaluate(() => window.xrteach?.hud.connected), 10000);
  await session.page.evaluate(() => window.xrteach.enter());
  await waitFor("controller frames", () => session.page.evaluate(() => window.xrteach.state.framesSent > 10), 10000);
  const flags = await session.page.evaluate(() => window.xrteach.state.lastFlags);
  assert.equal(flags, 0b11100, `flags ${flags.toString(2)}: head + both controllers, no hands`);
  await waitFor("the controller notice", () => session.page.evaluate(() => /controllers in use/.test(window.xrteach.state.message ?? "")), 3000);
  const s0 = (await getStatus(session.server.base)).input.frames_accepted;
  await sleep(500);
  assert.ok((await getStatus(session.server.base)).input.frames_accepted > s0, "the server accepts controller frames");
});
