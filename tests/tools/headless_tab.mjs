// A headless Chromium tab on a dashboard URL (tests and the benchmark), driven over stdin:
//   shot <path>   save a PNG screenshot, answer "shot <path>"
//   wait <ms>     sleep, answer "waited"
//   console       answer "console <JSON list>": every console warning and error and every
//                 uncaught page error so far (e.g. a CSP violation), as "<type>: <text>"
// It answers "ready" once the page's WebGL canvas is up, and closes at end of input.
// Usage: node headless_tab.mjs <url> <chromium> [width] [height]
import { createInterface } from "node:readline";

import { chromium } from "playwright-core";

const [url, executablePath, width = "1024", height = "700"] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath,
  headless: true,
  args: [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
  ],
});
const page = await browser.newPage({ viewport: { width: Number(width), height: Number(height) } });
const logged = [];
page.on("console", (m) => {
  if (m.type() === "error" || m.type() === "warning") logged.push(`${m.type()}: ${m.text()}`);
});
page.on("pageerror", (err) => {
  logged.push(`pageerror: ${err.message}`);
  console.error(`pageerror: ${err.message}`);
});
await page.goto(url, { waitUntil: "load", timeout: 60000 });
await page.waitForSelector("canvas", { timeout: 60000 });
console.log("ready");

for await (const line of createInterface({ input: process.stdin })) {
  const [cmd, arg] = line.trim().split(/\s+/, 2);
  if (cmd === "shot") {
    await page.screenshot({ path: arg });
    console.log(`shot ${arg}`);
  } else if (cmd === "console") {
    console.log(`console ${JSON.stringify(logged)}`);
  } else if (cmd === "wait") {
    await page.waitForTimeout(Number(arg));
    console.log("waited");
  }
}
await browser.close();
