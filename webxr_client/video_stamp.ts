/**
 * Pure helpers of the video feeds: the capture-time stamp drawn into each frame by the server
 * (mirrors server/cameras/stamp.py), clock sync with the server, and percentiles.
 *
 * The stamp: along the bottom-left edge, a white and a black marker block, then the capture time in
 * ms of the server's monotonic clock modulo 2^24, most significant bit first (white = 1).
 */

export const STAMP_BITS = 24;
export const STAMP_BLOCKS = 2 + STAMP_BITS;
export const STAMP_MODULUS = 2 ** STAMP_BITS;

/** Block size [px] for a frame `width` px wide (as the server draws it). */
export function stampBlockSize(width: number): number {
  return Math.max(2, Math.min(8, Math.floor(width / STAMP_BLOCKS)));
}

/**
 * Read the stamp from an RGBA row strip `STAMP_BLOCKS * block` px wide and `block` px tall (what
 * `getImageData` of the frame's bottom-left corner returns). Null when the markers are missing.
 */
export function readStamp(rgba: ArrayLike<number>, block: number): number | null {
  const stripWidth = STAMP_BLOCKS * block;
  const y = Math.floor(block / 2);
  const bit = (i: number): number => {
    const x = i * block + Math.floor(block / 2);
    const o = 4 * (y * stripWidth + x);
    return (rgba[o]! + rgba[o + 1]! + rgba[o + 2]!) / 3 >= 128 ? 1 : 0;
  };
  if (bit(0) !== 1 || bit(1) !== 0) return null;
  let value = 0;
  for (let i = 0; i < STAMP_BITS; i++) value = value * 2 + bit(2 + i);
  return value;
}

/** The full ms time of a stamp seen at `nowMs` (server clock); a stamp is never in the future. */
export function unwrapStamp(stamp: number, nowMs: number): number {
  const diff = (((nowMs - stamp) % STAMP_MODULUS) + STAMP_MODULUS) % STAMP_MODULUS;
  return nowMs - diff;
}

/** Server-clock estimate from ping/pong: the offset of the lowest-RTT sample of the last few. */
export class ClockSync {
  private samples: { rtt: number; offset: number }[] = [];

  /** A pong: `sentMs`/`receivedMs` on the page clock, `serverNs` the server's monotonic ns. */
  add(sentMs: number, receivedMs: number, serverNs: number): void {
    const rtt = receivedMs - sentMs;
    if (!(rtt >= 0) || !Number.isFinite(serverNs)) return;
    this.samples.push({ rtt, offset: serverNs / 1e6 - (sentMs + receivedMs) / 2 });
    if (this.samples.length > 16) this.samples.shift();
  }

  get ready(): boolean {
    return this.samples.length > 0;
  }

  /** Page ms → server ms (NaN before the first pong). */
  toServerMs(pageMs: number): number {
    if (this.samples.length === 0) return NaN;
    let best = this.samples[0]!;
    for (const s of this.samples) if (s.rtt < best.rtt) best = s;
    return pageMs + best.offset;
  }

  get bestRttMs(): number {
    return this.samples.reduce((m, s) => Math.min(m, s.rtt), Infinity);
  }
}

/** The q-th percentile (0…100) of `values`, linear between ranks; NaN when empty. */
export function percentile(values: readonly number[], q: number): number {
  if (values.length === 0) return NaN;
  const sorted = [...values].sort((a, b) => a - b);
  const rank = (q / 100) * (sorted.length - 1);
  const lo = Math.floor(rank);
  const hi = Math.min(sorted.length - 1, lo + 1);
  return sorted[lo]! + (sorted[hi]! - sorted[lo]!) * (rank - lo);
}

/** Frames per second over the frame times (ascending) of the last `windowMs` before `nowMs`. */
export function rateHz(times: readonly number[], nowMs: number, windowMs = 2000): number {
  let n = 0;
  let first = Infinity;
  let last = -Infinity;
  for (const t of times) {
    if (t < nowMs - windowMs || t > nowMs) continue;
    n++;
    first = Math.min(first, t);
    last = Math.max(last, t);
  }
  if (n < 2) return 0;
  if (nowMs - last > 1000) return (n * 1000) / windowMs; // the feed stalled: decays to 0
  return ((n - 1) * 1000) / Math.max(last - first, 1);
}

/**
 * Stereo panels (docs/video.md, "Stereo"): the width [m] at which a panel `distanceM` away covers
 * the camera's horizontal field of view `hfovDeg` (one eye), so the picture has its true angular size.
 */
export function fovMatchedWidth(distanceM: number, hfovDeg: number): number {
  return 2 * distanceM * Math.tan((Math.min(170, Math.max(1, hfovDeg)) * Math.PI) / 360);
}

/**
 * How a side-by-side stereo feed is shown, from the widths [px] of the views being rendered:
 * `stereo` (each eye its half) when there are two views to split it between, else `mono` (the
 * left eye's half in every view: the emulator's single view, a browser without per-eye views).
 */
export function stereoMode(viewWidths: readonly number[]): "stereo" | "mono" {
  return viewWidths.filter((w) => w > 0).length >= 2 ? "stereo" : "mono";
}
