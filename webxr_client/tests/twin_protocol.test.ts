// The TypeScript decoder reads the shared vectors of tests/data/twin_poses.json back exactly.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { resolve } from "node:path";

import { binaryKind, decodePoses, POSE_HEADER_BYTES, POSE_LAYOUT } from "../twin_protocol";

interface Vector {
  name: string;
  seq: number;
  t_ms: number;
  scene_id: number;
  bodies: number[][];
  targets: (number[] | null)[];
  limits: number[];
  hex: string;
}

const doc = JSON.parse(readFileSync(resolve(process.cwd(), "tests/data/twin_poses.json"), "utf8")) as {
  magic: string;
  header_bytes: number;
  vectors: Vector[];
};

function bufferOf(hex: string): ArrayBuffer {
  const bytes = Buffer.from(hex, "hex");
  return bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
}

test("the layout matches the server's header", () => {
  assert.equal(doc.magic, "XRP1");
  assert.equal(doc.header_bytes, POSE_HEADER_BYTES);
});

for (const v of doc.vectors) {
  test(`decodes ${v.name}`, () => {
    const data = bufferOf(v.hex);
    assert.equal(binaryKind(data), "XRP1");
    const msg = decodePoses(data);
    assert.ok(msg);
    assert.equal(msg.seq, v.seq);
    assert.equal(msg.tMs, v.t_ms);
    assert.equal(msg.sceneId, v.scene_id);
    assert.equal(msg.nBodies, v.bodies.length);
    assert.equal(msg.nArms, v.targets.length);
    assert.deepEqual([...msg.bodies], v.bodies.flat());
    v.targets.forEach((t, i) => {
      assert.equal((msg.targetMask >> i) & 1, t === null ? 0 : 1);
      if (t !== null) assert.deepEqual([...msg.targets.subarray(7 * i, 7 * i + 7)], t);
    });
    assert.deepEqual([...msg.limits], v.limits);
    assert.equal(data.byteLength, POSE_LAYOUT.total(v.bodies.length, v.targets.length));
  });
}

test("refuses other kinds and truncated messages", () => {
  const data = bufferOf(doc.vectors[0]!.hex);
  assert.equal(decodePoses(data.slice(0, data.byteLength - 1)), null);
  const other = new Uint8Array(data.slice(0));
  other.set([88, 82, 72, 49]); // "XRH1"
  assert.equal(decodePoses(other.buffer), null);
  assert.equal(binaryKind(new ArrayBuffer(2)), "");
});
