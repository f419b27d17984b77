// The shared JSON message vectors (tests/data/messages.json, made by tests/data/make_messages.py):
// the Python models decode the same file (tests/test_messages.py).
import { readFileSync } from "node:fs";
import { resolve } from "node:path";

import type { ClientMessage, ServerMessage, StatusMessage } from "../protocol";

export interface MessageVectors {
  client: ClientMessage[];
  server: ServerMessage[];
  invalid_client: { json: { type: string }; error: string }[];
  rest: { model: string; json: Record<string, unknown> }[]; // REST answers and their model's name
}

export const VECTORS = JSON.parse(
  readFileSync(resolve(process.cwd(), "tests/data/messages.json"), "utf8"),
) as MessageVectors;

/** A fresh copy of the real status vector (a Panda simulation's), to modify in a test. */
export function statusVector(): StatusMessage {
  const status = VECTORS.server.find((m) => m.type === "status");
  if (status === undefined) throw new Error("tests/data/messages.json has no status vector");
  return structuredClone(status) as StatusMessage;
}
