/**
 * The in-XR HUD: a world-space panel (canvas texture on a plane) with status and five buttons,
 * pressed by index-finger poke or by pinch-ray (select), and moved by pinch-dragging its top bar.
 */

import * as THREE from "three";

import {
  BUTTONS,
  buttonAt,
  DRAG_BAR_V,
  localToUv,
  onDragBar,
  PANEL_HEIGHT_M,
  PANEL_WIDTH_M,
  PokeDetector,
  type ButtonId,
} from "./hud_layout";
import type { Side } from "./protocol";
import { inputsLine } from "./controllers";
import { connectionText, staleNotice, taskText, type ClientState } from "./state";

const CANVAS_W = 1024;
const CANVAS_H = Math.round((CANVAS_W * PANEL_HEIGHT_M) / PANEL_WIDTH_M);
/** Redraw the canvas at most this often [ms]; a texture upload is not free on a headset. */
const REDRAW_MIN_MS = 250;
/** How long the HUD confirms a controller button's action [ms]. */
export const CONFIRM_MS = 2000;

export interface HudView {
  labels: Record<ButtonId, string>;
  lines: string[];
  title: string;
  teleop: string;
  gestureProgress: number;
}

/** What the panel shows, as plain data (also what `window.xrteach.hud` exposes). */
export function hudView(s: ClientState, nowMs: number, gestureProgress: number): HudView {
  const stale = staleNotice(s, nowMs);
  const rec = s.recording ? `recording ep ${s.episodeIndex ?? "?"}: ${s.recordingFrames} frames` : "not recording";
  return {
    title: "xrteach",
    teleop: s.teleop,
    lines: [
      connectionText(s, nowMs),
      s.robotFault !== null
        ? `ROBOT FAULT: ${s.robotFault} (check the robot, press Recover twice)`
        : `teleop: ${s.teleop}${s.homing ? " (homing)" : ""}   scale ${s.scale.toFixed(2)}${s.scale < 0.99 ? " (precision)" : ""}`,
      `input: ${s.serverRateHz.toFixed(0)} Hz at server, ${s.sendRateHz.toFixed(0)} Hz sent, ${s.framesDropped} dropped`,
      `latency p50 ${s.latencyP50.toFixed(1)} ms  p99 ${s.latencyP99.toFixed(1)} ms`,
      rec,
      inputsLine(s.inputs),
      stale !== null
        ? `input stale at ${s.sendRateHz.toFixed(1)} frames/s: serve with --stale-after-ms 1000`
        : s.lastError && nowMs - s.lastError.atMs < 5000
        ? `error ${s.lastError.code}: ${s.lastError.message}`
        : s.controllerAction && nowMs - s.controllerAction.atMs < CONFIRM_MS
          ? s.controllerAction.text
          : s.videoLine,
      taskText(s),
    ],
    labels: {
      engage: s.teleop === "engaged" ? "Pause" : s.robotFault !== null ? "Recover" : "Engage",
      precision: s.scale < 0.99 ? "Scale 1.0" : "Precise 0.3",
      record: s.recording ? "Keep" : "Record",
      discard: "Discard",
      estop: s.teleop === "estopped" ? "Clear stop" : "E-STOP",
      twin: s.twinMode === "life" ? "Twin 1:1" : s.twinMode === "mini" ? "Twin mini" : "Twin off",
    },
    gestureProgress,
  };
}

const TEMP = new THREE.Vector3();
const ORIGIN = new THREE.Vector3();
const DIR = new THREE.Vector3();
const QUAT = new THREE.Quaternion();

export interface RayPose {
  origin: THREE.Vector3;
  direction: THREE.Vector3;
}

export class Hud {
  readonly mesh: THREE.Mesh;
  private readonly canvas = document.createElement("canvas");
  private readonly ctx: CanvasRenderingContext2D;
  private readonly texture: THREE.CanvasTexture;
  private lastKey = "";
  private lastDrawMs = -Infinity;
  private readonly pokes: Record<Side, PokeDetector> = { left: new PokeDetector(), right: new PokeDetector() };
  private drag: { source: XRInputSource; distance: number } | null = null;
  private placed = false;
  /** Last button pressed and how (for tests and the DOM overlay). */
  lastPress: { id: ButtonId; by: string } | null = null;
  /** Every press so far (the last 20), oldest first. */
  readonly presses: { id: ButtonId; by: string }[] = [];

  constructor(private readonly onPress: (id: ButtonId, by: string) => void) {
    this.canvas.width = CANVAS_W;
    this.canvas.height = CANVAS_H;
    this.ctx = this.canvas.getContext("2d")!;
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.texture.colorSpace = THREE.SRGBColorSpace;
    const material = new THREE.MeshBasicMaterial({ map: this.texture, transparent: true, side: THREE.DoubleSide });
    this.mesh = new THREE.Mesh(new THREE.PlaneGeometry(PANEL_WIDTH_M, PANEL_HEIGHT_M), material);
    this.mesh.name = "xrteach-hud";
    this.mesh.visible = false;
  }

  /** First placement: 0.5 m ahead of the head, 0.22 m to its left, a little below eye level. */
  placeInFrontOf(headPos: THREE.Vector3, headQuat: THREE.Quaternion): void {
    const forward = TEMP.set(0, 0, -1).applyQuaternion(headQuat);
    forward.y = 0;
    if (forward.lengthSq() < 1e-6) forward.set(0, 0, -1);
    forward.normalize();
    const left = new THREE.Vector3(forward.z, 0, -forward.x); // forward rotated +90° about +Y
    this.mesh.position.copy(headPos).addScaledVector(forward, 0.5).addScaledVector(left, 0.22);
    this.mesh.position.y = headPos.y - 0.25;
    this.faceTowards(headPos);
    this.placed = true;
    this.mesh.visible = true;
  }

  get isPlaced(): boolean {
    return this.placed;
  }

  reset(): void {
    this.placed = false;
    this.mesh.visible = false;
    this.drag = null;
  }

  private faceTowards(target: THREE.Vector3): void {
    // Turn the panel's +Z (its front) toward the target, yaw only, tilted back a little.
    const dx = target.x - this.mesh.position.x;
    const dz = target.z - this.mesh.position.z;
    this.mesh.rotation.set(-0.35, Math.atan2(dx, dz), 0, "YXZ");
  }

  /** A world point in panel coordinates: u, v over the face and z metres in front of it. */
  panelPoint(world: THREE.Vector3): { u: number; v: number; z: number } {
    const local = this.mesh.worldToLocal(TEMP.copy(world));
    const { u, v } = localToUv(local.x, local.y);
    return { u, v, z: local.z };
  }

  /** World position of panel point (u, v) lifted z metres off its face (for tests and tooling). */
  worldPoint(u: number, v: number, z: number): [number, number, number] {
    this.mesh.updateMatrixWorld();
    const w = this.mesh.localToWorld(new THREE.Vector3((u - 0.5) * PANEL_WIDTH_M, (0.5 - v) * PANEL_HEIGHT_M, z));
    return [w.x, w.y, w.z];
  }

  /** Where a ray meets the panel's plane (u, v and distance), or null when it misses. */
  rayHit(ray: RayPose): { u: number; v: number; distance: number } | null {
    const normal = DIR.set(0, 0, 1).applyQuaternion(this.mesh.getWorldQuaternion(QUAT));
    const denom = normal.dot(ray.direction);
    if (Math.abs(denom) < 1e-6) return null;
    const t = ORIGIN.copy(this.mesh.position).sub(ray.origin).dot(normal) / denom;
    if (t <= 0 || t > 5) return null;
    const hit = ORIGIN.copy(ray.origin).addScaledVector(ray.direction, t);
    const p = this.panelPoint(hit);
    if (p.u < 0 || p.u > 1 || p.v < 0 || p.v > 1) return null;
    return { u: p.u, v: p.v, distance: t };
  }

  /** Per frame: pokes by each index fingertip (world positions, null when not tracked). */
  updatePokes(tips: Record<Side, THREE.Vector3 | null>): void {
    if (!this.mesh.visible) return;
    for (const side of ["left", "right"] as const) {
      const tip = tips[side];
      const id = this.pokes[side].update(tip ? this.panelPoint(tip) : null);
      if (id) this.press(id, `poke-${side}`);
    }
  }

  /** A select (pinch or trigger) began: grab the drag bar, or press a button under the ray. */
  selectStart(source: XRInputSource, ray: RayPose, buttonsAllowed: boolean): void {
    if (!this.mesh.visible) return;
    const hit = this.rayHit(ray);
    if (!hit) return;
    if (onDragBar(hit.u, hit.v)) {
      this.drag = { source, distance: hit.distance };
      return;
    }
    const id = buttonAt(hit.u, hit.v);
    if (id && buttonsAllowed) this.press(id, `ray-${source.handedness}`);
  }

  selectEnd(source: XRInputSource): void {
    if (this.drag?.source === source) this.drag = null;
  }

  /** While dragging, the panel follows the ray at the grab distance and keeps facing the head. */
  updateDrag(rayOf: (source: XRInputSource) => RayPose | null, headPos: THREE.Vector3): void {
    if (!this.drag) return;
    const ray = rayOf(this.drag.source);
    if (!ray) return;
    // The grab point is the drag bar, above the centre; keep the centre below it.
    this.mesh.position.copy(ray.origin).addScaledVector(ray.direction, this.drag.distance);
    this.mesh.position.y -= PANEL_HEIGHT_M * (0.5 - DRAG_BAR_V / 2);
    this.faceTowards(headPos);
  }

  get dragging(): boolean {
    return this.drag !== null;
  }

  private press(id: ButtonId, by: string): void {
    this.lastPress = { id, by };
    this.presses.push(this.lastPress);
    if (this.presses.length > 20) this.presses.shift();
    this.onPress(id, by);
  }

  /** Redraw when what it shows changed (at most 4 times a second). */
  draw(view: HudView, nowMs: number): void {
    const key = JSON.stringify(view);
    if (key === this.lastKey || nowMs - this.lastDrawMs < REDRAW_MIN_MS) return;
    this.lastKey = key;
    this.lastDrawMs = nowMs;
    const c = this.ctx;
    const W = CANVAS_W;
    const H = CANVAS_H;
    c.clearRect(0, 0, W, H);
    c.fillStyle = "rgba(16, 20, 28, 0.86)";
    roundRect(c, 0, 0, W, H, 28);
    c.fill();
    // Drag bar.
    c.fillStyle = "rgba(255, 255, 255, 0.12)";
    roundRect(c, 0, 0, W, H * DRAG_BAR_V, 28);
    c.fill();
    c.fillStyle = "#cfd6e4";
    c.font = "bold 38px system-ui, sans-serif";
    c.textBaseline = "middle";
    c.fillText(`⠿ ${view.title}`, 24, (H * DRAG_BAR_V) / 2);
    c.font = "28px system-ui, sans-serif";
    c.textAlign = "right";
    c.fillText("pinch here to move", W - 24, (H * DRAG_BAR_V) / 2);
    c.textAlign = "left";
    // State badge.
    const badge: Record<string, string> = { engaged: "#1f9d55", paused: "#b7791f", estopped: "#c53030", idle: "#4a5568" };
    c.fillStyle = badge[view.teleop] ?? "#4a5568";
    roundRect(c, W - 260, H * 0.17, 236, 60, 14);
    c.fill();
    c.fillStyle = "#fff";
    c.font = "bold 34px system-ui, sans-serif";
    c.textAlign = "center";
    c.fillText(view.teleop.toUpperCase(), W - 142, H * 0.17 + 30);
    c.textAlign = "left";
    c.font = "30px system-ui, sans-serif";
    view.lines.forEach((line, i) => {
      c.fillStyle = line.startsWith("error") ? "#feb2b2" : line.startsWith("task: SUCCESS") ? "#68d391" : "#e2e8f0";
      c.fillText(line.slice(0, 60), 28, H * 0.2 + 14 + i * 40);
    });
    if (view.gestureProgress > 0) {
      c.fillStyle = "#63b3ed";
      c.fillRect(0, H * 0.69, W * view.gestureProgress, 8);
    }
    for (const b of BUTTONS) {
      const x = b.u0 * W, y = b.v0 * H, w = (b.u1 - b.u0) * W, h = (b.v1 - b.v0) * H;
      c.fillStyle = b.id === "estop" ? "#c53030" : b.id === "record" && view.labels.record === "Keep" ? "#2b6cb0" : "#2d3748";
      roundRect(c, x, y, w, h, 16);
      c.fill();
      c.fillStyle = "#fff";
      c.font = `bold ${b.id === "estop" ? 36 : 30}px system-ui, sans-serif`;
      c.textAlign = "center";
      c.fillText(view.labels[b.id], x + w / 2, y + h / 2);
      c.textAlign = "left";
    }
    this.texture.needsUpdate = true;
  }
}

function roundRect(c: CanvasRenderingContext2D, x: number, y: number, w: number, h: number, r: number): void {
  c.beginPath();
  c.moveTo(x + r, y);
  c.arcTo(x + w, y, x + w, y + h, r);
  c.arcTo(x + w, y + h, x, y + h, r);
  c.arcTo(x, y + h, x, y, r);
  c.arcTo(x, y, x + w, y, r);
  c.closePath();
}
