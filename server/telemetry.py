"""Measured latency and rates: per-stage monotonic timestamps in fixed-size rings.

The rings and the control counters can live in a shared buffer (`Telemetry(buffer=...)`,
`Telemetry.shared_bytes()`): the control core's process writes them, the server reads them
(docs/architecture.md). Each field has one writer; a reader may see a ring mid-update, which
moves a percentile by one sample at most.
"""

from __future__ import annotations

import threading
import time

import numpy as np

# A commanded frame's way, each stage ending at one timestamp (docs/architecture.md):
# loop     the socket read → the event loop hands the message to the socket's handler
# decode   → decoded and validated
# post     → written to the core's slot (the lease, the freshness)
# wake     → the control thread starts on it (the wake-up pipe, scheduling, a tick in progress)
# retarget → finger and arm targets (inputs, session, mapping)
# ik       → joint targets
# command  → handed to the robot
STAGES = ("loop", "decode", "post", "wake", "retarget", "ik", "command")
# What a missed deadline is put down to: the part of the late tick's gap that took longest.
# `wake`: the control thread woke late (its OS scheduling: the machine, or the host's steal);
# the others are the tick before it overrunning: `retarget`, `ik`, `command` of a commanded frame,
# `step` (the rest of a tick: health, session, homing), `publish` (the snapshot for observers).
MISS_STAGES = ("wake", "retarget", "ik", "command", "step", "publish")


class Ring:
    """The last `size` float samples; percentiles over what is there.

    `buf` (size float64) and `pos` (2 int64: count, next index) may be views of shared memory.
    """

    def __init__(
        self, size: int = 4096, buf: np.ndarray | None = None, pos: np.ndarray | None = None
    ) -> None:
        self._buf = np.zeros(size) if buf is None else buf
        self._pos = np.zeros(2, dtype=np.int64) if pos is None else pos

    @property
    def _n(self) -> int:
        return int(self._pos[0])

    @property
    def _i(self) -> int:
        return int(self._pos[1])

    def add(self, value: float) -> None:
        i = self._i
        self._buf[i] = value
        self._pos[1] = (i + 1) % len(self._buf)
        self._pos[0] = min(self._n + 1, len(self._buf))

    def values(self) -> np.ndarray:
        return self._buf[: self._n].copy()

    def __len__(self) -> int:
        return self._n

    def last(self, k: int) -> np.ndarray:
        """The newest `k` samples (fewer if there are fewer), oldest first."""
        k = min(k, self._n)
        idx = (self._i - k + np.arange(k)) % len(self._buf)
        return self._buf[idx]


class RateMeter:
    """Events per second over the last `window_s`."""

    def __init__(self, window_s: float = 1.0, capacity: int = 8192) -> None:
        self.window_ns = int(window_s * 1e9)
        self._t = np.zeros(capacity, dtype=np.int64)
        self._i = 0
        self._n = 0

    def tick(self, t_ns: int) -> None:
        self._t[self._i] = t_ns
        self._i = (self._i + 1) % len(self._t)
        self._n = min(self._n + 1, len(self._t))

    def rate(self, now_ns: int | None = None) -> float:
        now = time.monotonic_ns() if now_ns is None else now_ns
        recent = self._t[: self._n]
        count = int(np.count_nonzero(recent > now - self.window_ns))
        return count / (self.window_ns / 1e9)


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else 0.0


_RINGS = (
    "pipeline",
    *STAGES,
    "ik_solve",
    "tick_period",
    "tick_work",
    "estop",
    "miss_at",
    "miss_gap",
    "miss_stage",
    "miss_stage_ms",
)
RECENT_MISSES = 32  # how many missed deadlines GET /api/telemetry lists, newest last
_COUNTERS = (
    "control_ticks",
    "deadline_misses",
    "ik_failures",
    "frames_commanded",
    "wrist_jumps",
)


def _counter(index: int) -> property:
    def get(self: Telemetry) -> int:
        return int(self._counters[index])

    def set_(self: Telemetry, value: int) -> None:
        self._counters[index] = value

    return property(get, set_)


class Telemetry:
    """Thread-safe store of what every stage measured; read by status and the benchmarks.

    The input counters (frames accepted, rejected, skipped; the input rate) are the server's
    own; the rings and control counters sit in `buffer` when one is given (shared with the core).
    """

    control_ticks = _counter(0)
    deadline_misses = _counter(1)
    ik_failures = _counter(2)
    frames_commanded = _counter(3)
    wrist_jumps = _counter(4)  # the jump guard held a tracked wrist that leapt (retarget/safety)

    @staticmethod
    def shared_bytes(size: int = 8192) -> int:
        """The size of the buffer `Telemetry(size, buffer=...)` needs."""
        return 8 * (len(_COUNTERS) + len(_RINGS) * (2 + size))

    def __init__(self, size: int = 8192, buffer: memoryview | None = None) -> None:
        self._lock = threading.Lock()
        if buffer is None:
            buffer = memoryview(bytearray(self.shared_bytes(size)))
        self.buffer = buffer
        self._counters = np.ndarray((len(_COUNTERS),), np.int64, buffer, 0)
        rings = {}
        offset = 8 * len(_COUNTERS)
        for name in _RINGS:
            pos = np.ndarray((2,), np.int64, buffer, offset)
            buf = np.ndarray((size,), np.float64, buffer, offset + 16)
            rings[name] = Ring(size, buf, pos)
            offset += 8 * (2 + size)
        self.pipeline_ms = rings["pipeline"]
        self.stage_ms = {s: rings[s] for s in STAGES}
        self.ik_solve_ms = rings["ik_solve"]
        self.tick_period_ms = rings["tick_period"]
        self.tick_work_ms = rings["tick_work"]
        self.estop_ms = rings["estop"]  # e-stop request → the robot's halt returned
        self.miss_at_ms = rings["miss_at"]  # each missed deadline: its tick's monotonic time [ms]
        self.miss_gap_ms = rings["miss_gap"]  # … and how long after the tick before it
        self.miss_stage = rings["miss_stage"]  # … the stage that overran (MISS_STAGES index)
        self.miss_stage_ms = rings["miss_stage_ms"]  # … and how long it took
        self.input_rate = RateMeter()
        self.frames_accepted = 0
        self.frames_rejected = 0
        self.frames_skipped = 0  # arrived < 1 ms after an accepted frame: not decoded
        self.rejected_by_code: dict[str, int] = {}

    def frame_accepted(self, t_ns: int) -> None:
        with self._lock:
            self.frames_accepted += 1
            self.input_rate.tick(t_ns)

    def frame_skipped(self) -> None:
        with self._lock:
            self.frames_skipped += 1

    def frame_rejected(self, code: str) -> None:
        with self._lock:
            self.frames_rejected += 1
            self.rejected_by_code[code] = self.rejected_by_code.get(code, 0) + 1

    def frame_commanded(self, stamps: tuple[int, ...]) -> None:
        """Record one frame's timestamps (time.monotonic_ns()): the socket read, then the end of
        each of `STAGES`; a 0 stands for the stamp before it (a stage that was not timed)."""
        assert len(stamps) == len(STAGES) + 1
        with self._lock:
            self.frames_commanded += 1
            self.pipeline_ms.add((stamps[-1] - stamps[0]) / 1e6)
            before = stamps[0]
            for stage, t in zip(STAGES, stamps[1:], strict=True):
                t = t or before
                took_ms = (t - before) / 1e6
                self.stage_ms[stage].add(took_ms)
                if stage == "ik":
                    self.ik_solve_ms.add(took_ms)
                before = t

    def tick(
        self,
        period_ms: float,
        work_ms: float,
        missed: bool,
        t_ns: int = 0,
        overran: tuple[str, float] = ("wake", 0.0),
    ) -> None:
        """One control tick at `t_ns` (time.monotonic_ns()), `period_ms` after the one before;
        when it `missed` its deadline, `overran` is the stage put down for it and its [ms]."""
        with self._lock:
            self.control_ticks += 1
            self.tick_period_ms.add(period_ms)
            self.tick_work_ms.add(work_ms)
            if missed:
                self.deadline_misses += 1
                self.miss_at_ms.add(t_ns / 1e6)
                self.miss_gap_ms.add(period_ms)
                self.miss_stage.add(float(MISS_STAGES.index(overran[0])))
                self.miss_stage_ms.add(overran[1])

    def wrist_jumped(self) -> None:
        with self._lock:
            self.wrist_jumps += 1

    def ik_failed(self) -> None:
        with self._lock:
            self.ik_failures += 1

    def estopped(self, latency_ms: float) -> None:
        with self._lock:
            self.estop_ms.add(latency_ms)

    def recent(self, k: int) -> dict[str, np.ndarray]:
        """The last `k` commanded frames' pipeline and IK times [ms] (the dashboard's plots)."""
        with self._lock:
            return {"pipeline_ms": self.pipeline_ms.last(k), "ik_ms": self.ik_solve_ms.last(k)}

    def input_summary(self) -> dict[str, object]:
        with self._lock:
            return {
                "frames_accepted": self.frames_accepted,
                "frames_rejected": self.frames_rejected,
                "frames_skipped": self.frames_skipped,
                "rejected_by_code": dict(self.rejected_by_code),
                "rate_hz": round(self.input_rate.rate(), 2),
            }

    def latency_summary(self) -> dict[str, float]:
        with self._lock:
            p = self.pipeline_ms.values()
            ik = self.ik_solve_ms.values()
        return {
            "pipeline_p50": round(_pct(p, 50), 4),
            "pipeline_p99": round(_pct(p, 99), 4),
            "ik_p50": round(_pct(ik, 50), 4),
            "ik_p99": round(_pct(ik, 99), 4),
        }

    def detail(
        self, since_tick: int | None = None, since_frame: int | None = None
    ) -> dict[str, object]:
        """Percentiles of every stage over the last samples (GET /api/telemetry).

        `since_tick` / `since_frame` (an earlier reply's `control.ticks` /
        `control.frames_commanded`) narrow the control-period and work rings / the pipeline and
        stage rings to the samples after it, at most a ring's size (`n` says how many).
        """

        def summary(ring: Ring, newest: int | None = None) -> dict[str, float | int]:
            v = ring.values() if newest is None else ring.last(max(0, newest))
            return {
                "n": len(v),
                "p50": round(_pct(v, 50), 4),
                "p90": round(_pct(v, 90), 4),
                "p99": round(_pct(v, 99), 4),
                "max": round(float(v.max()) if len(v) else 0.0, 4),
            }

        with self._lock:
            ticks = None if since_tick is None else self.control_ticks - since_tick
            frames = None if since_frame is None else self.frames_commanded - since_frame
            return {
                "pipeline_ms": summary(self.pipeline_ms, frames),
                "stages_ms": {s: summary(r, frames) for s, r in self.stage_ms.items()},
                "control": {
                    "ticks": self.control_ticks,
                    "deadline_misses": self.deadline_misses,
                    "ik_failures": self.ik_failures,
                    "wrist_jumps": self.wrist_jumps,
                    "frames_commanded": self.frames_commanded,
                    "period_ms": summary(self.tick_period_ms, ticks),
                    "work_ms": summary(self.tick_work_ms, ticks),
                    "estop_ms": summary(self.estop_ms),
                    "recent_misses": [
                        {
                            "t_ms": round(float(t), 3),
                            "gap_ms": round(float(g), 3),
                            "stage": MISS_STAGES[int(k)],
                            "stage_ms": round(float(d), 3),
                        }
                        for t, g, k, d in zip(
                            self.miss_at_ms.last(RECENT_MISSES),
                            self.miss_gap_ms.last(RECENT_MISSES),
                            self.miss_stage.last(RECENT_MISSES),
                            self.miss_stage_ms.last(RECENT_MISSES),
                            strict=True,
                        )
                    ],
                },
            }
