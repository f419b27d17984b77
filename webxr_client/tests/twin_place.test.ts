// Twin placement: in front of the head along its heading; two-hand drag moves and turns it.
import { test } from "node:test";
import assert from "node:assert/strict";

import { defaultAnchor, headingOf, TwoHandDrag } from "../twin_place";

const close = (a: number, b: number, eps = 1e-9) => assert.ok(Math.abs(a - b) < eps, `${a} ≠ ${b}`);

test("the default anchor is ahead of and below the head, facing its heading", () => {
  const a = defaultAnchor([0.1, 1.6, 0.2], [0, 0, 0, 1], "life");
  close(a.yaw, 0);
  close(a.x, 0.1);
  close(a.z, 0.2 - 0.5);
  close(a.y, 0);
  // Head turned 90° left (about +Y): forward is −X.
  const s = Math.SQRT1_2;
  close(headingOf([0, s, 0, s]), Math.PI / 2);
  const b = defaultAnchor([0, 1.6, 0], [0, s, 0, s], "mini");
  close(b.x, -0.4);
  close(b.z, 0, 1e-9);
  close(b.y, 1.6 - 0.45);
});

test("two-hand drag carries the anchor with the hands and turns it with them", () => {
  const drag = new TwoHandDrag();
  drag.begin([-0.2, 1, -0.5], [0.2, 1, -0.5], { x: 0, y: 0, z: -1, yaw: 0 });
  const moved = drag.update([-0.1, 1.1, -0.5], [0.3, 1.1, -0.5])!;
  close(moved.x, 0.1);
  close(moved.y, 0.1);
  close(moved.z, -1);
  close(moved.yaw, 0);
  // Turn the hands 90° about their midpoint (counter-clockwise seen from above: about +Y).
  const turned = drag.update([0, 1, -0.3], [0, 1, -0.7])!;
  close(turned.yaw, Math.PI / 2);
  close(turned.x, -0.5); // the anchor 0.5 m ahead of the midpoint swings to its left (−X)
  close(turned.z, -0.5);
  drag.end();
  assert.equal(drag.update([0, 0, 0], [1, 0, 0]), null);
});
