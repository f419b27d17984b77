/** Tracked hand joints drawn as spheres, one InstancedMesh per hand, coloured by session state. */

import * as THREE from "three";

import { NUM_HAND_JOINTS, POSE_FLOATS, type Side } from "./protocol";
import type { HandLook } from "./state";

export const HAND_COLORS: Record<HandLook, number> = {
  engaged: 0x38d16a,
  idle: 0x9aa0a6,
  rejected: 0xe53e3e,
  estopped: 0xed8936,
};

const MATRIX = new THREE.Matrix4();
const POS = new THREE.Vector3();
const QUAT = new THREE.Quaternion();
const SCALE = new THREE.Vector3();

export class HandsView {
  readonly group = new THREE.Group();
  private readonly meshes: Record<Side, THREE.InstancedMesh>;
  private readonly material = new THREE.MeshBasicMaterial({ color: HAND_COLORS.idle });
  look: HandLook = "idle";

  constructor() {
    const geometry = new THREE.SphereGeometry(1, 12, 8);
    const make = (side: Side) => {
      const mesh = new THREE.InstancedMesh(geometry, this.material, NUM_HAND_JOINTS);
      mesh.name = `hand-${side}`;
      mesh.frustumCulled = false;
      mesh.visible = false;
      this.group.add(mesh);
      return mesh;
    };
    this.meshes = { left: make("left"), right: make("right") };
  }

  /** Joints as wire poses (25 × 7), radii in metres; null hides the hand. */
  update(side: Side, poses: Float32Array | null, radii: Float32Array | null): void {
    const mesh = this.meshes[side];
    if (!poses) {
      mesh.visible = false;
      return;
    }
    for (let j = 0; j < NUM_HAND_JOINTS; j++) {
      const o = j * POSE_FLOATS;
      POS.set(poses[o]!, poses[o + 1]!, poses[o + 2]!);
      QUAT.set(poses[o + 3]!, poses[o + 4]!, poses[o + 5]!, poses[o + 6]!);
      const r = Math.max(0.004, radii ? radii[j]! : 0.008);
      SCALE.set(r, r, r);
      mesh.setMatrixAt(j, MATRIX.compose(POS, QUAT, SCALE));
    }
    mesh.instanceMatrix.needsUpdate = true;
    mesh.visible = true;
  }

  setLook(look: HandLook): void {
    if (look === this.look) return;
    this.look = look;
    this.material.color.setHex(HAND_COLORS[look]);
  }

  isVisible(side: Side): boolean {
    return this.meshes[side].visible;
  }
}
