/**
 * The one socket to the server (`/ws`, same origin): binary hand frames out, JSON both ways.
 * Frames are dropped, never queued, when the socket is busy; after any close it reconnects with
 * backoff, forever, so a server restart never needs a page reload.
 */

import { backoffDelayMs } from "./backoff";
import { FRAME_BYTES, parseServerMessage, type ClientMessage, type ServerMessage } from "./protocol";
import type { ConnectionState } from "./state";
import { binaryKind } from "./twin_protocol";

/** Send a frame only while less than this is waiting in the socket (about two frames) [bytes]. */
export const MAX_BUFFERED_BYTES = 2 * FRAME_BYTES;

export interface TransportEvents {
  onMessage(msg: ServerMessage): void;
  onConnection(state: ConnectionState, detail?: string): void;
  /** A server→client binary message, by its 4-byte magic (e.g. "XRP1", the twin's poses). */
  onBinary?(kind: string, data: ArrayBuffer): void;
}

type TokenStore = Pick<Storage, "getItem" | "setItem">;
const TOKEN_KEY = "xrteach.token";

/**
 * The access token: `?token=` of the page URL (the server prints it in its URLs and QR code),
 * remembered for this origin so a reload without it still connects.
 */
export function pageToken(search: string, store?: TokenStore | null): string | null {
  const fromUrl = new URLSearchParams(search).get("token");
  if (fromUrl) {
    store?.setItem(TOKEN_KEY, fromUrl);
    return fromUrl;
  }
  return store?.getItem(TOKEN_KEY) ?? null;
}

/** ws(s)://host/ws for the page's own origin, with the access token when there is one. */
export function socketUrl(
  location: { protocol: string; host: string; search?: string },
  store?: TokenStore | null,
): string {
  const base = `${location.protocol === "https:" ? "wss:" : "ws:"}//${location.host}/ws`;
  const token = pageToken(location.search ?? "", store);
  return token ? `${base}?token=${encodeURIComponent(token)}` : base;
}

export class Transport {
  private ws: WebSocket | null = null;
  private attempt = 0;
  private timer: ReturnType<typeof setTimeout> | null = null;
  private stopped = false;

  constructor(
    private readonly url: string,
    private readonly events: TransportEvents,
  ) {}

  start(): void {
    this.stopped = false;
    this.open();
  }

  stop(): void {
    this.stopped = true;
    if (this.timer !== null) clearTimeout(this.timer);
    this.ws?.close();
  }

  get isOpen(): boolean {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  /** Send one binary frame if the socket can take it now; returns false when dropped. */
  sendFrame(buffer: ArrayBuffer): boolean {
    const ws = this.ws;
    if (ws === null || ws.readyState !== WebSocket.OPEN || ws.bufferedAmount > MAX_BUFFERED_BYTES) return false;
    ws.send(buffer);
    return true;
  }

  /** Send a JSON control message; returns false when not connected (control is never queued either). */
  send(msg: ClientMessage): boolean {
    const ws = this.ws;
    if (ws === null || ws.readyState !== WebSocket.OPEN) return false;
    ws.send(JSON.stringify(msg));
    return true;
  }

  private open(): void {
    if (this.stopped) return;
    this.events.onConnection("connecting");
    let ws: WebSocket;
    try {
      ws = new WebSocket(this.url);
    } catch (err) {
      this.scheduleReconnect(String(err));
      return;
    }
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => {
      this.attempt = 0;
      this.events.onConnection("open");
    };
    ws.onmessage = (ev: MessageEvent) => {
      if (ev.data instanceof ArrayBuffer) {
        this.events.onBinary?.(binaryKind(ev.data), ev.data); // a kind nobody handles is ignored
        return;
      }
      if (typeof ev.data !== "string") return;
      const msg = parseServerMessage(ev.data);
      if (msg) this.events.onMessage(msg);
    };
    ws.onclose = (ev: CloseEvent) => {
      if (this.ws !== ws) return;
      this.ws = null;
      this.scheduleReconnect(`closed (${ev.code}${ev.reason ? ": " + ev.reason : ""})`);
    };
    ws.onerror = () => {
      // A close event always follows; reconnecting happens there.
    };
  }

  private scheduleReconnect(detail: string): void {
    this.events.onConnection("closed", detail);
    if (this.stopped) return;
    const delay = backoffDelayMs(this.attempt++);
    this.timer = setTimeout(() => {
      this.timer = null;
      this.open();
    }, delay);
  }
}
