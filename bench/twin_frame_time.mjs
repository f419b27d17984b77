// The page's XR frame rate and frame gaps under headless Chromium + SwiftShader, without and with
// the robot twin (Panda, life-size in front of the head). Prints one JSON object; bench_twin.py runs it.
import { launchBrowser, missingPrerequisite, sleep, startServer, TOKEN, waitFor } from "../tests/browser/harness.mjs";

const why = missingPrerequisite();
if (why) {
  console.log(JSON.stringify({ skipped: why }));
  process.exit(0);
}
const server = await startServer();
const browser = await launchBrowser();
const out = {};
try {
  for (const [name, query] of [["without_twin", "twin=0"], ["with_twin", "twin=1"]]) {
    const page = await browser.context.newPage();
    await page.goto(`${server.base}/?emulate=1&devui=0&token=${TOKEN}&${query}`);
    await waitFor("Enter XR", () => page.locator("#enter-xr").isEnabled());
    await page.click("#enter-xr");
    await waitFor("the XR session", () => page.evaluate(() => window.xrteach.state.xr.active));
    if (query === "twin=1") await waitFor("the twin", () => page.evaluate(() => window.xrteach.debug.twin().visible), 20000);
    await sleep(2000);
    const samples = [];
    for (let k = 0; k < 5; k++) {
      await sleep(1000);
      samples.push(await page.evaluate(() => [window.xrteach.state.sendRateHz, window.xrteach.state.frameGapMaxMs, window.xrteach.state.frameWorkMaxMs]));
    }
    const median = (i) => samples.map((s) => s[i]).sort((a, b) => a - b)[2];
    out[name] = { frames_per_s: +median(0).toFixed(1), frame_gap_max_ms: +median(1).toFixed(1), frame_work_max_ms: +median(2).toFixed(1) };
    await page.close();
  }
} finally {
  await browser.close();
  await server.stop();
}
console.log(JSON.stringify(out));
