// The WebRTC browser tests run inside a loopback-only network namespace (`unshare -n`, only `lo`
// up), so no packet can leave 127.0.0.1: each test file re-runs itself there (docs/video.md,
// "Network"). `INSIDE` tells a file which side it is on.
import { spawn, spawnSync } from "node:child_process";
import { join } from "node:path";
import { test } from "node:test";
import assert from "node:assert/strict";
import { fileURLToPath } from "node:url";

import { missingPrerequisite, ROOT } from "./harness.mjs";

const IN_CI = process.env.CI === "true";
export const INSIDE = process.env.XRTEACH_IN_NETNS === "1";
const PYTHON = join(ROOT, ".venv/bin/python");

/** `unshare -n python -m tests.tools.netns` (sets lo up, then execs), or null if impossible. */
function netnsPrefix() {
  for (const flags of [["-n"], ["-rn"]]) {
    const prefix = ["unshare", ...flags, PYTHON, "-m", "tests.tools.netns"];
    const probe = spawnSync(prefix[0], [...prefix.slice(1), "true"], { cwd: ROOT, stdio: "ignore" });
    if (probe.status === 0) return prefix;
  }
  return null;
}

/** The environment of the inner run: marked as inside, and not a sub-run of this test runner. */
function childEnv() {
  const env = { ...process.env, XRTEACH_IN_NETNS: "1" };
  delete env.NODE_TEST_CONTEXT;
  return env;
}

/** Outside the namespace: one test that runs the file `fileUrl` (import.meta.url) inside it and
 * passes when its one test passed there (or skips: no namespace, or no browser; in CI a missing
 * namespace fails). */
export function testInNetns(title, fileUrl, timeoutMs) {
  const skipBase = missingPrerequisite();
  const prefix = skipBase ? null : netnsPrefix();
  let skip = skipBase;
  if (!skip && !prefix) {
    const why = "the WebRTC browser tests need a loopback-only network namespace (unshare -n as root)";
    if (IN_CI) throw new Error(`${why}; CI=true, so this is a failure`);
    console.log(`# SKIP: ${why}`);
    skip = why;
  }
  test(title, { skip: skip ?? false, timeout: timeoutMs }, async () => {
    const self = fileURLToPath(fileUrl);
    const child = spawn(
      prefix[0],
      [...prefix.slice(1), process.execPath, "--test", "--test-reporter=spec", self],
      { cwd: ROOT, env: childEnv(), stdio: ["ignore", "pipe", "pipe"] },
    );
    let out = "";
    child.stdout.on("data", (d) => (out += d));
    child.stderr.on("data", (d) => (out += d));
    const code = await new Promise((r) => child.on("exit", r));
    console.log(out.split("\n").map((l) => `  | ${l}`).join("\n"));
    assert.equal(code, 0, "the test inside the namespace failed (output above)");
    assert.match(out, /ℹ pass 1\b/, "the test inside the namespace did not run");
  });
}
