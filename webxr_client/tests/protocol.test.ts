// The TypeScript encoder reproduces the shared vectors of tests/data/hand_frames.json byte for byte.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { resolve } from "node:path";

import {
  FRAME_BYTES,
  FrameEncoder,
  LAYOUT,
  matrixToPose,
  parseServerMessage,
  type Section,
} from "../protocol";

interface Vector {
  name: string;
  seq: number;
  t_ms: number;
  flags: number;
  head: number[] | null;
  left_hand: number[][] | null;
  right_hand: number[][] | null;
  left_controller: number[] | null;
  right_controller: number[] | null;
  hex: string;
}

const doc = JSON.parse(readFileSync(resolve(process.cwd(), "tests/data/hand_frames.json"), "utf8")) as {
  frame_bytes: number;
  vectors: Vector[];
};
const SECTIONS: Section[] = ["head", "left_hand", "right_hand", "left_controller", "right_controller"];

function hex(buffer: ArrayBuffer): string {
  return Buffer.from(buffer).toString("hex");
}

/** Column-major 4×4 matrix of a wire pose (px py pz qx qy qz qw). */
function poseToMatrix(p: number[]): number[] {
  const [px, py, pz, x, y, z, w] = p as [number, number, number, number, number, number, number];
  return [
    1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
    2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
    2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
    px, py, pz, 1,
  ];
}

test("layout matches the frame size and the shared vectors' frame_bytes", () => {
  assert.equal(doc.frame_bytes, FRAME_BYTES);
  const end = LAYOUT.right_controller[0] + 4 * LAYOUT.right_controller[1];
  assert.equal(end, FRAME_BYTES);
  // Sections are contiguous, in wire order.
  let at = 24;
  for (const name of SECTIONS) {
    assert.equal(LAYOUT[name][0], at, name);
    at += 4 * LAYOUT[name][1];
  }
});

for (const v of doc.vectors) {
  test(`encoder reproduces shared vector ${v.name} byte for byte`, () => {
    const enc = new FrameEncoder();
    // Dirty the buffer first: begin() must clear everything of the previous frame.
    enc.begin(999, 1.0);
    enc.setSection("left_hand", new Array(175).fill(0.5));
    enc.setSection("right_controller", new Array(15).fill(-2));
    enc.begin(v.seq, v.t_ms);
    for (const name of SECTIONS) {
      const value = v[name];
      if (value !== null) enc.setSection(name, value.flat());
    }
    assert.equal(enc.buffer.byteLength, FRAME_BYTES);
    assert.equal(enc.currentFlags, v.flags);
    assert.equal(hex(enc.buffer), v.hex);
  });
}

test("hands encoded from fillPoses matrices match the vectors within float32 rounding", () => {
  const v = doc.vectors.find((x) => x.name === "both_hands_and_head")!;
  const enc = new FrameEncoder();
  enc.begin(v.seq, v.t_ms);
  enc.setSection("head", v.head!);
  for (const side of ["left", "right"] as const) {
    const joints = v[`${side}_hand`]!;
    enc.setHandFromMatrices(side, joints.flatMap(poseToMatrix));
  }
  const expected = Buffer.from(v.hex, "hex");
  const got = new DataView(enc.buffer);
  const exp = new DataView(expected.buffer, expected.byteOffset, expected.byteLength);
  assert.equal(got.getUint32(16, true), v.flags);
  for (let off = 24; off < LAYOUT.left_controller[0]; off += 4) {
    assert.ok(Math.abs(got.getFloat32(off, true) - exp.getFloat32(off, true)) < 2e-6, `offset ${off}`);
  }
});

test("matrixToPose handles every Shepperd branch and returns qw >= 0", () => {
  const cases: number[][] = [
    [0.1, 0.2, 0.3, 0, 0, 0, 1],
    [0, 0, 0, 1, 0, 0, 0], // 180° about x: trace = -1
    [0, 0, 0, 0, 1, 0, 0],
    [0, 0, 0, 0, 0, 1, 0],
    [1, -1, 2, 0.5, -0.5, 0.5, -0.5], // qw < 0 comes back negated
  ];
  for (const pose of cases) {
    const out = new Array<number>(7).fill(0);
    matrixToPose(poseToMatrix(pose), 0, out, 0);
    const sign = pose[6]! < 0 ? -1 : 1;
    for (let i = 0; i < 3; i++) assert.ok(Math.abs(out[i]! - pose[i]!) < 1e-12);
    for (let i = 3; i < 7; i++) assert.ok(Math.abs(out[i]! - sign * pose[i]!) < 1e-9, `${pose} → ${out}`);
    assert.ok(out[6]! >= 0);
  }
});

test("setSection refuses a section of the wrong length", () => {
  const enc = new FrameEncoder();
  enc.begin(0, 0);
  assert.throws(() => enc.setSection("head", [1, 2, 3]), RangeError);
});

test("seq wraps at 2^32 and t_ms is an f64", () => {
  const enc = new FrameEncoder();
  enc.begin(2 ** 32 + 5, 1700000000123.25);
  const view = new DataView(enc.buffer);
  assert.equal(view.getUint32(4, true), 5);
  assert.equal(view.getFloat64(8, true), 1700000000123.25);
  assert.equal(String.fromCharCode(...new Uint8Array(enc.buffer, 0, 4)), "XRH1");
});

test("parseServerMessage accepts typed objects only", () => {
  assert.deepEqual(parseServerMessage('{"type":"ack","request":"engage","state":"engaged"}'), {
    type: "ack",
    request: "engage",
    state: "engaged",
  });
  assert.equal(parseServerMessage("not json"), null);
  assert.equal(parseServerMessage("[1,2]"), null);
  assert.equal(parseServerMessage('{"no":"type"}'), null);
});
