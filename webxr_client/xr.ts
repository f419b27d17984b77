/**
 * The immersive session and its frame loop: every XR frame is encoded (head, 25 joints per hand,
 * controllers) into the one preallocated frame and sent; the same poses drive the hand spheres,
 * the gestures and the HUD.
 */

import * as THREE from "three";

import type { Actions } from "./actions";
import { ControllerButtons, HapticsPlanner, playPulse } from "./controllers";
import { GestureDetector } from "./gestures";
import { HandsView } from "./hands_view";
import { Hud, hudView, type RayPose } from "./hud";
import {
  FrameEncoder,
  handSection,
  HAND_JOINTS,
  JOINT,
  matrixToPose,
  NUM_HAND_JOINTS,
  POSE_FLOATS,
  type Side,
} from "./protocol";
import { handLook, type ClientState } from "./state";
import type { Transport } from "./transport";
import type { XrLayer } from "./xr_layer";
import type { Twin } from "./twin";

const SIDES: readonly Side[] = ["left", "right"];

/** Optional features we ask for; a browser drops the ones it does not have. */
const OPTIONAL_FEATURES = ["local-floor", "hand-tracking", "bounded-floor", "unbounded"];

export class XrApp {
  readonly renderer: THREE.WebGLRenderer;
  private readonly scene = new THREE.Scene();
  private readonly camera = new THREE.PerspectiveCamera(70, 1, 0.01, 20);
  readonly hands = new HandsView();
  readonly hud: Hud;
  readonly gestures = new GestureDetector();
  private readonly encoder = new FrameEncoder();
  private seq = 0;
  private session: XRSession | null = null;
  private refSpace: XRReferenceSpace | null = null;

  // Per-frame scratch, allocated once.
  private readonly matrices: Record<Side, Float32Array> = {
    left: new Float32Array(16 * NUM_HAND_JOINTS),
    right: new Float32Array(16 * NUM_HAND_JOINTS),
  };
  private readonly poses: Record<Side, Float32Array> = {
    left: new Float32Array(POSE_FLOATS * NUM_HAND_JOINTS),
    right: new Float32Array(POSE_FLOATS * NUM_HAND_JOINTS),
  };
  private readonly radii: Record<Side, Float32Array> = {
    left: new Float32Array(NUM_HAND_JOINTS),
    right: new Float32Array(NUM_HAND_JOINTS),
  };
  private readonly tracked: Record<Side, boolean> = { left: false, right: false };
  private readonly tips: Record<Side, THREE.Vector3 | null> = { left: null, right: null };
  private readonly tipVectors: Record<Side, THREE.Vector3> = { left: new THREE.Vector3(), right: new THREE.Vector3() };
  private readonly buttons = new Float32Array(8);
  // Controllers: each side's values this frame (null: none), face buttons, haptics.
  private readonly controllerValues: Record<Side, Float32Array> = { left: new Float32Array(8), right: new Float32Array(8) };
  private readonly gamepads: Record<Side, Gamepad | null> = { left: null, right: null };
  private readonly controllerButtons = new ControllerButtons();
  private readonly haptics = new HapticsPlanner();
  private readonly underEmulator = document.body.classList.contains("emulate");
  private readonly jointSpaces = new WeakMap<XRHand, XRJointSpace[]>();
  private readonly headPos = new THREE.Vector3(0, 1.6, 0);
  private readonly headQuat = new THREE.Quaternion();
  private readonly ray: RayPose = { origin: new THREE.Vector3(), direction: new THREE.Vector3() };
  private rateWindowStart = 0;
  private rateWindowFrames = 0;
  private lastFrameMs = 0;
  private readonly lastRays: Record<Side, { valid: boolean; origin: Float64Array; direction: Float64Array }> = {
    left: { valid: false, origin: new Float64Array(3), direction: new Float64Array(3) },
    right: { valid: false, origin: new Float64Array(3), direction: new Float64Array(3) },
  };
  private windowGapMaxMs = 0;
  private windowWorkMaxMs = 0;
  // The twin: pinch state per hand (two-hand drag) and the teleop state at the last frame.
  private readonly pinching: Record<Side, boolean> = { left: false, right: false };
  private lastTeleop = "";

  constructor(
    private readonly state: ClientState,
    private readonly transport: Transport,
    private readonly actions: Actions,
    readonly twin: Twin | null = null,
  ) {
    this.renderer = new THREE.WebGLRenderer({ antialias: false, alpha: true });
    this.renderer.setClearColor(0x000000, 0);
    this.renderer.setPixelRatio(1);
    this.renderer.xr.enabled = true;
    this.renderer.domElement.id = "xr-canvas";
    // Under the emulator the canvas itself is the "headset display"; on a headset the XR layer's own
    // framebuffer is used and the canvas size does not matter.
    if (document.body.classList.contains("emulate")) this.renderer.setSize(480, 300, false);
    document.body.appendChild(this.renderer.domElement);
    this.hud = new Hud((id) => this.actions.press(id));
    this.scene.add(this.hands.group, this.hud.mesh);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 1.5));
    if (twin) this.scene.add(twin.group);
  }

  get active(): boolean {
    return this.session !== null;
  }

  private readonly layers: XrLayer[] = [];

  /** Add scene content that handles its own selects and updates each frame (video panels). */
  addLayer(layer: XrLayer): void {
    this.layers.push(layer);
    this.scene.add(layer.object);
  }

  /** Which immersive mode this browser offers: AR (passthrough) first, else VR, else null. */
  static async supportedMode(): Promise<XRSessionMode | null> {
    if (!navigator.xr) return null;
    for (const mode of ["immersive-ar", "immersive-vr"] as const) {
      try {
        if (await navigator.xr.isSessionSupported(mode)) return mode;
      } catch {
        // A browser may throw for a mode it does not know; try the next.
      }
    }
    return null;
  }

  /** Request the session (call from a click: immersive sessions need a user gesture). */
  async enter(preferred: XRSessionMode): Promise<void> {
    const xr = navigator.xr;
    if (!xr) throw new Error("WebXR is not available on this page");
    const modes: XRSessionMode[] = preferred === "immersive-ar" ? ["immersive-ar", "immersive-vr"] : ["immersive-vr"];
    let session: XRSession | null = null;
    let lastError: unknown = null;
    for (const mode of modes) {
      try {
        session = await xr.requestSession(mode, { optionalFeatures: OPTIONAL_FEATURES });
        this.state.xr.mode = mode;
        break;
      } catch (err) {
        lastError = err;
      }
    }
    if (!session) throw lastError instanceof Error ? lastError : new Error(String(lastError));
    await this.start(session);
  }

  private async start(session: XRSession): Promise<void> {
    // Ask for local-floor ourselves (three.js' ARButton would silently switch to 'local').
    let spaceType: XRReferenceSpaceType = "local-floor";
    try {
      await session.requestReferenceSpace("local-floor");
    } catch {
      spaceType = "local";
      this.state.message = "this headset gave no floor-level space (local-floor); heights are relative to the start pose";
    }
    this.renderer.xr.setReferenceSpaceType(spaceType);
    await this.renderer.xr.setSession(session);
    this.session = session;
    this.refSpace = this.renderer.xr.getReferenceSpace();
    this.state.xr.active = true;
    this.state.xr.referenceSpace = spaceType;
    const features = session.enabledFeatures;
    this.state.xr.handTracking = features ? features.includes("hand-tracking") : null;
    if (this.state.xr.handTracking === false) {
      this.state.message =
        "hand tracking was not granted: turn it on (Quest Settings › Movement tracking › Hand tracking) and re-enter; controllers work meanwhile";
    }
    const opaque = session.environmentBlendMode === "opaque" || session.environmentBlendMode === undefined;
    this.scene.background = opaque ? new THREE.Color(0x1a202c) : null; // null + clear alpha 0 = passthrough
    session.addEventListener("selectstart", (ev) => this.onSelectStart(ev));
    session.addEventListener("selectend", (ev) => {
      this.hud.selectEnd(ev.inputSource);
      this.setPinching(ev.inputSource, false);
    });
    session.addEventListener("end", () => this.onEnd());
    session.addEventListener("selectend", (ev) => this.layers.forEach((l) => l.selectEnd?.(ev.inputSource)));
    session.addEventListener("inputsourceschange", () => this.checkInputs());
    this.renderer.setAnimationLoop((time, frame) => {
      if (frame) this.onFrame(time, frame);
    });
  }

  async exit(): Promise<void> {
    await this.session?.end();
  }

  private onEnd(): void {
    this.renderer.setAnimationLoop(null);
    this.session = null;
    this.refSpace = null;
    this.state.xr.active = false;
    this.hud.reset();
    for (const layer of this.layers) layer.reset?.();
    this.hands.update("left", null, null);
    this.hands.update("right", null, null);
  }

  private checkInputs(): void {
    const session = this.session;
    if (!session) return;
    let hands = 0;
    let controllers = 0;
    for (const source of session.inputSources) {
      if (source.hand) hands++;
      else if (source.gripSpace) controllers++;
    }
    if (hands === 0 && controllers > 0 && this.state.xr.handTracking !== false) {
      this.state.message = "controllers in use: grip = move, trigger = gripper (put them down for hand tracking)";
    } else if (hands > 0 && this.state.message?.startsWith("controllers in use")) {
      this.state.message = null;
    }
  }

  private spacesOf(hand: XRHand): XRJointSpace[] {
    let spaces = this.jointSpaces.get(hand);
    if (!spaces) {
      spaces = HAND_JOINTS.map((name) => hand.get(name)!);
      this.jointSpaces.set(hand, spaces);
    }
    return spaces;
  }

  private rayOf(source: XRInputSource, frame: XRFrame): RayPose | null {
    const ref = this.refSpace;
    if (!ref) return null;
    const pose = frame.getPose(source.targetRaySpace, ref);
    if (!pose) return null;
    const m = pose.transform.matrix;
    this.ray.origin.set(m[12]!, m[13]!, m[14]!);
    this.ray.direction.set(-m[8]!, -m[9]!, -m[10]!).normalize();
    return this.ray;
  }

  private setPinching(source: XRInputSource, on: boolean): void {
    if (source.handedness === "left" || source.handedness === "right") this.pinching[source.handedness] = on;
  }

  private onSelectStart(ev: XRInputSourceEvent): void {
    this.setPinching(ev.inputSource, true);
    const ray = this.rayOf(ev.inputSource, ev.frame);
    if (!ray) return;
    // While engaged, the right hand's pinch (or trigger) is the gripper: it presses no HUD button.
    const buttonsAllowed = !(this.state.teleop === "engaged" && ev.inputSource.handedness === "right");
    if (buttonsAllowed && this.layers.some((l) => l.selectStart?.(ev.inputSource, ray))) return;
    this.hud.selectStart(ev.inputSource, ray, buttonsAllowed);
  }

  private onFrame(time: number, frame: XRFrame): void {
    const ref = this.refSpace;
    if (!ref) return;
    const now = performance.now();
    const enc = this.encoder;
    enc.begin(this.seq, performance.timeOrigin + time);
    this.seq = (this.seq + 1) >>> 0;

    const viewer = frame.getViewerPose(ref);
    if (viewer) {
      const { position: p, orientation: q } = viewer.transform;
      enc.setHead(p, q);
      this.headPos.set(p.x, p.y, p.z);
      this.headQuat.set(q.x, q.y, q.z, q.w);
      if (!this.hud.isPlaced) this.hud.placeInFrontOf(this.headPos, this.headQuat);
    }

    this.tracked.left = this.tracked.right = false;
    this.gamepads.left = this.gamepads.right = null;
    this.lastRays.left.valid = this.lastRays.right.valid = false;
    for (const source of frame.session.inputSources) {
      const side = source.handedness;
      if (side !== "left" && side !== "right") continue;
      const ray = this.rayOf(source, frame);
      if (ray) {
        const r = this.lastRays[side];
        r.valid = true;
        ray.origin.toArray(r.origin);
        ray.direction.toArray(r.direction);
      }
      if (source.hand) {
        const spaces = this.spacesOf(source.hand);
        if (frame.fillPoses && frame.fillPoses(spaces, ref, this.matrices[side])) {
          const poses = this.poses[side];
          for (let j = 0; j < NUM_HAND_JOINTS; j++) matrixToPose(this.matrices[side], 16 * j, poses, POSE_FLOATS * j);
          enc.setSection(handSection(side), poses);
          if (!frame.fillJointRadii?.(spaces, this.radii[side])) this.radii[side].fill(0.008);
          this.tracked[side] = true;
        }
      } else if (source.gripSpace) {
        const pose = frame.getPose(source.gripSpace, ref);
        // An emulated position (the controller left the cameras' view; only its IMU tracks it)
        // is not tracking: the section stays invalid and the server pauses as for a lost hand.
        // Under the IWER emulator every pose is "emulated" by definition, so there it is kept.
        if (pose && (!pose.emulatedPosition || this.underEmulator)) {
          this.readButtons(source.gamepad);
          enc.setControllerFromMatrix(side, pose.transform.matrix, this.buttons);
          this.controllerValues[side].set(this.buttons);
          this.gamepads[side] = source.gamepad ?? null;
        }
      }
    }

    this.state.lastFlags = enc.currentFlags;
    if (this.transport.sendFrame(enc.buffer)) {
      this.state.framesSent++;
      this.rateWindowFrames++;
    } else if (this.transport.isOpen) {
      this.state.framesDropped++;
    }
    if (this.lastFrameMs > 0) this.windowGapMaxMs = Math.max(this.windowGapMaxMs, now - this.lastFrameMs);
    if (now - this.rateWindowStart >= 1000) {
      this.state.sendRateHz = (this.rateWindowFrames * 1000) / (now - this.rateWindowStart);
      this.state.frameGapMaxMs = this.windowGapMaxMs;
      this.state.frameWorkMaxMs = this.windowWorkMaxMs;
      this.windowGapMaxMs = 0;
      this.windowWorkMaxMs = 0;
      this.rateWindowStart = now;
      this.rateWindowFrames = 0;
    }
    this.lastFrameMs = now;

    for (const side of SIDES) {
      const tracked = this.tracked[side];
      this.hands.update(side, tracked ? this.poses[side] : null, this.radii[side]);
      if (tracked) {
        const o = JOINT.indexTip * POSE_FLOATS;
        const p = this.poses[side];
        this.tips[side] = this.tipVectors[side].set(p[o]!, p[o + 1]!, p[o + 2]!);
      } else {
        this.tips[side] = null;
      }
    }
    this.hands.setLook(handLook(this.state, now));
    this.updateControllers(now);
    const gesture = this.gestures.update(now, this.tracked.left ? this.poses.left : null);
    if (gesture) this.actions.gesture(gesture);
    this.hud.updatePokes(this.tips);
    this.hud.updateDrag((source) => this.rayOf(source, frame), this.headPos);
    const progress = Math.max(this.gestures.progress("toggle_engage", now), this.gestures.progress("toggle_precision", now));
    this.hud.draw(hudView(this.state, now, progress), now);
    this.updateTwin();
    const viewWidths = this.renderer.xr.getCamera().cameras.map((c) => c.viewport.z);
    for (const layer of this.layers) {
      layer.setViews?.(viewWidths);
      layer.update?.(now, this.headPos, this.headQuat, (source) => this.rayOf(source, frame));
    }
    this.renderer.render(this.scene, this.camera);
    for (const layer of this.layers) layer.afterRender?.(this.renderer);
    this.windowWorkMaxMs = Math.max(this.windowWorkMaxMs, performance.now() - now);
  }

  /** Face buttons → the HUD's actions; haptic pulses from the server's status. */
  private updateControllers(now: number): void {
    for (const side of SIDES) {
      const values = this.gamepads[side] !== null ? this.controllerValues[side] : null;
      for (const id of this.controllerButtons.update(side, values)) {
        const msg = this.actions.press(id);
        if (msg) this.state.controllerAction = { text: `${side} controller: ${msg.type.replace("_", " ")}`, atMs: now };
      }
    }
    const held = { left: this.gamepads.left !== null, right: this.gamepads.right !== null };
    for (const p of this.haptics.update(now, this.state.teleop, this.state.inputs, held)) {
      if (!playPulse(this.gamepads[p.side], p)) continue;
      this.state.hapticPulses.push({ side: p.side, reason: p.reason, atMs: now });
      if (this.state.hapticPulses.length > 20) this.state.hapticPulses.shift();
    }
  }

  /** The twin: placed at load and at engage (unless moved by hand), two-hand drag, newest poses. */
  private updateTwin(): void {
    const twin = this.twin;
    if (!twin) return;
    const head: [number, number, number] = [this.headPos.x, this.headPos.y, this.headPos.z];
    const quat: [number, number, number, number] = [this.headQuat.x, this.headQuat.y, this.headQuat.z, this.headQuat.w];
    const engagedNow = this.state.teleop === "engaged" && this.lastTeleop !== "engaged";
    this.lastTeleop = this.state.teleop;
    if (twin.loaded && (!twin.placed || engagedNow)) twin.placeDefault(head, quat);
    // Both hands pinching while not engaged (engaged, the right pinch is the gripper) drags it.
    const both = this.pinching.left && this.pinching.right && this.state.teleop !== "engaged" && !this.hud.dragging;
    const l = this.lastRays.left;
    const r = this.lastRays.right;
    twin.twoHand(
      both && l.valid ? [l.origin[0]!, l.origin[1]!, l.origin[2]!] : null,
      both && r.valid ? [r.origin[0]!, r.origin[1]!, r.origin[2]!] : null,
    );
    twin.update();
  }

  /** Head position and orientation at the last frame (local-floor). */
  headPose(): { position: [number, number, number]; quaternion: [number, number, number, number] } {
    return {
      position: [this.headPos.x, this.headPos.y, this.headPos.z],
      quaternion: [this.headQuat.x, this.headQuat.y, this.headQuat.z, this.headQuat.w],
    };
  }

  /** xr-standard gamepad → trigger, squeeze, thumbstick x, y, A/X, B/Y, thumbstick press, 0. */
  private readButtons(gamepad: Gamepad | undefined): void {
    const b = this.buttons;
    b.fill(0);
    if (!gamepad) return;
    const value = (i: number) => gamepad.buttons[i]?.value ?? 0;
    b[0] = value(0);
    b[1] = value(1);
    b[2] = gamepad.axes[2] ?? 0;
    b[3] = gamepad.axes[3] ?? 0;
    b[4] = value(4);
    b[5] = value(5);
    b[6] = value(3);
  }

  /** The target ray of one side's input source at the last frame (origin, direction), for tests. */
  targetRay(side: Side): { origin: number[]; direction: number[] } | null {
    const r = this.lastRays[side];
    return r.valid ? { origin: [...r.origin], direction: [...r.direction] } : null;
  }

  /** The index fingertip of a tracked hand, world (local-floor) metres, or null. */
  indexTip(side: Side): [number, number, number] | null {
    const tip = this.tips[side];
    return tip ? [tip.x, tip.y, tip.z] : null;
  }

  get lastFrameAtMs(): number {
    return this.lastFrameMs;
  }
}
