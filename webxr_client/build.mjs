// Builds the headset page (webxr_client/main.ts → static/app.js) and copies Swagger UI for /docs
// (node_modules/swagger-ui-dist → static/swagger/: served by the server, no CDN), or, with
// --tests, the unit tests (webxr_client/tests/*.test.ts → .cache/unit/*.test.mjs) for `node --test`.
import { build } from "esbuild";
import { copyFileSync, mkdirSync, readdirSync, rmSync } from "node:fs";
import { join } from "node:path";

const tests = process.argv.includes("--tests");

if (tests) {
  const dir = "webxr_client/tests";
  rmSync(".cache/unit", { recursive: true, force: true });
  await build({
    entryPoints: readdirSync(dir).filter((f) => f.endsWith(".test.ts")).map((f) => join(dir, f)),
    outdir: ".cache/unit",
    outExtension: { ".js": ".mjs" },
    bundle: true,
    platform: "node",
    format: "esm",
    target: "node20",
    sourcemap: "inline",
    logLevel: "warning",
  });
} else {
  await build({
    entryPoints: ["webxr_client/main.ts"],
    outfile: "static/app.js",
    bundle: true,
    format: "esm",
    target: "es2022",
    minify: true,
    sourcemap: true,
    define: { "process.env.NODE_ENV": '"production"' },
    legalComments: "none",
    logLevel: "warning",
  });
  mkdirSync("static/swagger", { recursive: true });
  for (const file of ["swagger-ui-bundle.js", "swagger-ui.css", "LICENSE", "NOTICE"]) {
    copyFileSync(join("node_modules/swagger-ui-dist", file), join("static/swagger", file));
  }
}
