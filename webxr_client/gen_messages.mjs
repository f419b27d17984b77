// Generates webxr_client/messages.gen.ts from the JSON Schema of server/messages.py
// (webxr_client/messages.schema.json, written by `python -m server.messages --schema`) with
// json-schema-to-typescript. `make messages` runs both steps; tests/test_messages.py fails when the
// checked-in files differ from what the models produce. Usage:
//   node webxr_client/gen_messages.mjs [schema.json] [--stdout]
import { compile } from "json-schema-to-typescript";
import { readFileSync, writeFileSync } from "node:fs";

const args = process.argv.slice(2);
const toStdout = args.includes("--stdout");
const schemaPath = args.find((a) => !a.startsWith("--")) ?? "webxr_client/messages.schema.json";
const schema = JSON.parse(readFileSync(schemaPath, "utf8"));

const banner = `/* Generated from server/messages.py by \`make messages\` (webxr_client/gen_messages.mjs,
 * json-schema-to-typescript). Do not edit: change the pydantic models and regenerate. */`;

// The root is only a container of $defs: emit every definition, and nothing for the root itself.
const { description: _d, ...rest } = schema;
const root = { ...rest, title: "Messages", type: "object", properties: {}, additionalProperties: false };
let ts = await compile(root, "Messages", {
  bannerComment: banner,
  unreachableDefinitions: true,
  additionalProperties: false,
  strictIndexSignatures: true,
  format: true,
  style: { printWidth: 110 },
});
ts = ts.replace(/\nexport interface Messages \{\}\n/, "\n");

const tags = (name) => Object.keys(schema.$defs[name].discriminator.mapping);
ts += `
/** Every \`type\` a client may send (server/messages.py ClientMessage). */
export const CLIENT_MESSAGE_TYPES = ${JSON.stringify(tags("ClientMessage"))} as const;
/** Every \`type\` the server sends (server/messages.py ServerMessage). */
export const SERVER_MESSAGE_TYPES = ${JSON.stringify(tags("ServerMessage"))} as const;
`;

if (toStdout) process.stdout.write(ts);
else writeFileSync("webxr_client/messages.gen.ts", ts);
