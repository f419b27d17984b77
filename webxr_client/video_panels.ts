/**
 * One panel per camera in the passthrough scene: the video on a quad (three.js VideoTexture), a
 * label bar above it (camera name, fps, capture→display p50/p95, a hide/show button) and a resize
 * handle at the bottom-right corner. Pinch (select) on the bar and drag moves the panel; on the
 * handle, resizes it; on the button, hides the video (the bar stays, to show it again).
 *
 * A side-by-side stereo feed (docs/video.md, "Stereo") gets one quad per eye on three.js's eye
 * layers (1 = left view only, 2 = right view only), each mapping its half of the one video texture,
 * so each eye sees its own camera; when the frame is rendered to fewer than two views (the
 * emulator's single view, a browser without per-eye views) a layer-0 quad shows the left eye's half
 * to every view (mono). Its bar has three more buttons: nearer, farther (the panel keeps the
 * camera's angular size), and head-locked / world-locked.
 */

import * as THREE from "three";

import type { RayPose } from "./hud";
import type { Feed, VideoClient } from "./video";
import { fovMatchedWidth, stereoMode } from "./video_stamp";

export const PANEL_WIDTH_M = 0.36;
const MIN_WIDTH_M = 0.15;
const MAX_WIDTH_M = 1.6;
/** A stereo panel's first distance [m], and the range of nearer/farther. */
export const STEREO_DISTANCE_M = 1.0;
const STEREO_MIN_DISTANCE_M = 0.4;
const STEREO_MAX_DISTANCE_M = 3.0;
const STEREO_STEP = 1.25; // one press of nearer / farther
const STEREO_MAX_WIDTH_M = 4.0; // a wide-angle camera far away is a big panel
const LABEL_ASPECT = 8; // label bar width : height
const LABEL_W = 640;
const LABEL_H = LABEL_W / LABEL_ASPECT;
const TOGGLE_U = 0.8; // the bar's right fifth is the hide/show button
const HANDLE_M = 0.035;
const LABEL_REDRAW_MS = 500;

type StereoPart = "near" | "far" | "lock";
type Part = "bar" | "toggle" | "resize" | "video";
export type PanelPart = Part | StereoPart;
/** Stereo bar: the text, then nearer, farther, head/world lock (then hide/show at TOGGLE_U). */
const STEREO_BUTTONS: readonly { part: StereoPart; u0: number; u1: number; text: (p: Panel) => string }[] = [
  { part: "near", u0: 0.44, u1: 0.56, text: () => "near" },
  { part: "far", u0: 0.56, u1: 0.68, text: () => "far" },
  { part: "lock", u0: 0.68, u1: TOGGLE_U, text: (p) => (p.headLocked ? "head" : "world") },
];

export interface PanelInfo {
  name: string;
  visible: boolean;
  noSignal: boolean;
  width: number;
  position: [number, number, number];
  frames: number;
  fps: number;
  latencyP50: number;
  latencyP95: number;
  /** Stereo feeds: how it is shown now, its placement, and the pair check of its frames. */
  stereo: boolean;
  mode: "stereo" | "mono";
  headLocked: boolean;
  distance: number;
  hfovDeg: number | null;
  pairsChecked: number;
  pairsTorn: number;
}

/** What one rendered view showed at a panel's centre (tests: which half each eye samples). */
export interface ViewSample {
  view: number;
  viewport: [number, number, number, number];
  pixel: [number, number];
  rgba: [number, number, number, number];
}

/** A plane whose texture coordinates cover u0…u1 of the texture (a stereo frame's half). */
function halfPlane(aspect: number, u0: number, u1: number): THREE.PlaneGeometry {
  const g = new THREE.PlaneGeometry(1, aspect);
  const uv = g.getAttribute("uv") as THREE.BufferAttribute;
  for (let i = 0; i < uv.count; i++) uv.setX(i, u0 + uv.getX(i) * (u1 - u0));
  uv.needsUpdate = true;
  return g;
}

/** Shared "no signal" picture (side by side twice for stereo panels, which show half of it). */
function noSignalTexture(halves = 1): THREE.CanvasTexture {
  const c = document.createElement("canvas");
  c.width = 320 * halves;
  c.height = 240;
  const g = c.getContext("2d");
  if (g) {
    g.fillStyle = "#1a202c";
    g.fillRect(0, 0, c.width, c.height);
    g.fillStyle = "#a0aec0";
    g.font = "bold 34px system-ui, sans-serif";
    g.textAlign = "center";
    g.textBaseline = "middle";
    for (let k = 0; k < halves; k++) g.fillText("no signal", 160 + 320 * k, c.height / 2);
  }
  const t = new THREE.CanvasTexture(c);
  t.colorSpace = THREE.SRGBColorSpace;
  return t;
}

class Panel {
  readonly group = new THREE.Group();
  /** Mono feeds: the video. Stereo feeds: the left eye's half to every view (mono fallback), and
   * always the panel's hit target (the eye quads are on layers the raycaster does not test). */
  readonly quad: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  /** Stereo feeds: the left half on layer 1 (left view only), the right half on layer 2. */
  readonly eyes: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>[] = [];
  readonly label: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  readonly handle: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  private readonly videoTexture: THREE.VideoTexture;
  private readonly canvas = document.createElement("canvas");
  private readonly labelTexture: THREE.CanvasTexture;
  private lastLabel = "";
  private lastLabelMs = -Infinity;
  private readonly material: THREE.MeshBasicMaterial;
  width = PANEL_WIDTH_M;
  shown = true;
  placed = false;
  noSignal = true;
  /** Stereo: each eye its half (two views), or the left half to every view. */
  mode: "stereo" | "mono" = "mono";
  /** Stereo: distance from the head at placement and after nearer/farther [m]. */
  distance = STEREO_DISTANCE_M;
  /** Follows the head (kept at `headOffset`, turned by `headTurn` in the head's frame). */
  headLocked = false;
  readonly headOffset = new THREE.Vector3();
  readonly headTurn = new THREE.Quaternion();

  constructor(
    readonly feed: Feed,
    private readonly noSignalMap: THREE.Texture,
  ) {
    const aspect = this.aspect;
    this.videoTexture = new THREE.VideoTexture(feed.video);
    this.videoTexture.colorSpace = THREE.SRGBColorSpace;
    this.material = new THREE.MeshBasicMaterial({ map: noSignalMap, side: THREE.DoubleSide, toneMapped: false });
    this.quad = new THREE.Mesh(feed.stereo ? halfPlane(aspect, 0, 0.5) : new THREE.PlaneGeometry(1, aspect), this.material);
    if (feed.stereo) {
      for (const [layer, u0] of [
        [1, 0],
        [2, 0.5],
      ] as const) {
        const eye = new THREE.Mesh(halfPlane(aspect, u0, u0 + 0.5), this.material);
        eye.layers.set(layer);
        eye.name = `xrteach-video-${feed.camera.name}-${layer === 1 ? "left" : "right"}`;
        this.eyes.push(eye);
        this.group.add(eye);
      }
    }
    this.canvas.width = LABEL_W;
    this.canvas.height = LABEL_H;
    this.labelTexture = new THREE.CanvasTexture(this.canvas);
    this.labelTexture.colorSpace = THREE.SRGBColorSpace;
    this.label = new THREE.Mesh(
      new THREE.PlaneGeometry(1, 1 / LABEL_ASPECT),
      new THREE.MeshBasicMaterial({ map: this.labelTexture, transparent: true, side: THREE.DoubleSide }),
    );
    this.handle = new THREE.Mesh(
      new THREE.PlaneGeometry(1, 1),
      new THREE.MeshBasicMaterial({ color: 0xed8936, side: THREE.DoubleSide }),
    );
    for (const [mesh, part] of [
      [this.quad, "video"],
      [this.label, "bar"],
      [this.handle, "resize"],
    ] as const) {
      mesh.userData = { panel: this, part };
      this.group.add(mesh);
    }
    this.group.name = `xrteach-video-${feed.camera.name}`;
    this.group.visible = false;
    this.layout();
  }

  /** Height : width of the picture shown (one eye's, for a stereo feed). */
  get aspect(): number {
    const eyeWidth = this.feed.stereo ? this.feed.camera.width / 2 : this.feed.camera.width;
    return this.feed.camera.height / Math.max(1, eyeWidth);
  }

  /** A stereo feed's FOV-matched width at `distance` (null for mono feeds). */
  fovWidth(distance: number): number | null {
    const hfov = this.feed.camera.hfov_deg;
    if (!this.feed.stereo || typeof hfov !== "number") return null;
    return Math.min(STEREO_MAX_WIDTH_M, fovMatchedWidth(distance, hfov));
  }

  get maxWidth(): number {
    return this.feed.stereo ? STEREO_MAX_WIDTH_M : MAX_WIDTH_M;
  }

  /** Sizes and offsets for the current width (the group origin is the video's centre). */
  layout(): void {
    const w = this.width;
    const h = w * this.aspect;
    this.quad.scale.set(w, w, 1);
    const split = this.feed.stereo && this.mode === "stereo";
    this.quad.visible = this.shown && !split;
    for (const eye of this.eyes) {
      eye.scale.set(w, w, 1);
      eye.visible = this.shown && split;
    }
    this.label.scale.set(w, w, 1);
    this.label.position.set(0, h / 2 + w / LABEL_ASPECT / 2 + 0.004, 0);
    this.handle.scale.set(HANDLE_M, HANDLE_M, 1);
    this.handle.position.set(w / 2 - HANDLE_M / 2, -h / 2 + HANDLE_M / 2, 0.002);
    this.handle.visible = this.shown;
  }

  update(nowMs: number): void {
    const noSignal = this.feed.noSignal(nowMs);
    if (noSignal !== this.noSignal) {
      this.noSignal = noSignal;
      this.material.map = noSignal ? this.noSignalMap : this.videoTexture;
      this.material.needsUpdate = true;
    }
    if (nowMs - this.lastLabelMs < LABEL_REDRAW_MS) return;
    const f = this.feed;
    const p50 = f.latencyP50();
    const p95 = f.latencyP95();
    const text = noSignal
      ? `${f.camera.name}  no signal`
      : `${f.camera.name}  ${f.fps(nowMs).toFixed(1)} fps` +
        (Number.isFinite(p50) ? `  ${p50.toFixed(0)}/${p95.toFixed(0)} ms` : "");
    const key = `${text}|${this.shown}|${this.headLocked}|${this.mode}`;
    this.lastLabelMs = nowMs;
    if (key === this.lastLabel) return;
    this.lastLabel = key;
    const g = this.canvas.getContext("2d");
    if (!g) return;
    g.clearRect(0, 0, LABEL_W, LABEL_H);
    g.fillStyle = "rgba(16, 20, 28, 0.86)";
    g.fillRect(0, 0, LABEL_W, LABEL_H);
    g.fillStyle = noSignal ? "#feb2b2" : "#e2e8f0";
    g.font = "bold 34px system-ui, sans-serif";
    g.textBaseline = "middle";
    const textEnd = this.feed.stereo ? STEREO_BUTTONS[0]!.u0 : TOGGLE_U;
    const label = this.feed.stereo ? `${text}  ${this.mode === "stereo" ? "3D" : "2D"}` : text;
    g.fillText(`⠿ ${label}`, 14, LABEL_H / 2, LABEL_W * textEnd - 24);
    if (this.feed.stereo) {
      g.font = "bold 26px system-ui, sans-serif";
      g.textAlign = "center";
      for (const b of STEREO_BUTTONS) {
        g.fillStyle = b.part === "lock" && this.headLocked ? "#2b6cb0" : "#2d3748";
        g.fillRect(LABEL_W * b.u0 + 3, 6, LABEL_W * (b.u1 - b.u0) - 6, LABEL_H - 12);
        g.fillStyle = "#fff";
        g.fillText(b.text(this), (LABEL_W * (b.u0 + b.u1)) / 2, LABEL_H / 2);
      }
      g.font = "bold 34px system-ui, sans-serif";
      g.textAlign = "left";
    }
    g.fillStyle = "#2d3748";
    g.fillRect(LABEL_W * TOGGLE_U, 6, LABEL_W * (1 - TOGGLE_U) - 6, LABEL_H - 12);
    g.fillStyle = "#fff";
    g.textAlign = "center";
    g.fillText(this.shown ? "hide" : "show", LABEL_W * (1 + TOGGLE_U) / 2, LABEL_H / 2);
    g.textAlign = "left";
    this.labelTexture.needsUpdate = true;
  }

  /** The stereo bar button at u, if any. */
  stereoPartAt(u: number): StereoPart | null {
    if (!this.feed.stereo) return null;
    return STEREO_BUTTONS.find((b) => u >= b.u0 && u < b.u1)?.part ?? null;
  }

  dispose(): void {
    this.videoTexture.dispose();
    this.labelTexture.dispose();
    for (const m of [this.quad, this.label, this.handle, ...this.eyes]) {
      m.geometry.dispose();
      m.material.dispose();
    }
  }
}

interface Grab {
  source: XRInputSource;
  panel: Panel;
  mode: "move" | "resize";
  distance: number;
  offset: THREE.Vector3;
}

const TMP = new THREE.Vector3();

export class VideoPanels {
  readonly object = new THREE.Group();
  private panels = new Map<string, Panel>();
  private readonly raycaster = new THREE.Raycaster();
  private grab: Grab | null = null;
  private readonly noSignalMap = noSignalTexture();
  private readonly noSignalStereo = noSignalTexture(2);
  private readonly headPos = new THREE.Vector3(0, 1.6, 0);
  private readonly headQuat = new THREE.Quaternion();
  /** Widths of the views rendered at the last frame [px] (xr.ts), which decide stereo vs mono. */
  private viewWidths: readonly number[] = [];
  private probes: { name: string; resolve: (samples: ViewSample[]) => void }[] = [];
  /** Where each camera's panel was, so a reconnect puts it back there. */
  private readonly previous = new Map<
    string,
    {
      position: THREE.Vector3;
      quaternion: THREE.Quaternion;
      width: number;
      shown: boolean;
      placed: boolean;
      distance: number;
      headLocked: boolean;
      headOffset: THREE.Vector3;
      headTurn: THREE.Quaternion;
    }
  >();

  constructor() {
    this.object.name = "xrteach-video-panels";
  }

  /** The feeds changed (a new offer, or the connection closed). */
  setFeeds(feeds: Feed[]): void {
    const keep = new Set(feeds.map((f) => f.camera.name));
    for (const [name, panel] of this.panels) {
      if (keep.has(name) && panel.feed === feeds.find((f) => f.camera.name === name)) continue;
      this.previous.set(name, {
        position: panel.group.position.clone(),
        quaternion: panel.group.quaternion.clone(),
        width: panel.width,
        shown: panel.shown,
        placed: panel.placed,
        distance: panel.distance,
        headLocked: panel.headLocked,
        headOffset: panel.headOffset.clone(),
        headTurn: panel.headTurn.clone(),
      });
      this.object.remove(panel.group);
      panel.dispose();
      this.panels.delete(name);
    }
    for (const feed of feeds) {
      if (this.panels.has(feed.camera.name)) continue;
      const panel = new Panel(feed, feed.stereo ? this.noSignalStereo : this.noSignalMap);
      panel.mode = stereoMode(this.viewWidths);
      panel.layout();
      const old = this.previous.get(feed.camera.name);
      if (old) {
        panel.group.position.copy(old.position);
        panel.group.quaternion.copy(old.quaternion);
        panel.width = old.width;
        panel.shown = old.shown;
        panel.placed = old.placed;
        panel.distance = old.distance;
        panel.headLocked = old.headLocked;
        panel.headOffset.copy(old.headOffset);
        panel.headTurn.copy(old.headTurn);
        panel.group.visible = old.placed;
        panel.layout();
      }
      this.panels.set(feed.camera.name, panel);
      this.object.add(panel.group);
    }
    if (this.grab && !this.panels.has(this.grab.panel.feed.camera.name)) this.grab = null;
  }

  /** First placement: a row to the right of straight ahead, 0.7 m away, near eye level; a stereo
   * panel straight ahead at eye level, `STEREO_DISTANCE_M` away, as wide as the camera's FOV. */
  private place(panel: Panel, index: number, headPos: THREE.Vector3, headQuat: THREE.Quaternion): void {
    const forward = TMP.set(0, 0, -1).applyQuaternion(headQuat);
    forward.y = 0;
    if (forward.lengthSq() < 1e-6) forward.set(0, 0, -1);
    forward.normalize();
    const fovWidth = panel.fovWidth(panel.distance);
    if (fovWidth !== null) {
      panel.width = fovWidth;
      panel.layout();
      panel.group.position.copy(headPos).addScaledVector(forward, panel.distance);
      panel.group.lookAt(headPos.x, panel.group.position.y, headPos.z);
      panel.placed = true;
      panel.group.visible = true;
      if (panel.headLocked) this.lockToHead(panel, headPos, headQuat);
      return;
    }
    const right = new THREE.Vector3(-forward.z, 0, forward.x);
    panel.group.position
      .copy(headPos)
      .addScaledVector(forward, 0.7)
      .addScaledVector(right, 0.12 + (PANEL_WIDTH_M + 0.04) * (index + 0.5));
    panel.group.position.y = headPos.y - 0.05 - 0.3 * Math.floor(index / 3);
    panel.group.lookAt(headPos.x, panel.group.position.y, headPos.z);
    panel.placed = true;
    panel.group.visible = true;
  }

  /** A select began: grab a bar (move), the handle (resize) or press hide/show. True if ours. */
  selectStart(source: XRInputSource, ray: RayPose): boolean {
    const hit = this.hit(ray);
    if (!hit) return false;
    const { panel, part, point, distance, u } = hit;
    if (part === "bar" && u >= TOGGLE_U) {
      panel.shown = !panel.shown;
      panel.layout();
      return true;
    }
    const stereoPart = part === "bar" ? panel.stereoPartAt(u) : null;
    if (stereoPart) {
      this.stereoPress(panel, stereoPart);
      return true;
    }
    if (part === "video") return true; // swallow: a pinch on the video does nothing else
    this.grab = {
      source,
      panel,
      mode: part === "resize" ? "resize" : "move",
      distance,
      offset: panel.group.position.clone().sub(point),
    };
    return true;
  }

  selectEnd(source: XRInputSource): void {
    if (this.grab?.source === source) this.grab = null;
  }

  /** Nearer / farther (the angular size kept: the width scales with the distance), or the lock. */
  private stereoPress(panel: Panel, part: StereoPart): void {
    const head = this.headPos;
    if (part === "lock") {
      panel.headLocked = !panel.headLocked;
      if (panel.headLocked) this.lockToHead(panel, head, this.headQuat);
      return;
    }
    const want = part === "near" ? panel.distance / STEREO_STEP : panel.distance * STEREO_STEP;
    const distance = Math.min(STEREO_MAX_DISTANCE_M, Math.max(STEREO_MIN_DISTANCE_M, want));
    const k = distance / panel.distance;
    panel.distance = distance;
    panel.width = Math.min(panel.maxWidth, Math.max(MIN_WIDTH_M, panel.width * k));
    panel.layout();
    const g = panel.group;
    g.position.sub(head).multiplyScalar(k).add(head);
    if (panel.headLocked) panel.headOffset.multiplyScalar(k);
  }

  /** Keep the panel where it is now relative to the head (head-locked from here on). */
  private lockToHead(panel: Panel, headPos: THREE.Vector3, headQuat: THREE.Quaternion): void {
    const inv = headQuat.clone().invert();
    panel.headOffset.copy(panel.group.position).sub(headPos).applyQuaternion(inv);
    panel.headTurn.copy(inv).multiply(panel.group.quaternion);
  }

  /** The widths [px] of the views being rendered (xr.ts, every frame): stereo or mono panels. */
  setViews(viewWidths: readonly number[]): void {
    this.viewWidths = viewWidths;
    const mode = stereoMode(viewWidths);
    for (const p of this.panels.values()) {
      if (p.mode === mode) continue;
      p.mode = mode;
      p.layout();
    }
  }

  /** After each render: answer pending `probeViews` with each view's pixel at the panel centre. */
  afterRender(renderer: THREE.WebGLRenderer): void {
    if (this.probes.length === 0) return;
    const probes = this.probes;
    this.probes = [];
    const gl = renderer.getContext();
    const cameras = renderer.xr.isPresenting ? renderer.xr.getCamera().cameras : [];
    for (const probe of probes) {
      const panel = this.panels.get(probe.name);
      const samples: ViewSample[] = [];
      if (panel) {
        panel.group.updateMatrixWorld(true);
        const centre = panel.group.getWorldPosition(new THREE.Vector3());
        cameras.forEach((cam, view) => {
          const vp = cam.viewport;
          if (vp.z <= 0) return;
          const ndc = centre.clone().project(cam);
          const x = Math.round(vp.x + ((ndc.x + 1) / 2) * vp.z);
          const y = Math.round(vp.y + ((ndc.y + 1) / 2) * vp.w);
          const px = new Uint8Array(4);
          gl.readPixels(x, y, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
          samples.push({ view, viewport: [vp.x, vp.y, vp.z, vp.w], pixel: [x, y], rgba: [px[0]!, px[1]!, px[2]!, px[3]!] });
        });
      }
      probe.resolve(samples);
    }
  }

  /** The next rendered frame's pixel at a panel's centre, per view (tests). */
  probeViews(name: string): Promise<ViewSample[]> {
    return new Promise((resolve) => this.probes.push({ name, resolve }));
  }

  private hit(ray: RayPose): { panel: Panel; part: Part; point: THREE.Vector3; distance: number; u: number } | null {
    this.raycaster.set(ray.origin, ray.direction);
    this.raycaster.far = 5;
    const meshes: THREE.Object3D[] = [];
    for (const p of this.panels.values()) {
      if (!p.group.visible) continue;
      meshes.push(p.label);
      if (p.shown) meshes.push(p.handle, p.quad);
    }
    this.object.updateMatrixWorld();
    const hits = this.raycaster.intersectObjects(meshes, false);
    const first = hits[0];
    if (!first) return null;
    const data = first.object.userData as { panel: Panel; part: Part };
    return { panel: data.panel, part: data.part, point: first.point.clone(), distance: first.distance, u: first.uv?.x ?? 0 };
  }

  /** Per XR frame: place new panels, follow a drag, refresh labels and the no-signal state. */
  update(
    nowMs: number,
    headPos: THREE.Vector3,
    headQuat: THREE.Quaternion,
    rayOf: (source: XRInputSource) => RayPose | null,
  ): void {
    this.headPos.copy(headPos);
    this.headQuat.copy(headQuat);
    let i = 0;
    for (const panel of this.panels.values()) {
      if (!panel.placed) this.place(panel, i, headPos, headQuat);
      else if (panel.headLocked && this.grab?.panel !== panel) {
        panel.group.position.copy(panel.headOffset).applyQuaternion(headQuat).add(headPos);
        panel.group.quaternion.copy(headQuat).multiply(panel.headTurn);
      }
      panel.update(nowMs);
      i++;
    }
    const grab = this.grab;
    if (!grab) return;
    const ray = rayOf(grab.source);
    if (!ray) return;
    const point = TMP.copy(ray.origin).addScaledVector(ray.direction, grab.distance);
    const g = grab.panel.group;
    if (grab.mode === "move") {
      g.position.copy(point).add(grab.offset);
      g.lookAt(headPos.x, g.position.y, headPos.z);
      grab.panel.distance = Math.min(STEREO_MAX_DISTANCE_M, Math.max(STEREO_MIN_DISTANCE_M, g.position.distanceTo(headPos)));
      if (grab.panel.headLocked) this.lockToHead(grab.panel, headPos, headQuat);
    } else {
      const local = g.worldToLocal(point.clone());
      grab.panel.width = Math.min(grab.panel.maxWidth, Math.max(MIN_WIDTH_M, 2 * Math.abs(local.x)));
      grab.panel.layout();
    }
  }

  reset(): void {
    this.grab = null;
    this.previous.clear();
    for (const p of this.panels.values()) {
      p.placed = false;
      p.group.visible = false;
    }
  }

  // -- for tests and tooling ----------------------------------------------------------------
  info(nowMs: number): PanelInfo[] {
    return [...this.panels.values()].map((p) => ({
      name: p.feed.camera.name,
      visible: p.group.visible && p.shown,
      noSignal: p.noSignal,
      width: p.width,
      position: [p.group.position.x, p.group.position.y, p.group.position.z],
      frames: p.feed.frames,
      fps: p.feed.fps(nowMs),
      latencyP50: p.feed.latencyP50(),
      latencyP95: p.feed.latencyP95(),
      stereo: p.feed.stereo,
      mode: p.mode,
      headLocked: p.headLocked,
      distance: p.distance,
      hfovDeg: p.feed.camera.hfov_deg ?? null,
      pairsChecked: p.feed.pairsChecked,
      pairsTorn: p.feed.pairsTorn,
    }));
  }

  /** World point of a panel part (u, v in 0…1 over it), for tests aiming a ray. */
  partPoint(name: string, part: PanelPart, u = 0.5, v = 0.5): [number, number, number] | null {
    const p = this.panels.get(name);
    if (!p) return null;
    const mesh = part === "resize" ? p.handle : part === "video" ? p.quad : p.label;
    const button = STEREO_BUTTONS.find((b) => b.part === part);
    const uu = part === "toggle" ? (1 + TOGGLE_U) / 2 : button ? (button.u0 + button.u1) / 2 : u;
    mesh.updateMatrixWorld(true);
    const geo = mesh.geometry.parameters;
    const w = mesh.localToWorld(new THREE.Vector3((uu - 0.5) * geo.width, (0.5 - v) * geo.height, 0));
    return [w.x, w.y, w.z];
  }

  setShown(name: string, shown: boolean): void {
    const p = this.panels.get(name);
    if (!p) return;
    p.shown = shown;
    p.layout();
  }
}

export interface XrteachVideoApi {
  /** Why there is no video, or the peer connection's state. */
  readonly status: string;
  /** One entry per camera panel. */
  panels(): PanelInfo[];
  partPoint(name: string, part: PanelPart, u?: number, v?: number): [number, number, number] | null;
  setShown(name: string, shown: boolean): void;
  /** The next frame's pixel at a panel's centre in each rendered view (which half each eye sees). */
  probeViews(name: string): Promise<ViewSample[]>;
  hudLine(): string;
  /** Diagnostics: the clock's best RTT and each feed's recent latencies [ms]. */
  debug(): { bestRttMs: number; latencies: Record<string, number[]> };
  /** Per camera from the peer connection's getStats: jitter buffer and decode time per frame. */
  receiverStats(): Promise<Record<string, Record<string, number>>>;
}

declare global {
  interface Window {
    xrteachVideo?: XrteachVideoApi;
  }
}

/** `window.xrteachVideo`: the panels and feeds, for tests and the console. */
export function exposeVideoApi(video: VideoClient, panels: VideoPanels): void {
  window.xrteachVideo = {
    get status() {
      return video.status;
    },
    panels: () => panels.info(performance.now()),
    partPoint: (name, part, u, v) => panels.partPoint(name, part, u, v),
    setShown: (name, shown) => panels.setShown(name, shown),
    probeViews: (name) => panels.probeViews(name),
    hudLine: () => video.hudLine(performance.now()),
    receiverStats: () => video.receiverStats(),
    debug: () => ({
      bestRttMs: video.clock.bestRttMs,
      latencies: Object.fromEntries([...video.feeds].map(([name, f]) => [name, f.latencies.slice(-20)])),
    }),
  };
}
