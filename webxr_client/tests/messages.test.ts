// The page's side of the shared JSON message vectors (tests/data/messages.json): every vector the
// server sends parses and fits the generated types' schema (webxr_client/messages.schema.json, from
// server/messages.py), every client vector fits too, and what the server refuses the schema refuses.
// tests/test_messages.py decodes the same file with the pydantic models.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { resolve } from "node:path";

import { CLIENT_MESSAGE_TYPES, SERVER_MESSAGE_TYPES, parseServerMessage } from "../protocol";
import { applyMessage, initialState } from "../state";
import { statusVector, VECTORS } from "./vectors";

type Schema = { [k: string]: unknown };
const SCHEMA = JSON.parse(
  readFileSync(resolve(process.cwd(), "webxr_client/messages.schema.json"), "utf8"),
) as { $defs: Record<string, Schema> };

function resolveRef(schema: Schema): Schema {
  const ref = schema.$ref;
  if (typeof ref !== "string") return schema;
  const def = SCHEMA.$defs[ref.replace("#/$defs/", "")];
  if (def === undefined) throw new Error(`unknown $ref ${ref}`);
  return def;
}

function typeOk(type: string, value: unknown): boolean {
  switch (type) {
    case "null":
      return value === null;
    case "integer":
      return Number.isInteger(value);
    case "number":
      return typeof value === "number" && Number.isFinite(value);
    case "array":
      return Array.isArray(value);
    case "object":
      return typeof value === "object" && value !== null && !Array.isArray(value);
    default:
      return typeof value === type;
  }
}

/** Where `value` breaks `schema` (the subset of JSON Schema pydantic writes), or null. */
export function mismatch(value: unknown, schema: Schema, at = "$"): string | null {
  const s = resolveRef(schema);
  if ("const" in s && value !== s.const) return `${at}: not ${JSON.stringify(s.const)}`;
  if (Array.isArray(s.enum) && !s.enum.includes(value)) return `${at}: not one of ${JSON.stringify(s.enum)}`;
  const disc = s.discriminator as { propertyName: string; mapping: Record<string, string> } | undefined;
  if (disc !== undefined) {
    const tag = (value as Record<string, unknown> | null)?.[disc.propertyName];
    const ref = typeof tag === "string" ? disc.mapping[tag] : undefined;
    return ref === undefined ? `${at}: unknown ${disc.propertyName} ${String(tag)}` : mismatch(value, { $ref: ref }, at);
  }
  for (const key of ["anyOf", "oneOf"] as const) {
    const options = s[key] as Schema[] | undefined;
    if (options !== undefined && options.every((o) => mismatch(value, o, at) !== null)) return `${at}: fits no ${key} branch`;
  }
  if (typeof s.type === "string" && !typeOk(s.type, value)) return `${at}: not ${s.type}`;
  if (typeof s.minimum === "number" && (value as number) < s.minimum) return `${at}: below ${s.minimum}`;
  if (typeof s.maximum === "number" && (value as number) > s.maximum) return `${at}: above ${s.maximum}`;
  if (Array.isArray(value) && s.items !== undefined) {
    for (const [i, item] of value.entries()) {
      const bad = mismatch(item, s.items as Schema, `${at}[${i}]`);
      if (bad) return bad;
    }
  }
  if (s.type === "object" && typeOk("object", value)) {
    const obj = value as Record<string, unknown>;
    for (const key of (s.required as string[] | undefined) ?? []) if (!(key in obj)) return `${at}.${key}: missing`;
    const props = (s.properties as Record<string, Schema> | undefined) ?? {};
    for (const [key, v] of Object.entries(obj)) {
      const sub = props[key] ?? (typeof s.additionalProperties === "object" ? (s.additionalProperties as Schema) : undefined);
      if (sub === undefined) {
        if (s.additionalProperties === false) return `${at}.${key}: not in the schema`;
        continue;
      }
      const bad = mismatch(v, sub, `${at}.${key}`);
      if (bad) return bad;
    }
  }
  return null;
}

const SERVER = { $ref: "#/$defs/ServerMessage" };
const CLIENT = { $ref: "#/$defs/ClientMessage" };

test("every message type has a vector, and the generated type lists match the schema", () => {
  assert.deepEqual([...new Set(VECTORS.client.map((m) => m.type))].sort(), [...CLIENT_MESSAGE_TYPES].sort());
  assert.deepEqual([...new Set(VECTORS.server.map((m) => m.type))].sort(), [...SERVER_MESSAGE_TYPES].sort());
});

test("every server vector parses unchanged and fits the schema of the generated types", () => {
  for (const vector of VECTORS.server) {
    assert.deepEqual(parseServerMessage(JSON.stringify(vector)), vector);
    assert.equal(mismatch(vector, SERVER), null, vector.type);
  }
  assert.equal(parseServerMessage('{"type":"from_the_future","x":1}'), null, "unknown types are ignored");
});

test("every client vector fits the schema; what the server refuses, the schema refuses", () => {
  for (const vector of VECTORS.client) assert.equal(mismatch(vector, CLIENT), null, vector.type);
  assert.ok(VECTORS.invalid_client.length >= 5);
  for (const { json, error } of VECTORS.invalid_client) {
    assert.notEqual(mismatch(json, CLIENT), null, `${JSON.stringify(json)} (server: ${error})`);
  }
});

test("every REST answer vector fits the schema of its model", () => {
  assert.ok(VECTORS.rest.length >= 7);
  for (const { model, json } of VECTORS.rest) {
    assert.ok(model in SCHEMA.$defs, `${model} is not in messages.schema.json`);
    assert.equal(mismatch(json, { $ref: `#/$defs/${model}` }), null, model);
  }
});

test("the checker catches a status that lost or gained a field", () => {
  const lost = statusVector() as unknown as { teleop: Record<string, unknown> };
  delete lost.teleop.scale;
  assert.equal(mismatch(lost, SERVER), "$.teleop.scale: missing");
  const gained = statusVector() as unknown as { robot: Record<string, unknown> };
  gained.robot.surprise = 1;
  assert.equal(mismatch(gained, SERVER), "$.robot.surprise: not in the schema");
});

test("the page's state takes the real status vector's values", () => {
  const status = statusVector();
  const s = initialState();
  applyMessage(s, status, 0);
  assert.equal(s.teleop, status.teleop.state);
  assert.equal(s.scale, status.teleop.scale);
  assert.equal(s.precisionScale, status.teleop.precision_scale);
  assert.equal(s.role, status.role);
  assert.equal(s.setup, status.robot.setup);
  assert.equal(s.framesAccepted, status.input.frames_accepted);
  assert.equal(s.recording, status.recording.active);
});
