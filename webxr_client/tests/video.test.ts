// The video feeds' pure parts: the capture stamp (same bits as server/cameras/stamp.py), clock sync,
// percentiles and frame rates.
import { test } from "node:test";
import assert from "node:assert/strict";

import {
  ClockSync,
  fovMatchedWidth,
  percentile,
  rateHz,
  readStamp,
  stampBlockSize,
  STAMP_BITS,
  STAMP_BLOCKS,
  STAMP_MODULUS,
  stereoMode,
  unwrapStamp,
} from "../video_stamp";

/** The RGBA strip the page reads, drawn the way the server draws it. */
function strip(value: number, block: number, noise = 0): Uint8ClampedArray {
  const w = STAMP_BLOCKS * block;
  const out = new Uint8ClampedArray(w * block * 4);
  const bits = [1, 0];
  for (let i = STAMP_BITS - 1; i >= 0; i--) bits.push(Math.floor(value / 2 ** i) % 2);
  for (let y = 0; y < block; y++) {
    for (let x = 0; x < w; x++) {
      const on = bits[Math.floor(x / block)] === 1;
      const v = on ? 255 - noise : noise;
      out.set([v, v, v, 255], 4 * (y * w + x));
    }
  }
  return out;
}

test("stamp: read back what the server draws, also through codec noise", () => {
  for (const value of [0, 1, 12345, STAMP_MODULUS - 1, 0xa5a5a5]) {
    assert.equal(readStamp(strip(value, 8), 8), value);
    assert.equal(readStamp(strip(value, 6, 100), 6), value);
  }
  assert.equal(readStamp(new Uint8ClampedArray(STAMP_BLOCKS * 8 * 8 * 4), 8), null); // no markers
  assert.equal(stampBlockSize(640), 8);
  assert.equal(stampBlockSize(160), 6);
});

test("stamp: unwrap near and across the 2^24 ms wrap", () => {
  assert.equal(unwrapStamp(1000, 1040), 1000);
  const now = 5 * STAMP_MODULUS + 20;
  assert.equal(unwrapStamp(STAMP_MODULUS - 30, now), 5 * STAMP_MODULUS - 30);
});

test("clock sync keeps the lowest-RTT offset", () => {
  const c = new ClockSync();
  assert.equal(c.ready, false);
  assert.ok(Number.isNaN(c.toServerMs(0)));
  c.add(100, 140, 10_000 * 1e6); // rtt 40, offset 10000 - 120
  c.add(200, 202, 10_081 * 1e6); // rtt 2, offset 10081 - 201 = 9880
  assert.equal(c.bestRttMs, 2);
  assert.equal(c.toServerMs(300), 300 + 9880);
});

test("percentile and rate", () => {
  assert.equal(percentile([3, 1, 2], 50), 2);
  assert.equal(percentile([0, 10], 95), 9.5);
  assert.ok(Number.isNaN(percentile([], 50)));
  const times = Array.from({ length: 61 }, (_, i) => 1000 + i * (1000 / 30));
  assert.ok(Math.abs(rateHz(times, 3000) - 30) < 0.5);
  assert.ok(rateHz(times, 9000) === 0);
});

test("stereo panels: FOV-matched width and when a feed can be split", () => {
  // 90° at 1 m covers 2 m; the panda scene camera's 69.5° (fovy 55°, 4:3) at 1 m: 1.387 m
  assert.ok(Math.abs(fovMatchedWidth(1, 90) - 2) < 1e-9);
  assert.ok(Math.abs(fovMatchedWidth(1, 69.5) - 1.387) < 0.001);
  assert.ok(Math.abs(fovMatchedWidth(2, 69.5) - 2 * fovMatchedWidth(1, 69.5)) < 1e-9);
  assert.equal(stereoMode([240, 240]), "stereo");
  assert.equal(stereoMode([480, 0]), "mono"); // IWER without stereo: the right view is 0 px wide
  assert.equal(stereoMode([480]), "mono");
  assert.equal(stereoMode([]), "mono");
});
