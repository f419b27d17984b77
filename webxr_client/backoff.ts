/** Reconnect delays: 250 ms doubling to 4 s, with ±20 % jitter so many pages do not retry in step. */
export const BACKOFF_FIRST_MS = 250;
export const BACKOFF_MAX_MS = 4000;

export function backoffDelayMs(attempt: number, random: () => number = Math.random): number {
  const base = Math.min(BACKOFF_MAX_MS, BACKOFF_FIRST_MS * 2 ** Math.max(0, attempt));
  return Math.round(base * (0.8 + 0.4 * random()));
}
