// Shared set-up of the browser end-to-end tests: the real xrteach server on a free 127.0.0.1 port
// and Debian's Chromium (headless, SwiftShader WebGL) driven by playwright-core.
import { spawn } from "node:child_process";
import { randomBytes } from "node:crypto";
import { existsSync, mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";

import { after, before } from "node:test";

import { chromium } from "playwright-core";

export const ROOT = resolve(import.meta.dirname, "../..");
export const CHROMIUM = process.env.CHROMIUM_PATH ?? "/usr/bin/chromium";
export const SERVER_BIN = join(ROOT, ".venv/bin/xrteach");
export const ARTIFACTS = join(ROOT, "artifacts/browser");
const IN_CI = process.env.CI === "true";

/**
 * Why these tests cannot run here, or null when they can. Outside CI a missing part skips them;
 * in CI (CI=true) it is a failure, so a broken CI image never passes silently.
 */
export function missingPrerequisite() {
  const missing = [];
  if (!existsSync(CHROMIUM)) missing.push(`Chromium at ${CHROMIUM} (apt-get install -y chromium)`);
  if (!existsSync(SERVER_BIN)) missing.push(`the server at ${SERVER_BIN} (make install)`);
  if (!existsSync(join(ROOT, "static/app.js"))) missing.push("static/app.js (npm run build)");
  if (missing.length === 0) return null;
  const message = `browser tests need ${missing.join(" and ")}`;
  if (IN_CI) throw new Error(`${message}; CI=true, so this is a failure`);
  console.log(`# SKIP: ${message}`);
  return message;
}

export async function freePort() {
  return await new Promise((resolvePort, reject) => {
    const srv = createServer();
    srv.once("error", reject);
    srv.listen(0, "127.0.0.1", () => {
      const { port } = srv.address();
      srv.close(() => resolvePort(port));
    });
  });
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** The access token the test servers run with: pages get it as ?token=, REST calls as Bearer. */
export const TOKEN = randomBytes(9).toString("base64url");

/** Start `xrteach serve --http` and wait until GET /api/status answers 200 (up to 60 s, as the
 * pytest suite's `start_server` waits: a start takes seconds, longer on a busy machine). */
export async function startServer(port) {
  port ??= await freePort();
  const base = `http://127.0.0.1:${port}`;
  // Headless SwiftShader on a small machine renders 20–40 XR frames a second with occasional gaps
  // past 100 ms (a Quest renders at 72–90 Hz); the server's tracking-loss watchdog (150 ms) would
  // pause mid-test. Give it 400 ms here unless the caller chose a value.
  const datasetDir = mkdtempSync(join(tmpdir(), "xrteach-dataset-"));
  // Episodes recorded by the tests go to a throwaway folder, not the user's ./data.
  const env = {
    XRTEACH_STALE_AFTER_MS: "400",
    XRTEACH_DATASET: datasetDir,
    XRTEACH_TOKEN: TOKEN,
    XRTEACH_CAMERAS: "none", // only the video test (which sets it) renders cameras
    MUJOCO_GL: "egl",
    ...process.env,
  };
  // Same offline default as the Makefile: the shared Menagerie copy beside the checkout, if any.
  const sharedMenagerie = resolve(ROOT, "../shared/menagerie");
  if (!env.MENAGERIE_ROOT && existsSync(sharedMenagerie)) env.MENAGERIE_ROOT = sharedMenagerie;
  const child = spawn(SERVER_BIN, ["serve", "--http", "--host", "127.0.0.1", "--port", String(port), "--no-dashboard"], {
    cwd: ROOT,
    env,
    stdio: ["ignore", "pipe", "pipe"],
  });
  let log = "";
  const keep = (chunk) => {
    log = (log + chunk.toString()).slice(-20000);
  };
  child.stdout.on("data", keep);
  child.stderr.on("data", keep);
  const deadline = Date.now() + 60000;
  while (Date.now() < deadline) {
    if (child.exitCode !== null) throw new Error(`server exited with ${child.exitCode}:\n${log}`);
    try {
      const res = await fetch(`${base}/api/status`);
      if (res.status === 200) break;
    } catch {
      // not listening yet
    }
    await sleep(50);
  }
  if (Date.now() >= deadline) {
    child.kill("SIGKILL");
    throw new Error(`server did not answer /api/status within 60 s:\n${log}`);
  }
  return {
    base,
    port,
    child,
    log: () => log,
    async stop() {
      if (child.exitCode !== null) {
        rmSync(datasetDir, { recursive: true, force: true });
        return;
      }
      const exited = new Promise((r) => child.once("exit", r));
      child.kill("SIGTERM");
      const timeout = sleep(5000).then(() => "timeout");
      if ((await Promise.race([exited, timeout])) === "timeout") {
        child.kill("SIGKILL");
        await exited;
      }
      rmSync(datasetDir, { recursive: true, force: true });
    },
  };
}

/** `extraArgs`: more Chromium flags (the video test's WebRTC-on-loopback ones). */
export async function launchBrowser({ extraArgs = [] } = {}) {
  const userDataDir = mkdtempSync(join(tmpdir(), "xrteach-chromium-"));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    viewport: { width: 640, height: 480 },
    args: [
      "--no-sandbox",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
      "--no-first-run",
      "--disable-quic",
      ...extraArgs,
    ],
  });
  return {
    context,
    async close() {
      await context.close();
      rmSync(userDataDir, { recursive: true, force: true });
    },
  };
}

export async function getStatus(base) {
  const res = await fetch(`${base}/api/status`);
  if (res.status !== 200) throw new Error(`GET /api/status → ${res.status}`);
  return await res.json();
}

export async function post(base, path, body) {
  const res = await fetch(`${base}${path}`, {
    method: "POST",
    headers: { "content-type": "application/json", authorization: `Bearer ${TOKEN}` },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  return { status: res.status, body: await res.json().catch(() => null) };
}

/** Poll `fn` until it returns a truthy value; throws with `what` after `timeoutMs`. */
export async function waitFor(what, fn, timeoutMs = 10000, everyMs = 100) {
  const deadline = Date.now() + timeoutMs;
  let last;
  while (Date.now() < deadline) {
    last = await fn();
    if (last) return last;
    await sleep(everyMs);
  }
  throw new Error(`timed out after ${timeoutMs} ms waiting for ${what} (last: ${JSON.stringify(last)})`);
}

/**
 * The before/after hooks every page test shares: a server, a Chromium and one page whose console
 * lines are kept (print them on failure). Returns the live session: tests use `session.server`,
 * `session.page`, and may replace them (a restarted server, a new page); `after` closes whatever
 * is there then. `env`: XRTEACH_* settings for the server; `browser`: launchBrowser's options.
 */
export function browserSession({ skip = null, env = {}, browser = {} } = {}) {
  const session = { server: null, browser: null, page: null, consoleLines: [] };
  before(async () => {
    if (skip) return;
    Object.assign(process.env, env);
    session.server = await startServer();
    session.browser = await launchBrowser(browser);
    session.page = await session.browser.context.newPage();
    session.page.on("console", (m) => session.consoleLines.push(`${m.type()}: ${m.text()}`));
    session.page.on("pageerror", (e) => session.consoleLines.push(`pageerror: ${e.message}`));
  });
  after(async () => {
    await session.browser?.close();
    await session.server?.stop();
  });
  return session;
}

export function artifactPath(name) {
  mkdirSync(ARTIFACTS, { recursive: true });
  return join(ARTIFACTS, name);
}

export { sleep };
