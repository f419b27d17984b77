// The emulator page as a desktop user meets it (?emulate=1 with @iwer/devui's panels): no empty
// XR box over the help before XR; in XR the page's controls sit above IWER's layers, so a real
// mouse click reaches E-STOP; stale input says so, with the frame rate and --stale-after-ms.
import { test } from "node:test";
import assert from "node:assert/strict";

import { TOKEN, artifactPath, browserSession, getStatus, missingPrerequisite, post, waitFor } from "./harness.mjs";

const skip = missingPrerequisite();
// A long limit, so that engaging works even when a loaded machine renders 1–2 XR frames a second;
// the test then starves the server for longer than it.
const STALE_MS = 3000;
const session = browserSession({ skip, env: { XRTEACH_STALE_AFTER_MS: String(STALE_MS) } });

// In XR the window's animation frames stop (the session's drive the page), so Playwright's
// "stable" wait never ends: the click is forced. It is still a real mouse event at the button's
// centre, hit-tested by the browser: covered by devui's canvas, it would land there and do nothing.
const CLICK_IN_XR = { force: true, timeout: 20000 };

/** The element a click at the centre of `selector` lands on, as "TAG#id". */
function topAt(selector) {
  return session.page.evaluate((sel) => {
    const r = document.querySelector(sel).getBoundingClientRect();
    const top = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
    return top ? `${top.tagName}#${top.id}` : "nothing";
  }, selector);
}

test("emulator mode: help uncovered before XR, E-STOP clickable above IWER in XR, stale input explained", { skip: skip ?? false, timeout: 120000 }, async () => {
  const { page, server } = session;
  await page.setViewportSize({ width: 1280, height: 800 });
  try {
    await page.goto(`${server.base}/?emulate=1&twin=0&token=${TOKEN}`); // devui on: what a user gets
    await waitFor("the socket to open", () => page.evaluate(() => window.xrteach?.hud.connected));
    await waitFor("Enter XR to be enabled", () => page.locator("#enter-xr").isEnabled());

    // Before XR: the XR view is not drawn at all (it was an empty black 480×300 box over the help).
    assert.equal(await page.locator("#xr-canvas").isVisible(), false);
    assert.equal(await topAt(".hint"), "P#");

    // Enter XR with a real click: Playwright clicks only an element that receives the pointer.
    await page.click("#enter-xr", { timeout: 20000 });
    await waitFor("the XR session", () => page.evaluate(() => window.xrteach.state.xr.active));
    // The page marks the body in-xr on its 100 ms overlay tick, so the view shows within it.
    await waitFor("the XR view to show", () => page.locator("#xr-canvas").isVisible(), 2000);
    await waitFor("frames to flow", async () => (await getStatus(server.base)).input.frames_accepted > 5, 30000);
    await page.screenshot({ path: artifactPath("emulator-in-xr.png") });
    for (const id of ["#btn-estop", "#btn-engage", "#btn-record", "#btn-discard", "#btn-precision", "#enter-xr"]) {
      assert.equal(await topAt(id), `BUTTON${id}`, `${id} is under something in XR`);
    }

    // Engage from the page, then starve the server: the page's main thread busy for longer than
    // --stale-after-ms sends no frame, and the server pauses.
    await waitFor(
      "engaged by the page's Engage button",
      async () => {
        if ((await getStatus(server.base)).teleop.state === "engaged") return true;
        await page.click("#btn-engage", CLICK_IN_XR);
        return (await getStatus(server.base)).teleop.state === "engaged";
      },
      15000,
      500,
    );
    await page.evaluate((ms) => {
      const t0 = performance.now();
      while (performance.now() - t0 < ms); // no XR frame, no socket send
    }, STALE_MS + 1500);
    const paused = await waitFor("the stale-input pause", async () => {
      const s = await getStatus(server.base);
      return s.teleop.state === "paused" ? s.teleop : null;
    });
    assert.match(paused.reason, new RegExp(`^input stale: .*${STALE_MS} ms`));
    const notice = page.locator("#stale-notice");
    await waitFor("the page's stale-input notice", () => notice.isVisible());
    const text = await notice.textContent();
    // The server's reason, measured silence and limit (server/session.py), then the page's own.
    assert.match(text, new RegExp(`^Paused: input stale: no tracked hand or controller for \\d+ ms \\(the limit is ${STALE_MS} ms\\)\\.`), text);
    assert.match(text, /This page renders \d+\.\d frames\/s, gaps up to \d+ ms/);
    assert.match(text, /--stale-after-ms 1000/);
    assert.equal(await topAt("#stale-notice"), "P#stale-notice", "the notice is under something in XR");
    await page.screenshot({ path: artifactPath("emulator-stale.png") });

    // E-STOP by mouse, in XR, with devui's panels up: the server e-stops.
    await page.click("#btn-estop", CLICK_IN_XR);
    await waitFor("the server's e-stop", async () => (await getStatus(server.base)).teleop.state === "estopped", 5000);
  } catch (err) {
    console.log(session.consoleLines.slice(-30).join("\n"));
    throw err;
  } finally {
    await post(server.base, "/api/estop/clear");
  }
});
