/**
 * One panel per camera in the passthrough scene: the video on a quad (three.js VideoTexture), a
 * label bar above it (camera name, fps, capture→display p50/p95, a hide/show button) and a resize
 * handle at the bottom-right corner. Pinch (select) on the bar and drag moves the panel; on the
 * handle, resizes it; on the button, hides the video (the bar stays, to show it again).
 */

import * as THREE from "three";

import type { RayPose } from "./hud";
import type { Feed, VideoClient } from "./video";

export const PANEL_WIDTH_M = 0.36;
const MIN_WIDTH_M = 0.15;
const MAX_WIDTH_M = 1.6;
const LABEL_ASPECT = 8; // label bar width : height
const LABEL_W = 640;
const LABEL_H = LABEL_W / LABEL_ASPECT;
const TOGGLE_U = 0.8; // the bar's right fifth is the hide/show button
const HANDLE_M = 0.035;
const LABEL_REDRAW_MS = 500;

type Part = "bar" | "toggle" | "resize" | "video";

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
}

/** Shared "no signal" picture. */
function noSignalTexture(): THREE.CanvasTexture {
  const c = document.createElement("canvas");
  c.width = 320;
  c.height = 240;
  const g = c.getContext("2d");
  if (g) {
    g.fillStyle = "#1a202c";
    g.fillRect(0, 0, c.width, c.height);
    g.fillStyle = "#a0aec0";
    g.font = "bold 34px system-ui, sans-serif";
    g.textAlign = "center";
    g.textBaseline = "middle";
    g.fillText("no signal", c.width / 2, c.height / 2);
  }
  const t = new THREE.CanvasTexture(c);
  t.colorSpace = THREE.SRGBColorSpace;
  return t;
}

class Panel {
  readonly group = new THREE.Group();
  readonly quad: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  readonly label: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  readonly handle: THREE.Mesh<THREE.PlaneGeometry, THREE.MeshBasicMaterial>;
  private readonly videoTexture: THREE.VideoTexture;
  private readonly canvas = document.createElement("canvas");
  private readonly labelTexture: THREE.CanvasTexture;
  private lastLabel = "";
  private lastLabelMs = -Infinity;
  width = PANEL_WIDTH_M;
  shown = true;
  placed = false;
  noSignal = true;

  constructor(
    readonly feed: Feed,
    private readonly noSignalMap: THREE.Texture,
  ) {
    const aspect = feed.camera.height / Math.max(1, feed.camera.width);
    this.videoTexture = new THREE.VideoTexture(feed.video);
    this.videoTexture.colorSpace = THREE.SRGBColorSpace;
    this.quad = new THREE.Mesh(
      new THREE.PlaneGeometry(1, aspect),
      new THREE.MeshBasicMaterial({ map: noSignalMap, side: THREE.DoubleSide, toneMapped: false }),
    );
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

  get aspect(): number {
    return this.feed.camera.height / Math.max(1, this.feed.camera.width);
  }

  /** Sizes and offsets for the current width (the group origin is the video's centre). */
  layout(): void {
    const w = this.width;
    const h = w * this.aspect;
    this.quad.scale.set(w, w, 1);
    this.quad.visible = this.shown;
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
      this.quad.material.map = noSignal ? this.noSignalMap : this.videoTexture;
      this.quad.material.needsUpdate = true;
    }
    if (nowMs - this.lastLabelMs < LABEL_REDRAW_MS) return;
    const f = this.feed;
    const p50 = f.latencyP50();
    const p95 = f.latencyP95();
    const text = noSignal
      ? `${f.camera.name}  no signal`
      : `${f.camera.name}  ${f.fps(nowMs).toFixed(1)} fps` +
        (Number.isFinite(p50) ? `  ${p50.toFixed(0)}/${p95.toFixed(0)} ms` : "");
    const key = `${text}|${this.shown}`;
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
    g.fillText(`⠿ ${text}`, 14, LABEL_H / 2, LABEL_W * TOGGLE_U - 24);
    g.fillStyle = "#2d3748";
    g.fillRect(LABEL_W * TOGGLE_U, 6, LABEL_W * (1 - TOGGLE_U) - 6, LABEL_H - 12);
    g.fillStyle = "#fff";
    g.textAlign = "center";
    g.fillText(this.shown ? "hide" : "show", LABEL_W * (1 + TOGGLE_U) / 2, LABEL_H / 2);
    g.textAlign = "left";
    this.labelTexture.needsUpdate = true;
  }

  dispose(): void {
    this.videoTexture.dispose();
    this.labelTexture.dispose();
    for (const m of [this.quad, this.label, this.handle]) {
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
  private readonly headPos = new THREE.Vector3(0, 1.6, 0);
  /** Where each camera's panel was, so a reconnect puts it back there. */
  private readonly previous = new Map<
    string,
    { position: THREE.Vector3; quaternion: THREE.Quaternion; width: number; shown: boolean; placed: boolean }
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
      });
      this.object.remove(panel.group);
      panel.dispose();
      this.panels.delete(name);
    }
    for (const feed of feeds) {
      if (this.panels.has(feed.camera.name)) continue;
      const panel = new Panel(feed, this.noSignalMap);
      const old = this.previous.get(feed.camera.name);
      if (old) {
        panel.group.position.copy(old.position);
        panel.group.quaternion.copy(old.quaternion);
        panel.width = old.width;
        panel.shown = old.shown;
        panel.placed = old.placed;
        panel.group.visible = old.placed;
        panel.layout();
      }
      this.panels.set(feed.camera.name, panel);
      this.object.add(panel.group);
    }
    if (this.grab && !this.panels.has(this.grab.panel.feed.camera.name)) this.grab = null;
  }

  /** First placement: a row to the right of straight ahead, 0.7 m away, near eye level. */
  private place(panel: Panel, index: number, headPos: THREE.Vector3, headQuat: THREE.Quaternion): void {
    const forward = TMP.set(0, 0, -1).applyQuaternion(headQuat);
    forward.y = 0;
    if (forward.lengthSq() < 1e-6) forward.set(0, 0, -1);
    forward.normalize();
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
    let i = 0;
    for (const panel of this.panels.values()) {
      if (!panel.placed) this.place(panel, i, headPos, headQuat);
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
    } else {
      const local = g.worldToLocal(point.clone());
      grab.panel.width = Math.min(MAX_WIDTH_M, Math.max(MIN_WIDTH_M, 2 * Math.abs(local.x)));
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
    }));
  }

  /** World point of a panel part (u, v in 0…1 over it), for tests aiming a ray. */
  partPoint(name: string, part: "bar" | "toggle" | "resize" | "video", u = 0.5, v = 0.5): [number, number, number] | null {
    const p = this.panels.get(name);
    if (!p) return null;
    const mesh = part === "resize" ? p.handle : part === "video" ? p.quad : p.label;
    const uu = part === "toggle" ? (1 + TOGGLE_U) / 2 : u;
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
  partPoint(name: string, part: "bar" | "toggle" | "resize" | "video", u?: number, v?: number): [number, number, number] | null;
  setShown(name: string, shown: boolean): void;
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
    hudLine: () => video.hudLine(performance.now()),
    receiverStats: () => video.receiverStats(),
    debug: () => ({
      bestRttMs: video.clock.bestRttMs,
      latencies: Object.fromEntries([...video.feeds].map(([name, f]) => [name, f.latencies.slice(-20)])),
    }),
  };
}
