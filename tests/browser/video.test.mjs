// Camera panels end to end: the real server streams the sim Panda's scene and wrist cameras over
// WebRTC to the headset page under the emulated Quest 3; inside the XR session every panel's
// <video> must decode frames at >= 10 fps (counted with requestVideoFrameCallback), the panels must
// be in the XR scene, movable by a pinch-drag and hideable, and the page's latency must reach
// /api/status. Everything runs inside a loopback-only network namespace (`unshare -n`, only `lo`
// up), so no packet can leave 127.0.0.1: this file re-runs itself there.
import { test } from "node:test";
import assert from "node:assert/strict";

import { artifactPath, browserSession, getStatus, TOKEN, waitFor } from "./harness.mjs";
import { INSIDE, testInNetns } from "./netns.mjs";

if (!INSIDE) {
  testInNetns("camera panels decode >= 10 fps inside XR (in a loopback-only namespace)", import.meta.url, 150000);
} else {
  const session = browserSession({
    env: {
      XRTEACH_CAMERAS: "all",
      XRTEACH_CAMERA_SIZE: "256x192",
      XRTEACH_CAMERA_FPS: "20",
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

  /** Decoded frames per panel over `ms`, counted by requestVideoFrameCallback in the page. */
  function countFrames(ms) {
    return session.page.evaluate(async (ms) => {
      // presentedFrames counts every frame handed to the compositor, also those between two
      // callbacks (a busy page runs fewer callbacks than the video has frames).
      const videos = [...document.querySelectorAll("video.xrteach-video")];
      const first = {};
      const last = {};
      const callbacks = {};
      let stop = false;
      for (const v of videos) {
        const name = v.dataset.camera;
        callbacks[name] = 0;
        const cb = (now, meta) => {
          callbacks[name]++;
          if (first[name] === undefined) first[name] = { t: now, n: meta.presentedFrames };
          last[name] = { t: now, n: meta.presentedFrames };
          if (!stop) v.requestVideoFrameCallback(cb);
        };
        v.requestVideoFrameCallback(cb);
      }
      await new Promise((r) => setTimeout(r, ms));
      stop = true;
      const fps = {};
      for (const v of videos) {
        const name = v.dataset.camera;
        const a = first[name];
        const b = last[name];
        fps[name] = a && b && b.t > a.t ? ((b.n - a.n) * 1000) / (b.t - a.t) : 0;
      }
      return { fps, callbacks };
    }, ms);
  }

  test("every camera panel decodes >= 10 fps in the XR session; drag, hide, latency in status", { timeout: 120000 }, async () => {
    try {
      await session.page.goto(`${session.server.base}/?emulate=1&devui=0&token=${TOKEN}`);
      await waitFor("the socket to open", () => session.page.evaluate(() => window.xrteach?.hud.connected));
      await waitFor("Enter XR to be enabled", () => session.page.locator("#enter-xr").isEnabled());
      await session.page.click("#enter-xr");
      await waitFor("the XR session", () => session.page.evaluate(() => window.xrteach.state.xr.active));
      const names = await waitFor(
        "two video panels with frames",
        async () => {
          const panels = await session.page.evaluate(() => window.xrteachVideo?.panels() ?? []);
          return panels.length === 2 && panels.every((p) => p.frames > 5 && p.visible) ? panels.map((p) => p.name) : null;
        },
        30000,
        250,
      );
      assert.deepEqual([...names].sort(), ["scene", "wrist"]);
      assert.equal(await session.page.locator("video.xrteach-video").count(), 2);

      // Inside the XR session: count decoded frames of every panel for 3 s.
      const { fps, callbacks } = await countFrames(3000);
      console.log(`decoded fps per panel: ${JSON.stringify(fps)}, callbacks in 3 s: ${JSON.stringify(callbacks)}`);
      console.log(`receiver stats: ${JSON.stringify(await session.page.evaluate(() => window.xrteachVideo.receiverStats()))}`);
      console.log(`latency debug: ${JSON.stringify(await session.page.evaluate(() => window.xrteachVideo.debug()))}`);
      console.log(`server video status: ${JSON.stringify((await getStatus(session.server.base)).video)}`);
      console.log(`xr: ${JSON.stringify({ sendHz: await session.page.evaluate(() => window.xrteach.hud.sendHz) })}`);
      for (const name of names) assert.ok(fps[name] >= 10, `${name}: ${fps[name]} fps < 10 (${JSON.stringify(fps)})`);
      const panels = await session.page.evaluate(() => window.xrteachVideo.panels());
      const { latencies } = await session.page.evaluate(() => window.xrteachVideo.debug());
      for (const p of panels) {
        assert.equal(p.noSignal, false, `${p.name} shows no signal`);
        // Measured from stamped frames. The clock offset is known to ± half the best ping round
        // trip (over 100 ms on a loaded machine), so a camera a few ms behind can read 0.
        assert.ok((latencies[p.name] ?? []).length > 0, `${p.name}: no latency measured`);
        assert.ok(Number.isFinite(p.latencyP95) && p.latencyP95 >= 0 && p.latencyP95 < 1000, `${p.name} latency ${p.latencyP95}`);
      }
      assert.match(await session.page.evaluate(() => window.xrteachVideo.hudLine()), /scene \d+ fps \d+\/\d+ ms/);
      // The in-XR HUD shows the same line (its last line, while no error is shown).
      await waitFor("the HUD's video line", () => session.page.evaluate(() => window.xrteach.hud.lines.some((l) => /^video: .*scene \d+ fps/.test(l))), 3000);

      // The page's report reaches /api/status.
      const video = await waitFor(
        "page-reported latency in /api/status",
        async () => {
          const v = (await getStatus(session.server.base)).video;
          const ok = v?.viewers === 1 && names.every((n) => v.cameras[n].latency_ms?.p95 > 0 && v.cameras[n].viewers === 1);
          return ok ? v : null;
        },
        8000,
      );
      for (const n of names) assert.ok(video.cameras[n].fps >= 10, `${n} source fps ${video.cameras[n].fps}`);
      assert.deepEqual(video.viewer_codecs, [process.env.XRTEACH_STREAM_CODEC === "h264" ? "H264" : "VP8"]);

      // Pinch-drag the scene panel's bar with the right hand's ray: it follows the hand.
      const moved = await session.page.evaluate(async () => {
        const api = window.xrteachVideo;
        const dev = window.xrteachEmulator.device;
        const hand = dev.hands.right;
        const wait = (ms) => new Promise((r) => setTimeout(r, ms));
        const before = api.panels().find((p) => p.name === "scene").position;
        const target = api.partPoint("scene", "bar", 0.3, 0.5);
        const ray = window.xrteach.debug.targetRay("right");
        // Aim: turn the hand so its target ray passes through the bar point.
        const dir = [target[0] - ray.origin[0], target[1] - ray.origin[1], target[2] - ray.origin[2]];
        const n = Math.hypot(...dir);
        const d = dir.map((x) => x / n);
        const q = quatFromTo([0, 0, -1], d);
        hand.quaternion.set(q[0], q[1], q[2], q[3]);
        await wait(300);
        hand.updatePinchValue(1);
        await wait(300);
        hand.position.set(hand.position.x, hand.position.y + 0.1, hand.position.z);
        await wait(500);
        hand.updatePinchValue(0);
        await wait(300);
        const after = api.panels().find((p) => p.name === "scene").position;
        return { before, after };

        function quatFromTo(a, b) {
          const c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
          const w = 1 + a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
          const l = Math.hypot(c[0], c[1], c[2], w);
          return [c[0] / l, c[1] / l, c[2] / l, w / l];
        }
      });
      console.log(`drag: ${JSON.stringify(moved)}`);
      assert.ok(moved.after[1] - moved.before[1] > 0.05, `the panel did not follow the drag: ${JSON.stringify(moved)}`);

      // Pinch-drag the resize handle: the width follows the hand.
      const resized = await session.page.evaluate(async () => {
        const api = window.xrteachVideo;
        const hand = window.xrteachEmulator.device.hands.right;
        const wait = (ms) => new Promise((r) => setTimeout(r, ms));
        const before = api.panels().find((p) => p.name === "scene").width;
        const target = api.partPoint("scene", "resize");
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
        hand.position.set(hand.position.x + 0.08, hand.position.y, hand.position.z);
        await wait(500);
        hand.updatePinchValue(0);
        await wait(300);
        return { before, after: api.panels().find((p) => p.name === "scene").width };
      });
      console.log(`resize: ${JSON.stringify(resized)}`);
      assert.ok(resized.after - resized.before > 0.05, `the panel did not resize: ${JSON.stringify(resized)}`);

      // Hide and show again.
      await session.page.evaluate(() => window.xrteachVideo.setShown("wrist", false));
      assert.equal((await session.page.evaluate(() => window.xrteachVideo.panels())).find((p) => p.name === "wrist").visible, false);
      await session.page.evaluate(() => window.xrteachVideo.setShown("wrist", true));
      await session.page.screenshot({ path: artifactPath("video-panels.png") });
    } catch (err) {
      await session.page.screenshot({ path: artifactPath("video-failure.png") }).catch(() => {});
      console.log(session.consoleLines.slice(-40).join("\n"));
      console.log(session.server.log().slice(-4000));
      throw err;
    }
  });
}
