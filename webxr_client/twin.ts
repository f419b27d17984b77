/**
 * The robot twin: the server's scene GLB (a node per MuJoCo body) moved by the `XRP1` pose stream,
 * anchored in the room, with the IK target as a translucent ghost of the end effector, the
 * workspace box when the target nears it, and a red tint on links near a joint limit.
 *
 * Frames: anchor (local-floor position, yaw, scale) → `ROBOT_TO_XR` (the one place where the MuJoCo
 * world, +Z up, becomes WebXR, +Y up) → body nodes, posed directly with the streamed world poses.
 */

import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

import { decodePoses, TWIN_POSE_FLOATS, type PoseMessage } from "./twin_protocol";
import { defaultAnchor, MODE_SCALE, TwoHandDrag, type Anchor, type TwinMode, type Vec3 } from "./twin_place";

/** Robot frame (+X forward, +Y left, +Z up) → WebXR (+X right, +Y up, −Z forward). */
export const ROBOT_TO_XR = new THREE.Matrix4().set(0, -1, 0, 0, 0, 0, 1, 0, -1, 0, 0, 0, 0, 0, 0, 1);
/** Show the workspace box when a target is this close to one of its faces [m]. */
const WORKSPACE_NEAR_M = 0.05;
const GHOST_COLOR = 0x40e080;
const LIMIT_COLOR = new THREE.Color(0xff2020);

export interface SceneDescription {
  setup: string;
  scene_id: number;
  glb: string;
  bodies: { name: string; static: boolean }[];
  arms: { name: string; body: number; site: { position: number[]; xyzw: number[] }; ghost: number[] }[];
  workspace: { min: number[]; max: number[] };
}

interface Ghost {
  root: THREE.Group;
  arm: SceneDescription["arms"][number];
  parts: { index: number; object: THREE.Object3D }[];
  siteInv: THREE.Matrix4;
}

const M1 = new THREE.Matrix4();
const M2 = new THREE.Matrix4();
const M3 = new THREE.Matrix4();
const V = new THREE.Vector3();
const Q = new THREE.Quaternion();
const ONE = new THREE.Vector3(1, 1, 1);

export class Twin {
  /** Add this to the XR scene. */
  readonly group = new THREE.Group();
  private readonly robot = new THREE.Group(); // the robot frame, under the anchor
  private desc: SceneDescription | null = null;
  private nodes: (THREE.Object3D | null)[] = [];
  private tintable: THREE.MeshLambertMaterial[][] = [];
  private ghosts: Ghost[] = [];
  private workspace: THREE.LineSegments | null = null;
  private latest: PoseMessage | null = null;
  private appliedSeq = -1;
  private lastLimits: Uint8Array | null = null;
  private anchor: Anchor | null = null;
  private userPlaced = false;
  private readonly drag = new TwoHandDrag();
  mode: TwinMode = "life";
  error: string | null = null;
  messages = 0;
  posesApplied = 0;
  loadMs = 0;

  constructor(private readonly base = "") {
    this.group.name = "twin-anchor";
    this.robot.name = "twin-robot-frame";
    this.robot.matrixAutoUpdate = false;
    this.robot.matrix.copy(ROBOT_TO_XR);
    this.group.add(this.robot);
    this.group.visible = false;
  }

  get loaded(): boolean {
    return this.desc !== null;
  }

  get sceneId(): number | null {
    return this.desc?.scene_id ?? null;
  }

  /** Fetch /api/scene and its GLB (same origin); a failure leaves no twin and says why. */
  async load(): Promise<void> {
    const t0 = performance.now();
    try {
      const res = await fetch(`${this.base}/api/scene`);
      if (!res.ok) throw new Error(`GET /api/scene → ${res.status}`);
      const desc = (await res.json()) as SceneDescription;
      const gltf = await new GLTFLoader().loadAsync(`${this.base}${desc.glb}`);
      this.build(desc, gltf.scene);
      this.loadMs = performance.now() - t0;
      this.error = null;
    } catch (err) {
      this.error = `twin: ${err instanceof Error ? err.message : String(err)}`;
    }
  }

  private build(desc: SceneDescription, root: THREE.Object3D): void {
    this.robot.clear();
    this.robot.add(root);
    this.nodes = desc.bodies.map((b) => root.getObjectByName(b.name) ?? null);
    // Lambert instead of the GLB's PBR materials: far cheaper per pixel (a headset's GPU budget, and
    // SwiftShader in the tests), and one material per link so a tint stays on that link.
    this.tintable = this.nodes.map((node) => {
      const mats: THREE.MeshLambertMaterial[] = [];
      node?.children.forEach((child) => {
        const mesh = child as THREE.Mesh;
        const pbr = mesh.material as THREE.MeshStandardMaterial;
        if (!mesh.isMesh || !pbr.isMeshStandardMaterial) return;
        const mat = new THREE.MeshLambertMaterial({
          color: pbr.color,
          opacity: pbr.opacity,
          transparent: pbr.transparent,
          depthWrite: pbr.depthWrite,
        });
        pbr.dispose();
        mesh.material = mat;
        mats.push(mat);
      });
      return mats;
    });
    const ghostMaterial = new THREE.MeshBasicMaterial({ color: GHOST_COLOR, transparent: true, opacity: 0.35, depthWrite: false });
    this.ghosts = desc.arms.map((arm) => {
      const ghostRoot = new THREE.Group();
      ghostRoot.name = `ghost-${arm.name}`;
      ghostRoot.visible = false;
      const parts = arm.ghost.map((index) => {
        const part = new THREE.Group();
        part.matrixAutoUpdate = false;
        this.nodes[index]?.children.forEach((child) => {
          const mesh = child as THREE.Mesh;
          if (!mesh.isMesh) return;
          const copy = new THREE.Mesh(mesh.geometry, ghostMaterial);
          copy.position.copy(mesh.position);
          copy.quaternion.copy(mesh.quaternion);
          copy.scale.copy(mesh.scale);
          part.add(copy);
        });
        ghostRoot.add(part);
        return { index, object: part as THREE.Object3D };
      });
      const [sx, sy, sz] = arm.site.position as [number, number, number];
      const [qx, qy, qz, qw] = arm.site.xyzw as [number, number, number, number];
      const siteInv = new THREE.Matrix4().compose(V.set(sx, sy, sz), Q.set(qx, qy, qz, qw), ONE).invert();
      this.robot.add(ghostRoot);
      return { root: ghostRoot, arm, parts, siteInv };
    });
    const [x0, y0, z0] = desc.workspace.min as [number, number, number];
    const [x1, y1, z1] = desc.workspace.max as [number, number, number];
    const box = new THREE.BoxGeometry(x1 - x0, y1 - y0, z1 - z0);
    this.workspace = new THREE.LineSegments(new THREE.EdgesGeometry(box), new THREE.LineBasicMaterial({ color: 0xffd040 }));
    this.workspace.position.set((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2);
    this.workspace.visible = false;
    this.robot.add(this.workspace);
    this.desc = desc;
    this.appliedSeq = -1;
  }

  /** A binary `XRP1` message from the socket: keep the newest; applied at the next frame. */
  onMessage(data: ArrayBuffer): void {
    const msg = decodePoses(data);
    if (!msg) return;
    this.messages++;
    this.latest = msg;
    if (this.desc && msg.sceneId !== this.desc.scene_id) {
      // The server now serves another scene (a restart with another setup): load it.
      const desc = this.desc;
      this.desc = null;
      this.group.visible = false;
      void this.load().then(() => {
        if (!this.desc) this.desc = desc;
      });
    }
  }

  /** Place in front of and below the head, unless the operator has placed it themselves. */
  placeDefault(head: Vec3, headQuat: readonly [number, number, number, number], force = false): void {
    if (this.userPlaced && !force) return;
    this.setAnchor(defaultAnchor(head, headQuat, this.mode));
  }

  private setAnchor(a: Anchor): void {
    this.anchor = a;
    this.group.position.set(a.x, a.y, a.z);
    this.group.rotation.set(0, a.yaw, 0);
    this.group.scale.setScalar(MODE_SCALE[this.mode]);
  }

  get placed(): boolean {
    return this.anchor !== null;
  }

  /** HUD toggle: life-size → miniature → hidden → life-size (a new mode re-places the twin). */
  cycleMode(head: Vec3, headQuat: readonly [number, number, number, number]): TwinMode {
    this.mode = this.mode === "life" ? "mini" : this.mode === "mini" ? "hidden" : "life";
    if (this.mode !== "hidden") {
      this.userPlaced = false;
      this.placeDefault(head, headQuat);
    }
    return this.mode;
  }

  /** Both hands pinching (positions in local-floor) moves and turns the twin; null ends a drag. */
  twoHand(left: Vec3 | null, right: Vec3 | null): void {
    if (!left || !right || !this.anchor || this.mode === "hidden") {
      this.drag.end();
      return;
    }
    if (!this.drag.active) this.drag.begin(left, right, this.anchor);
    const next = this.drag.update(left, right);
    if (next) {
      this.userPlaced = true;
      this.setAnchor(next);
    }
  }

  get dragging(): boolean {
    return this.drag.active;
  }

  /** Apply the newest poses (call once per XR frame). */
  update(): void {
    const desc = this.desc;
    this.group.visible = desc !== null && this.anchor !== null && this.mode !== "hidden";
    const msg = this.latest;
    if (!desc || !msg || msg.sceneId !== desc.scene_id || msg.seq === this.appliedSeq) return;
    if (msg.nBodies !== this.nodes.length) return;
    this.appliedSeq = msg.seq;
    const b = msg.bodies;
    for (let i = 0; i < this.nodes.length; i++) {
      const node = this.nodes[i];
      if (!node) continue;
      const o = TWIN_POSE_FLOATS * i;
      node.position.set(b[o]!, b[o + 1]!, b[o + 2]!);
      node.quaternion.set(b[o + 3]!, b[o + 4]!, b[o + 5]!, b[o + 6]!);
    }
    this.posesApplied++;
    this.updateTints(msg.limits);
    this.updateGhosts(msg);
  }

  private updateTints(limits: Uint8Array): void {
    const last = this.lastLimits;
    for (let i = 0; i < limits.length; i++) {
      if (last && last[i] === limits[i]) continue;
      const k = limits[i]! / 255;
      for (const mat of this.tintable[i] ?? []) mat.emissive.copy(LIMIT_COLOR).multiplyScalar(0.8 * k);
    }
    this.lastLimits = limits;
  }

  private updateGhosts(msg: PoseMessage): void {
    const b = msg.bodies;
    const t = msg.targets;
    let near = false;
    const ws = this.desc!.workspace;
    for (let a = 0; a < this.ghosts.length; a++) {
      const ghost = this.ghosts[a]!;
      const has = ((msg.targetMask >> a) & 1) === 1;
      ghost.root.visible = has;
      if (!has) continue;
      const o = TWIN_POSE_FLOATS * a;
      // Ghost of the EE body: target (a site pose) ∘ site⁻¹; each part keeps its live pose relative to it.
      M1.compose(V.set(t[o]!, t[o + 1]!, t[o + 2]!), Q.set(t[o + 3]!, t[o + 4]!, t[o + 5]!, t[o + 6]!), ONE).multiply(ghost.siteInv);
      const e = TWIN_POSE_FLOATS * ghost.arm.body;
      M2.compose(V.set(b[e]!, b[e + 1]!, b[e + 2]!), Q.set(b[e + 3]!, b[e + 4]!, b[e + 5]!, b[e + 6]!), ONE).invert();
      for (const part of ghost.parts) {
        const p = TWIN_POSE_FLOATS * part.index;
        M3.compose(V.set(b[p]!, b[p + 1]!, b[p + 2]!), Q.set(b[p + 3]!, b[p + 4]!, b[p + 5]!, b[p + 6]!), ONE);
        part.object.matrix.multiplyMatrices(M1, M2).multiply(M3);
      }
      for (let k = 0; k < 3; k++) {
        const v = t[o + k]!;
        if (v - ws.min[k]! < WORKSPACE_NEAR_M || ws.max[k]! - v < WORKSPACE_NEAR_M) near = true;
      }
    }
    if (this.workspace) this.workspace.visible = near;
  }

  /** For tests: each arm's end-effector site as the page draws it, back in the robot frame. */
  eeInRobotFrame(): Record<string, [number, number, number]> {
    const out: Record<string, [number, number, number]> = {};
    if (!this.desc) return out;
    this.group.updateMatrixWorld(true);
    const toRobot = M1.copy(this.robot.matrixWorld).invert();
    for (const arm of this.desc.arms) {
      const node = this.nodes[arm.body];
      if (!node) continue;
      const [sx, sy, sz] = arm.site.position as [number, number, number];
      V.set(sx, sy, sz).applyMatrix4(node.matrixWorld).applyMatrix4(toRobot);
      out[arm.name] = [V.x, V.y, V.z];
    }
    return out;
  }

  /** For tests and the HUD: what the twin is doing. */
  info(): Record<string, unknown> {
    return {
      loaded: this.loaded,
      error: this.error,
      sceneId: this.sceneId,
      bodies: this.desc?.bodies.length ?? 0,
      nodesFound: this.nodes.filter((n) => n !== null).length,
      messages: this.messages,
      posesApplied: this.posesApplied,
      visible: this.group.visible,
      mode: this.mode,
      anchor: this.anchor,
      ghostVisible: this.ghosts.map((g) => g.root.visible),
      workspaceVisible: this.workspace?.visible ?? false,
      loadMs: this.loadMs,
      dragging: this.drag.active,
    };
  }
}
