"""A headless viewer: an aiortc client that watches the cameras through `/ws` like the page does.

It asks for video, answers the server's offer, decodes every track, reads the capture stamp of
each decoded frame (server/cameras/stamp.py; same machine, so the same monotonic clock) and
reports `video_stats` like the page. Used by the tests and bench/bench_video.py, which run it
inside a loopback-only network namespace (`in_loopback_netns`).

    python -m tests.tools.video_probe --seconds 5 [server args...]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets
from aiortc import RTCConfiguration, RTCPeerConnection, RTCSessionDescription
from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

from server.cameras.stamp import read_stamp, unwrap_ms
from server.cameras.webrtc import loopback_candidates_only, offered_codecs, use_loopback_only

_REPO = Path(__file__).resolve().parent.parent.parent


def percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


class TrackStats:
    def __init__(self, name: str, halves: int = 1) -> None:
        self.name = name
        self.halves = halves  # 2: a side-by-side stereo track (a stamp in each eye's half)
        self.pairs_checked = 0  # stereo: decoded frames whose two halves' stamps were compared
        self.torn_pairs = 0  # … and differed (the eyes of two instants)
        self.times: list[float] = []  # decode times, monotonic [s]
        self.latency_ms: list[float] = []
        self.unstamped = 0
        self.size: tuple[int, int] | None = None
        self.last: np.ndarray | None = None  # the newest decoded frame (rgb)

    def fps(self, window_s: float | None = None) -> float:
        t = self.times
        if window_s is not None:
            t = [x for x in t if x >= t[-1] - window_s] if t else []
        if len(t) < 2:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    def summary(self) -> dict[str, Any]:
        return {
            "frames": len(self.times),
            "fps": round(self.fps(), 2),
            "latency_p50_ms": percentile(self.latency_ms, 50),
            "latency_p95_ms": percentile(self.latency_ms, 95),
            "unstamped": self.unstamped,
            "size": self.size,
            "pairs_checked": self.pairs_checked,
            "torn_pairs": self.torn_pairs,
            # The newest frame's pixel spread: a blank or black feed is ~0.
            "pixel_std": round(float(self.last.std()), 2) if self.last is not None else None,
        }


class Viewer:
    """One viewer connection; `await run(seconds)` returns what it saw."""

    def __init__(self, ws_url: str, *, report: bool = True, warmup_s: float = 1.0) -> None:
        self.ws_url = ws_url
        self.report = report
        self.warmup_s = warmup_s
        self.tracks: dict[str, TrackStats] = {}
        self.offer: dict[str, Any] | None = None
        self.pc: RTCPeerConnection | None = None
        self.errors: list[dict[str, Any]] = []
        self.closed_by_server: str | None = None
        self._t_start = 0.0

    async def _consume(self, track: MediaStreamTrack, stats: TrackStats) -> None:
        with contextlib.suppress(MediaStreamError):
            while True:
                frame = await track.recv()
                now_ns = time.monotonic_ns()
                rgb = frame.to_ndarray(format="rgb24")  # type: ignore[union-attr]
                stats.size = (rgb.shape[1], rgb.shape[0])
                stats.last = rgb
                if time.monotonic() - self._t_start < self.warmup_s:
                    continue  # the first second: connection set-up, first keyframe
                stats.times.append(now_ns / 1e9)
                stamp = read_stamp(rgb, halves=stats.halves)
                if stamp is None:
                    stats.unstamped += 1
                    continue
                if stats.halves == 2:
                    stats.pairs_checked += 1
                    if read_stamp(rgb, half=1, halves=2) != stamp:
                        stats.torn_pairs += 1
                now_ms = now_ns // 1_000_000
                stats.latency_ms.append(float(now_ms - unwrap_ms(stamp, now_ms)))

    async def run(self, seconds: float, *, stop_reporting_after: float | None = None) -> None:
        async with websockets.connect(self.ws_url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "video_request"}))
            while self.offer is None:
                raw = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(raw, bytes):  # binary messages (the twin's poses): not ours
                    continue
                msg = json.loads(raw)
                if msg.get("type") == "webrtc_offer":
                    self.offer = msg
                elif msg.get("type") == "error":
                    raise RuntimeError(f"video_request refused: {msg}")
            names = {c["mid"]: c["name"] for c in self.offer["cameras"]}
            halves = {
                c["name"]: 2 if c.get("layout") == "side_by_side" else 1
                for c in self.offer["cameras"]
            }
            pc = self.pc = RTCPeerConnection(RTCConfiguration(iceServers=[]))
            consumers: list[asyncio.Task[None]] = []

            @pc.on("track")
            def on_track(track: MediaStreamTrack) -> None:
                mid = next((t.mid for t in pc.getTransceivers() if t.receiver.track is track), None)
                name = names.get(str(mid), f"mid{mid}")
                stats = self.tracks.setdefault(name, TrackStats(name, halves.get(name, 1)))
                consumers.append(asyncio.ensure_future(self._consume(track, stats)))

            await pc.setRemoteDescription(RTCSessionDescription(self.offer["sdp"], "offer"))
            await pc.setLocalDescription(await pc.createAnswer())
            sdp = loopback_candidates_only(pc.localDescription.sdp)
            await ws.send(json.dumps({"type": "webrtc_answer", "sdp": sdp}))
            self._t_start = time.monotonic()
            next_report = self._t_start + 1.0
            end = self._t_start + seconds
            while (now := time.monotonic()) < end:
                with contextlib.suppress(asyncio.TimeoutError):
                    raw = await asyncio.wait_for(ws.recv(), max(0.01, next_report - now))
                    msg = json.loads(raw) if isinstance(raw, str) else {}
                    if msg.get("type") == "error":
                        self.errors.append(msg)
                    elif msg.get("type") == "video_closed":
                        self.closed_by_server = str(msg.get("reason"))
                if time.monotonic() >= next_report:
                    next_report += 1.0
                    elapsed = time.monotonic() - self._t_start
                    if self.report and (
                        stop_reporting_after is None or elapsed < stop_reporting_after
                    ):
                        await ws.send(json.dumps({"type": "video_stats", "cameras": self._stats()}))
            await pc.close()
            for task in consumers:
                task.cancel()

    def _stats(self) -> dict[str, Any]:
        out = {}
        for name, s in self.tracks.items():
            out[name] = {
                "fps": round(s.fps(2.0), 2),
                "frames": len(s.times),
                "latency_p50_ms": percentile(s.latency_ms[-60:], 50),
                "latency_p95_ms": percentile(s.latency_ms[-60:], 95),
            }
        return out

    def summary(self) -> dict[str, Any]:
        sdp = self.offer["sdp"] if self.offer else ""
        return {
            "cameras": {n: s.summary() for n, s in self.tracks.items()},
            "offered_codecs": offered_codecs(sdp),
            "offer_cameras": [
                {k: v for k, v in c.items() if k != "mid"}
                for c in (self.offer or {}).get("cameras", [])
            ],
            "offer_candidates": [ln for ln in sdp.splitlines() if ln.startswith("a=candidate")],
            "errors": self.errors,
        }


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def in_loopback_netns() -> list[str] | None:
    """The command prefix that runs a program in a new network namespace with only `lo` up
    (tests/tools/netns.py), or None when this machine cannot make one (root or user
    namespaces needed)."""
    unshare = shutil.which("unshare")
    if unshare is None:
        return None
    helper = [sys.executable, "-m", "tests.tools.netns"]
    for flags in (["-n"], ["-rn"]):
        prefix = [unshare, *flags, *helper]
        probe = subprocess.run([*prefix, "true"], capture_output=True, timeout=20, cwd=_REPO)
        if probe.returncode == 0:
            return prefix
    return None


class Operator:
    """A scripted operator (thread): engaged, the right hand on a 8 cm circle at 90 Hz, so the
    robot moves (the sim cameras then really render every frame) and the control loop works."""

    def __init__(self, server: Any) -> None:
        from tests.tools.client import HandStreamer

        self.server = server
        self.streamer = HandStreamer(server.ws_url, rate_hz=90.0).start()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="probe-operator", daemon=True)

    def start(self, timeout_s: float = 30.0) -> Operator:
        deadline = time.monotonic() + timeout_s
        while not self._engage():
            if time.monotonic() > deadline:
                self.streamer.stop()
                raise RuntimeError("could not engage the operator")
            time.sleep(0.1)
        self._thread.start()
        return self

    def _engage(self) -> bool:
        try:  # a loaded machine can answer later than the client's timeout: ask again
            return bool(self.server.post("/api/teleop/engage").status_code == 200)
        except httpx.TimeoutException:
            return False

    def _run(self) -> None:
        center = self.streamer.right_wrist.copy()
        t0 = time.monotonic()
        while not self._stop.is_set():
            t = time.monotonic() - t0
            a = 2 * np.pi * t / 4.0
            self.streamer.set_right(center + 0.08 * np.array([np.cos(a) - 1, np.sin(a), 0.0]))
            if int(t * 4) != int((t - 1 / 180) * 4):  # 4 Hz: keep it engaged
                with contextlib.suppress(Exception):
                    if self.server.status()["teleop"]["state"] != "engaged":
                        self.server.post("/api/teleop/engage")
            time.sleep(1 / 180)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.streamer.stop()


async def _watch(args: argparse.Namespace, server_args: list[str]) -> dict[str, Any]:
    from tests.tools.launch import start_server, thread_names

    use_loopback_only()
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp), "--webrtc-loopback", *server_args)
        operator: Operator | None = None
        try:  # the server is stopped whatever fails, the operator's start too
            operator = Operator(server).start() if args.drive else None
            result: dict[str, Any] = {}
            if operator is not None:
                await asyncio.sleep(1.0)
            viewers = [Viewer(server.ws_url) for _ in range(args.viewers)]

            async def status_while_watched() -> dict[str, Any]:
                await asyncio.sleep(max(0.5, args.seconds - 1.0))
                status = await asyncio.to_thread(server.status)
                # what `ps -L` shows while video is encoded: each process's threads, main first
                pids = {"server": server.process.pid, "core": status["control"]["core"]["pid"]}
                result["threads"] = {
                    side: [names.pop(pid, "?"), *sorted(names.values())]
                    for side, pid in pids.items()
                    if pid and (names := thread_names(pid))
                }
                return status

            cpu0, t0 = process_cpu_s(server.process.pid), time.monotonic()
            *_, status = await asyncio.gather(
                *(v.run(args.seconds) for v in viewers), status_while_watched()
            )
            # The server's CPU while watched (all its threads; the viewers are other processes).
            result["server_cpu_percent"] = round(
                100 * (process_cpu_s(server.process.pid) - cpu0) / (time.monotonic() - t0), 1
            )
            result["viewers"] = [v.summary() for v in viewers]
            result["status"] = status
            if args.reap:  # a viewer that stops reporting (vanished page) is closed by the server
                vanishing = Viewer(server.ws_url)
                task = asyncio.ensure_future(vanishing.run(30.0, stop_reporting_after=2.0))
                await asyncio.sleep(3.0)
                result["viewers_while_watched"] = server.status()["video"]["viewers"]
                t_silent = time.monotonic()
                reaped_after = None
                while time.monotonic() - t_silent < 14.0:
                    await asyncio.sleep(0.25)
                    if server.status()["video"]["viewers"] == 0:
                        reaped_after = round(time.monotonic() - t_silent + 1.0, 2)
                        break
                result["reaped_after_s"] = reaped_after
                await asyncio.sleep(0.5)
                result["reaped_viewer_told"] = vanishing.closed_by_server
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task
            if args.telemetry:
                result["telemetry"] = server.get("/api/telemetry").json()
            if operator is not None:
                operator.stop()
                operator = None
            result["log_tail"] = server.log()[-3000:]
            return result
        finally:
            if operator is not None:
                operator.stop()
            server.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--viewers", type=int, default=1)
    parser.add_argument("--reap", action="store_true", help="also check a silent viewer is reaped")
    parser.add_argument("--telemetry", action="store_true")
    parser.add_argument("--drive", action="store_true", help="an engaged operator moves the arm")
    args, server_args = parser.parse_known_args(argv)
    result = asyncio.run(_watch(args, server_args))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
