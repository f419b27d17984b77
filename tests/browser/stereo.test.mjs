// Stereo video end to end (docs/video.md, "Stereo"): the real server streams a synthetic
// side-by-side stereo camera (the middle of the left eye red, of the right eye blue, a capture stamp
// in each half) over WebRTC to the page under the emulated Quest 3. With IWER's single view the
// panel is mono (the left eye's half); with IWER's stereo option (two views, left | right on the
// canvas) the pixel at the panel's centre is red in the left view and blue in the right one, and
// every decoded frame's two stamps are equal. Placement: FOV-matched width at 1 m, nearer, and
// head-locked / world-locked, all pressed on the panel's bar with the emulated hand's pinch ray.
// Runs inside a loopback-only network namespace (tests/browser/netns.mjs).
import { test } from "node:test";
import assert from "node:assert/strict";

import { artifactPath, browserSession, TOKEN, waitFor } from "./harness.mjs";
import { INSIDE, testInNetns } from "./netns.mjs";

const NAME = "synthetic_stereo";

if (!INSIDE) {
  testInNetns("each eye sees its half of a stereo feed (in a loopback-only namespace)", import.meta.url, 210000);
} else {
  const session = browserSession({
    env: {
      XRTEACH_SYNTHETIC_STEREO: "true",
      XRTEACH_SYNTHETIC_CAMERA_SIZE: "256x192",
      XRTEACH_FPS: "20",
      XRTEACH_WEBRTC_LOOPBACK: "true",
    },
    browser: {
      extraArgs: [
        "--allow-loopback-in-peer-connection",
        "--disable-features=WebRtcHideLocalIpsWithMdns",
        "--autoplay-policy=no-user-gesture-required",
      ],
    },
  });

  const panel = () => session.page.evaluate((name) => window.xrteachVideo.panels().find((p) => p.name === name), NAME);
  /** The pixel at the panel's centre in each view of the next rendered frame, once it has `views`
   * views with a panel that shows frames (a loaded machine can make the page reconnect its video). */
  const probe = (views) =>
    waitFor(
      `${views} view(s) showing the panel`,
      async () => {
        const p = await panel();
        if (!p || p.noSignal) return null;
        const samples = await session.page.evaluate((name) => window.xrteachVideo.probeViews(name), NAME);
        return samples.length === views ? samples : null;
      },
      20000,
      200,
    );
  const red = ([r, g, b]) => r > 150 && g < 90 && b < 90;
  const blue = ([r, g, b]) => b > 150 && r < 90 && g < 90;

  /** Pinch with the right hand's ray on a part of the panel's bar. */
  function pressBar(part) {
    return session.page.evaluate(
      async ({ name, part }) => {
        const hand = window.xrteachEmulator.device.hands.right;
        const wait = (ms) => new Promise((r) => setTimeout(r, ms));
        const target = window.xrteachVideo.partPoint(name, part);
        const ray = window.xrteach.debug.targetRay("right");
        const d = [target[0] - ray.origin[0], target[1] - ray.origin[1], target[2] - ray.origin[2]];
        const n = Math.hypot(...d);
        const b = d.map((x) => x / n);
        const a = [0, 0, -1];
        const c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        const w = 1 + a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        const l = Math.hypot(c[0], c[1], c[2], w);
        hand.quaternion.set(c[0] / l, c[1] / l, c[2] / l, w / l);
        await wait(300);
        hand.updatePinchValue(1);
        await wait(300);
        hand.updatePinchValue(0);
        await wait(300);
      },
      { name: NAME, part },
    );
  }

  test("the left view samples the left half, the right view the right half, of one pair", { timeout: 180000 }, async () => {
    try {
      await session.page.goto(`${session.server.base}/?emulate=1&devui=0&token=${TOKEN}`);
      await waitFor("the socket to open", () => session.page.evaluate(() => window.xrteach?.hud.connected));
      await waitFor("Enter XR to be enabled", () => session.page.locator("#enter-xr").isEnabled());
      await session.page.click("#enter-xr");
      await waitFor("the XR session", () => session.page.evaluate(() => window.xrteach.state.xr.active));
      const first = await waitFor(
        "the stereo panel with frames",
        async () => {
          const p = await panel();
          return p && p.frames > 5 && p.visible ? p : null;
        },
        30000,
        250,
      );
      assert.equal(first.stereo, true);
      assert.equal(first.hfovDeg, 60);

      // IWER's default single view: mono, the left eye's half.
      assert.equal(first.mode, "mono");
      assert.equal(await session.page.evaluate(() => window.xrteach.state.xr.active), true);
      const mono = await probe(1);
      console.log(`mono: ${JSON.stringify(mono)}`);
      assert.ok(red(mono[0].rgba), `the single view shows ${mono[0].rgba}, not the left eye's red`);

      // IWER's stereo option: two views, each eye its half.
      await session.page.evaluate(() => (window.xrteachEmulator.device.stereoEnabled = true));
      await waitFor("the panel in stereo", async () => (await panel())?.mode === "stereo", 15000);
      const views = await probe(2);
      console.log(`stereo: ${JSON.stringify(views)}`);
      const [left, right] = [...views].sort((a, b) => a.viewport[0] - b.viewport[0]);
      assert.equal(left.view, 0);
      assert.ok(red(left.rgba), `the left view shows ${left.rgba} at the panel centre, not the left half's red`);
      assert.ok(blue(right.rgba), `the right view shows ${right.rgba} at the panel centre, not the right half's blue`);
      await session.page.screenshot({ path: artifactPath("video-stereo.png") });

      // One pair per frame: both halves carry the same capture stamp.
      const stamped = await waitFor("pairs checked", async () => {
        const p = await panel();
        return p && p.pairsChecked >= 20 ? p : null;
      }, 20000);
      assert.equal(stamped.pairsTorn, 0, `${stamped.pairsTorn} of ${stamped.pairsChecked} frames had two stamps`);

      // Placement: 1 m ahead, as wide as the camera's 60° (2·1·tan 30° = 1.155 m).
      assert.ok(Math.abs(stamped.distance - 1) < 1e-6 && Math.abs(stamped.width - 1.1547) < 0.001, JSON.stringify(stamped));
      await pressBar("near");
      const nearer = await panel();
      assert.ok(Math.abs(nearer.distance - 0.8) < 1e-6, `near: ${JSON.stringify(nearer)}`);
      assert.ok(Math.abs(nearer.width - 0.8 * stamped.width) < 1e-3, `the angular size is kept: ${nearer.width}`);

      // Head-locked: the panel follows the head; world-locked: it stays.
      const moveHead = (dx) =>
        session.page.evaluate(async (dx) => {
          const dev = window.xrteachEmulator.device;
          dev.position.set(dev.position.x + dx, dev.position.y, dev.position.z);
          await new Promise((r) => setTimeout(r, 400));
        }, dx);
      await pressBar("lock");
      assert.equal((await panel()).headLocked, true);
      const before = (await panel()).position;
      await moveHead(0.3);
      const locked = (await panel()).position;
      assert.ok(Math.abs(locked[0] - before[0] - 0.3) < 0.01 && Math.abs(locked[2] - before[2]) < 0.01, JSON.stringify({ before, locked }));
      await pressBar("lock");
      assert.equal((await panel()).headLocked, false);
      await moveHead(-0.3);
      const world = (await panel()).position;
      assert.ok(Math.hypot(world[0] - locked[0], world[2] - locked[2]) < 0.01, JSON.stringify({ locked, world }));
    } catch (err) {
      await session.page.screenshot({ path: artifactPath("video-stereo-failure.png") }).catch(() => {});
      console.log(session.consoleLines.slice(-40).join("\n"));
      console.log(session.server.log().slice(-4000));
      throw err;
    }
  });
}
