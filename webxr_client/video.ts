/**
 * The camera feeds: one RTCPeerConnection to the server, signaled over the socket (the server
 * creates the offer; docs/protocol.md "Video"), one `<video class="xrteach-video">` per camera.
 * Every decoded frame is counted with requestVideoFrameCallback and its capture stamp read back,
 * so the page knows each camera's fps and capture→display latency; it reports them to the server
 * every second (`video_stats`, also the heartbeat that keeps the peer alive).
 */

import type { ClientMessage, VideoStatsCamera, WebrtcOffer } from "./protocol";
import { ClockSync, percentile, rateHz, readStamp, stampBlockSize, STAMP_BLOCKS, unwrapStamp } from "./video_stamp";

/** After the last decoded frame, a feed shows "no signal" after this long [ms]. */
export const NO_SIGNAL_AFTER_MS = 1500;
const REPORT_EVERY_MS = 1000;
const LATENCY_WINDOW = 120;
const RETRY_AFTER_MS = 3000;

export type OfferCamera = WebrtcOffer["cameras"][number];
type OfferMessage = WebrtcOffer;

export type VideoSend = (msg: ClientMessage) => boolean;

/** One camera as this page receives it. */
export class Feed {
  readonly video: HTMLVideoElement;
  frames = 0;
  /** Decoded frames with a readable stamp. */
  stamped = 0;
  lastFrameMs = -Infinity;
  private lastPresented = -1;
  readonly frameTimes: number[] = [];
  readonly latencies: number[] = [];
  serverState = "starting";
  /** A side-by-side stereo feed (left eye | right eye in each frame). */
  readonly stereo: boolean;
  /** Stereo: decoded frames whose two halves' stamps were compared, and how many differed. */
  pairsChecked = 0;
  pairsTorn = 0;
  private readonly canvas = document.createElement("canvas");
  private readonly ctx: CanvasRenderingContext2D | null;

  constructor(
    readonly camera: OfferCamera,
    private readonly clock: ClockSync,
  ) {
    const v = document.createElement("video");
    v.className = "xrteach-video";
    v.dataset.camera = camera.name;
    v.muted = true;
    v.autoplay = true;
    v.playsInline = true;
    v.style.width = "160px";
    this.video = v;
    this.stereo = camera.layout === "side_by_side";
    this.ctx = this.canvas.getContext("2d", { willReadFrequently: true });
  }

  attach(track: MediaStreamTrack): void {
    this.video.srcObject = new MediaStream([track]);
    void this.video.play().catch(() => {
      // autoplay of a muted video is allowed; a refusal shows as "no signal"
    });
    if (typeof this.video.requestVideoFrameCallback !== "function") {
      // No rVFC (an old browser): the panel still plays; frames are counted by time, no latency.
      const timer = setInterval(() => {
        if (!this.video.srcObject) clearInterval(timer);
        else if (this.video.readyState >= 2) this.onFrame({ presentedFrames: this.frames + 1 } as VideoFrameCallbackMetadata);
      }, 1000 / 30);
      return;
    }
    const onFrame = (_now: number, meta: VideoFrameCallbackMetadata): void => {
      this.onFrame(meta);
      if (this.video.srcObject) this.video.requestVideoFrameCallback(onFrame);
    };
    this.video.requestVideoFrameCallback(onFrame);
  }

  private onFrame(meta: VideoFrameCallbackMetadata): void {
    const now = performance.now();
    // A busy page runs fewer callbacks than there are frames: presentedFrames counts them all.
    const n = this.lastPresented < 0 ? 1 : Math.max(0, meta.presentedFrames - this.lastPresented);
    this.lastPresented = meta.presentedFrames;
    this.frames += n;
    this.lastFrameMs = now;
    for (let i = 0; i < Math.min(n, 10); i++) this.frameTimes.push(now);
    while (this.frameTimes.length > 0 && this.frameTimes[0]! < now - 3000) this.frameTimes.shift();
    const shown = meta.expectedDisplayTime ?? now;
    const [stamp, right] = this.readStamps(meta.width, meta.height);
    if (stamp !== null && this.stereo) {
      // One picture carries both eyes: their stamps must be one capture time.
      this.pairsChecked++;
      if (right !== stamp) this.pairsTorn++;
    }
    if (stamp === null || !this.clock.ready) return;
    this.stamped++;
    const displayServerMs = this.clock.toServerMs(shown);
    const latency = displayServerMs - unwrapStamp(stamp, displayServerMs + 50);
    if (latency < -50 || latency > 10000) return; // clock not settled yet
    this.latencies.push(Math.max(0, latency));
    if (this.latencies.length > LATENCY_WINDOW) this.latencies.shift();
  }

  /**
   * The capture stamp in the bottom-left corner of the current frame, and of its right half for a
   * stereo frame (null when mono). One drawImage of the bottom rows: both from one frame.
   */
  private readStamps(width: number, height: number): [number | null, number | null] {
    const ctx = this.ctx;
    if (!ctx || !width || !height) return [null, null];
    const part = this.stereo ? Math.floor(width / 2) : width;
    const b = stampBlockSize(part);
    const strip = b * STAMP_BLOCKS;
    const w = this.stereo ? width : strip;
    if (this.canvas.width !== w || this.canvas.height !== b) {
      this.canvas.width = w;
      this.canvas.height = b;
    }
    try {
      ctx.drawImage(this.video, 0, height - b, w, b, 0, 0, w, b);
      const left = readStamp(ctx.getImageData(0, 0, strip, b).data, b);
      const right = this.stereo ? readStamp(ctx.getImageData(part, 0, strip, b).data, b) : null;
      return [left, right];
    } catch {
      return [null, null];
    }
  }

  fps(nowMs: number): number {
    return rateHz(this.frameTimes, nowMs);
  }

  latencyP50(): number {
    return percentile(this.latencies, 50);
  }

  latencyP95(): number {
    return percentile(this.latencies, 95);
  }

  noSignal(nowMs: number): boolean {
    return this.serverState === "no_signal" || nowMs - this.lastFrameMs > NO_SIGNAL_AFTER_MS;
  }

  detach(): void {
    this.video.srcObject = null;
  }
}

export class VideoClient {
  readonly feeds = new Map<string, Feed>();
  readonly clock = new ClockSync();
  private pc: RTCPeerConnection | null = null;
  private timer: ReturnType<typeof setInterval> | null = null;
  private retry: ReturnType<typeof setTimeout> | null = null;
  private pings = 0;
  /** Why there is no video, if there is none (shown on the overlay; null when fine). */
  status = "waiting for the server";
  private readonly container: HTMLElement;
  /** Called when the set of feeds changes (panels are made or removed). */
  onFeedsChanged: (feeds: Feed[]) => void = () => {};

  constructor(
    private readonly send: VideoSend,
    /** Gets the HUD's video line (4 times a second while there is video, "" when it ends). */
    private readonly onHudLine: (line: string) => void = () => {},
  ) {
    this.container = document.createElement("div");
    this.container.id = "xrteach-videos";
    // Small previews outside XR (bottom-left of the page); in XR the panels show them.
    this.container.style.cssText =
      "position:fixed;left:4px;bottom:4px;display:flex;gap:4px;pointer-events:none;z-index:1";
    document.body.appendChild(this.container);
  }

  /** The socket opened / closed. */
  connection(state: "connecting" | "open" | "closed"): void {
    if (state !== "open") this.close("socket " + state);
  }

  /** Every server message passes here; returns nothing, ignores what is not video's. */
  message(message: { type: string }): void {
    const msg = message as { type: string; [k: string]: unknown };
    switch (msg.type) {
      case "hello":
        this.request();
        break;
      case "webrtc_offer":
        void this.answer(msg as unknown as OfferMessage);
        break;
      case "pong":
        if (typeof msg.t_ms === "number" && typeof msg.server_ns === "number") {
          this.clock.add(msg.t_ms, performance.now(), msg.server_ns);
        }
        break;
      case "status": {
        const video = msg.video as { cameras?: Record<string, { state?: string }> } | undefined;
        for (const [name, cam] of Object.entries(video?.cameras ?? {})) {
          const feed = this.feeds.get(name);
          if (feed && typeof cam.state === "string") feed.serverState = cam.state;
        }
        break;
      }
      case "video_closed": // the server closed our peer (e.g. no video_stats for a while): ask again
        this.close(`video closed by the server (${String(msg.reason)})`);
        this.scheduleRetry();
        break;
      case "video_none":
        this.status = "the server streams no cameras";
        break;
      default:
        break;
    }
  }

  private request(): void {
    this.close(null);
    this.status = "asking for video";
    this.send({ type: "video_request" });
  }

  private async answer(offer: OfferMessage): Promise<void> {
    this.close(null);
    const pc = new RTCPeerConnection({ iceServers: (offer.ice_servers ?? []).map((urls) => ({ urls })) });
    this.pc = pc;
    const byMid = new Map(offer.cameras.map((c) => [c.mid, c]));
    for (const cam of offer.cameras) {
      const feed = new Feed(cam, this.clock);
      this.feeds.set(cam.name, feed);
      this.container.appendChild(feed.video);
    }
    this.onFeedsChanged([...this.feeds.values()]);
    pc.ontrack = (ev) => {
      const cam = byMid.get(ev.transceiver.mid ?? "");
      // Live feedback, not a film: ask the receiver for the smallest jitter buffer it can do.
      const receiver = ev.receiver as RTCRtpReceiver & { jitterBufferTarget?: number | null; playoutDelayHint?: number };
      try {
        receiver.jitterBufferTarget = 0;
        receiver.playoutDelayHint = 0;
      } catch {
        // not supported by this browser: its default jitter buffer then
      }
      if (cam) this.feeds.get(cam.name)?.attach(ev.track);
    };
    pc.onconnectionstatechange = () => {
      if (this.pc !== pc) return;
      this.status = `video ${pc.connectionState}`;
      if (pc.connectionState === "failed") this.scheduleRetry();
    };
    try {
      await pc.setRemoteDescription({ type: "offer", sdp: offer.sdp });
      await pc.setLocalDescription(await pc.createAnswer());
      await iceGatheringDone(pc, 2000);
      if (this.pc !== pc) return;
      this.send({ type: "webrtc_answer", sdp: pc.localDescription?.sdp ?? "" });
      this.status = "video connecting";
    } catch (err) {
      this.status = `video failed: ${err instanceof Error ? err.message : String(err)}`;
      this.scheduleRetry();
      return;
    }
    this.pings = 0;
    this.timer = setInterval(() => this.tick(), REPORT_EVERY_MS / 4);
  }

  private scheduleRetry(): void {
    if (this.retry !== null) return;
    this.retry = setTimeout(() => {
      this.retry = null;
      this.request();
    }, RETRY_AFTER_MS);
  }

  private ticks = 0;
  private lastReportMs = -Infinity;

  /** 4 Hz: clock pings (a burst first, then every 5 s) and, every second, the stats report. */
  private tick(): void {
    this.ticks++;
    this.onHudLine(this.hudLine(performance.now()));
    if (this.pings < 8 || this.ticks % 20 === 0) {
      this.pings++;
      this.send({ type: "ping", t_ms: performance.now() });
    }
    // By time, not by tick count: a busy page's timers run late (one a second on a loaded
    // machine), and every 4th tick then reached the server only every 4+ s (reaped at 6 s).
    const now = performance.now();
    if (now - this.lastReportMs < REPORT_EVERY_MS - 50) return;
    this.lastReportMs = now;
    const cameras: Record<string, VideoStatsCamera> = {};
    for (const [name, feed] of this.feeds) {
      const p50 = feed.latencyP50();
      const p95 = feed.latencyP95();
      cameras[name] = {
        fps: round1(feed.fps(now)),
        frames: feed.frames,
        ...(Number.isFinite(p50) ? { latency_p50_ms: round1(p50), latency_p95_ms: round1(p95) } : {}),
      };
    }
    this.send({ type: "video_stats", cameras });
  }

  private close(reason: string | null): void {
    if (this.timer !== null) clearInterval(this.timer);
    this.timer = null;
    if (this.retry !== null && reason !== null) {
      clearTimeout(this.retry);
      this.retry = null;
    }
    this.pc?.close();
    this.pc = null;
    for (const feed of this.feeds.values()) {
      feed.detach();
      feed.video.remove();
    }
    if (this.feeds.size > 0) {
      this.feeds.clear();
      this.onFeedsChanged([]);
    }
    if (reason !== null) this.status = reason;
    this.onHudLine("");
  }

  /** Per camera from `getStats` (inbound-rtp): jitter-buffer and decode times [ms per frame]. */
  async receiverStats(): Promise<Record<string, Record<string, number>>> {
    const out: Record<string, Record<string, number>> = {};
    const pc = this.pc;
    if (!pc) return out;
    const byMid = new Map([...this.feeds.values()].map((f) => [f.camera.mid, f.camera.name]));
    const report = await pc.getStats();
    report.forEach((s: Record<string, unknown>) => {
      if (s.type !== "inbound-rtp" || s.kind !== "video") return;
      const name = byMid.get(String(s.mid)) ?? String(s.mid);
      const n = Number(s.jitterBufferEmittedCount) || 1;
      out[name] = {
        jitterBufferMs: (1000 * Number(s.jitterBufferDelay)) / n,
        decodeMs: (1000 * Number(s.totalDecodeTime)) / Math.max(1, Number(s.framesDecoded)),
        framesDecoded: Number(s.framesDecoded),
        framesDropped: Number(s.framesDropped ?? 0),
      };
    });
    return out;
  }

  /** One line per camera for the HUD: fps and capture→display p50/p95. */
  hudLine(nowMs: number): string {
    const parts: string[] = [];
    for (const [name, feed] of this.feeds) {
      if (feed.noSignal(nowMs)) {
        parts.push(`${name} no signal`);
        continue;
      }
      const p50 = feed.latencyP50();
      const p95 = feed.latencyP95();
      const lat = Number.isFinite(p50) ? ` ${p50.toFixed(0)}/${p95.toFixed(0)} ms` : "";
      parts.push(`${name} ${feed.fps(nowMs).toFixed(0)} fps${lat}`);
    }
    return parts.length ? `video: ${parts.join(" · ")}` : "";
  }
}

function round1(x: number): number {
  return Math.round(x * 10) / 10;
}

/** Resolve when ICE gathering completes (no trickle: the answer carries every candidate). */
function iceGatheringDone(pc: RTCPeerConnection, timeoutMs: number): Promise<void> {
  if (pc.iceGatheringState === "complete") return Promise.resolve();
  return new Promise((resolve) => {
    const done = (): void => {
      pc.removeEventListener("icegatheringstatechange", check);
      clearTimeout(timer);
      resolve();
    };
    const check = (): void => {
      if (pc.iceGatheringState === "complete") done();
    };
    const timer = setTimeout(done, timeoutMs);
    pc.addEventListener("icegatheringstatechange", check);
  });
}
