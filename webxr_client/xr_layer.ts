/** Extra content of the XR scene (the video panels) with its own select handling and frame update. */

import type * as THREE from "three";

import type { RayPose } from "./hud";

export interface XrLayer {
  readonly object: THREE.Object3D;
  /** A select (pinch/trigger) began with this ray; return true when the layer took it. */
  selectStart?(source: XRInputSource, ray: RayPose): boolean;
  selectEnd?(source: XRInputSource): void;
  /** Every XR frame, before rendering. */
  update?(nowMs: number, headPos: THREE.Vector3, headQuat: THREE.Quaternion, rayOf: (source: XRInputSource) => RayPose | null): void;
  /** Every XR frame, before `update`: the widths [px] of the views about to be rendered. */
  setViews?(viewWidths: readonly number[]): void;
  /** Every XR frame, right after rendering (its framebuffer still bound). */
  afterRender?(renderer: THREE.WebGLRenderer): void;
  /** The session ended. */
  reset?(): void;
}
