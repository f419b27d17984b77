"""Issue 16's full-load benchmark: does the control loop keep its deadlines while others watch?

A black box: per setup (sim backend) and per row, a fresh `xrteach serve` in a child process on a
free loopback port, and an engaged operator in another process streaming hand frames over /ws at
the setup's rate (90 Hz), its right hand on a slow circle, so the robot is commanded every frame.
The loads, each alone and then all together, each client in its own process at `nice 10`:

- `dashboard`: a Python viser client through the server's /dashboard relay (with the token); it
  announces a camera (so viser counts it and the dashboard updates at its watched rate), then
  receives the stream (msgpack messages: discarded, bytes counted);
- `webrtc`: two aiortc viewers (tests/tools/video_probe.py), each receiving every camera;
- `record`: recording the two sim cameras (scene, wrist) at 640×480, 30 fps (REST
  /api/recording/start … /stop); the stop's answer says how many samples were dropped;
- `twin`: one more socket that receives the twin's pose stream (docs/twin.md). Every socket gets
  that stream, the operator's too (as the page does): the pose thread runs in every row.
- `none` is the operator alone; `all` every load at once.

Each missed deadline is put down to someone: the host, when the stall probe (a SCHED_FIFO thread
above every xrteach thread) could not run over the same gap either, else the stage of ours that
overran, as the core measured it (`control.recent_misses[].stage`: `wake` = the control thread
woke late, or a part of the tick before: `retarget`, `ik`, `command`, `step`, `publish`).

Measured over the window (`--duration` s, after the loads are up and `SETTLE_S` more), from the
server's telemetry (GET /api/telemetry?since_tick=&since_frame=, so the window only): pipeline
latency (frame read from the socket → robot commanded), control period and missed deadlines (a
tick more than 1.5 periods after the last). From the operator's socket: pauses for stale input
(teleop state → `paused` with "input stale" from the watchdog, or "operator disconnected" from
the lease's idle expiry, while the socket stays open; the operator re-engages), counted apart when
the operator's own sends had stopped for the stale window just before (this machine starved the
operator, which stands for a headset elsewhere: it runs at nice −5 when allowed), and the longest
gaps between its own sends and between the status messages it received.
Then one e-stop row per setup under the same loads: `--estop-cycles` × (POST /api/estop → clear
→ engage), timing the REST round trip, the first GET /api/status showing `estopped`, and the first
status on the operator's socket showing it (the socket sends status at 10 Hz, so that one is the
round trip plus up to 100 ms).

Everything runs inside a loopback-only network namespace when the machine can make one
(tests/tools/netns.py); without, directly on 127.0.0.1 (the server gets --webrtc-loopback and the
viewers gather loopback candidates only, so WebRTC stays on loopback too).

    python -m bench.bench_load [--duration 60] [--setups panda,franka-allegro]
        [--loads none,dashboard,webrtc,record,twin,all] [--estop-cycles 20] [--write]

`--write` puts the result into bench/results.json (`suites.load`) and docs/benchmarks.md, as
`make bench` does with the full run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

SETUPS = ("panda", "franka-allegro")
LOADS = ("dashboard", "webrtc", "record", "twin")
ROWS = ("none", *LOADS, "all")
DURATION_S = 60.0
SETTLE_S = 3.0
ESTOP_CYCLES = 20
NICE = 10  # the load clients
# The operator stands for a headset on another machine: ahead of this machine's other work, so
# a stale pause says the server went deaf, not that the operator was starved (root only; else 0).
OPERATOR_NICE = -5
WEBRTC_VIEWERS = 2
CAMERA_ARGS = ["--cameras", "scene,wrist", "--camera-size", "640x480", "--camera-fps", "30"]
RECORD_ARGS = ["--fps", "30"]
CIRCLE_RADIUS_M = 0.05
CIRCLE_PERIOD_S = 6.0
STALE_AFTER_MS = 150.0  # the server's --stale-after-ms default: its watchdog and lease expiry
LOOKBACK_NS = 600_000_000
GOALS = {
    "pipeline_p99_ms": 2.0,
    "control_period_p99_ms": 12.5,
    "deadline_misses": 0,
    "stale_pauses": 0,
}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"])
    shared = REPO.parent / "shared" / "menagerie"
    if "MENAGERIE_ROOT" not in env and shared.is_dir():
        env["MENAGERIE_ROOT"] = str(shared)
    return env


def _pct(values: list[float] | np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if len(values) else None


def _gaps_ms(times_ns: list[int]) -> dict[str, float | None]:
    gaps = np.diff(np.asarray(times_ns, dtype=np.int64)) / 1e6
    return {
        "p50": _pct(gaps, 50),
        "p99": _pct(gaps, 99),
        "max": round(float(gaps.max()), 3) if len(gaps) else None,
    }


def _max_gap_ms(times_ns: list[int], t0: int, t1: int) -> float | None:
    """The longest gap between the stamps in [t0, t1] [ms]; None with fewer than two."""
    inside = [t for t in times_ns if t0 <= t <= t1]
    return round(float(np.diff(inside).max()) / 1e6, 3) if len(inside) > 1 else None


def _stalled(gap_ms: float | None) -> bool:
    """The operator's own sends stopped for the stale window (this machine starved it)."""
    return gap_ms is None or gap_ms >= STALE_AFTER_MS


def _commands() -> queue.Queue[str]:
    """The parent's words on stdin (`mark`, `stop`; EOF counts as `stop`), read by a thread."""
    words: queue.Queue[str] = queue.Queue()

    def read() -> None:
        for line in sys.stdin:
            words.put(line.strip())
        words.put("stop")

    threading.Thread(target=read, name="stdin", daemon=True).start()
    return words


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


# -- the clients (child processes) ----------------------------------------------------------------
def operator_main(argv: list[str]) -> int:
    """The operator: frames at `--rate` Hz from one thread, the socket read by another (status
    transitions stamped with time.monotonic_ns, the clock every process here shares), and a
    re-engage whenever the session pauses."""
    import httpx
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from server.worker import Pacer
    from tests.tools.client import HandStreamer

    p = argparse.ArgumentParser()
    p.add_argument("--ws", required=True)
    p.add_argument("--base", required=True)
    p.add_argument("--token", required=True)
    p.add_argument("--rate", type=float, default=90.0)
    a = p.parse_args(argv)
    auth = {"Authorization": f"Bearer {a.token}"}
    hands = HandStreamer(a.ws, rate_hz=a.rate)  # only its frame builder: this owns the socket
    ws = connect(a.ws, open_timeout=10, max_size=2**22)
    stop = threading.Event()
    paused = threading.Event()
    sends: list[int] = []
    statuses: list[int] = []
    transitions: list[tuple[int, str, str]] = []
    engages: list[int] = []
    binary = [0, 0]  # twin pose messages, bytes

    def send_loop() -> None:
        center = hands.right_wrist.copy()
        t0 = time.monotonic()
        pacer = Pacer(a.rate)
        with contextlib.suppress(ConnectionClosed):
            while not stop.is_set():
                phase = 2 * np.pi * (time.monotonic() - t0) / CIRCLE_PERIOD_S
                offset = CIRCLE_RADIUS_M * np.array([np.cos(phase) - 1, np.sin(phase), 0.0])
                hands.set_right(center + offset)
                ws.send(hands.frame())
                sends.append(time.monotonic_ns())
                pacer.wait()

    def recv_loop() -> None:
        state = None
        with contextlib.suppress(ConnectionClosed):
            for raw in ws:
                if isinstance(raw, bytes):
                    binary[0] += 1
                    binary[1] += len(raw)
                    continue
                msg = json.loads(raw)
                if msg.get("type") != "status":
                    continue
                now = time.monotonic_ns()
                statuses.append(now)
                teleop = msg["teleop"]
                if teleop["state"] != state:
                    state = teleop["state"]
                    transitions.append((now, str(state), str(teleop["reason"])))
                    if state == "paused":
                        paused.set()

    def engage() -> bool:
        with contextlib.suppress(httpx.HTTPError):
            r = httpx.post(a.base + "/api/teleop/engage", headers=auth, timeout=5.0)
            return r.status_code == 200
        return False

    def engage_loop() -> None:
        while not stop.is_set():
            if paused.wait(0.2):
                paused.clear()
                if engage():
                    engages.append(time.monotonic_ns())

    threads = [
        threading.Thread(target=f, name=f.__name__, daemon=True)
        for f in (send_loop, recv_loop, engage_loop)
    ]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 15
    while not engage():
        if time.monotonic() > deadline:
            print("operator: could not engage", file=sys.stderr)
            return 1
        time.sleep(0.05)
    words = _commands()
    _say("ready")
    t_mark = time.monotonic_ns()
    while (word := words.get()) != "stop":
        if word == "mark":
            t_mark = time.monotonic_ns()
    t_stop = time.monotonic_ns()
    stop.set()
    threads[0].join(timeout=5)
    ws.close()
    threads[1].join(timeout=5)
    in_window = [t for t in sends if t_mark <= t <= t_stop]
    status_in = [t for t in statuses if t_mark <= t <= t_stop]
    _say(
        json.dumps(
            {
                "window": [t_mark, t_stop],
                "frames_sent": len(in_window),
                "send_gap_ms": _gaps_ms(in_window),
                "status_messages": len(status_in),
                "status_gap_ms": _gaps_ms(status_in),
                "transitions": transitions,
                # per transition: the longest gap between this operator's sends in the
                # `LOOKBACK_NS` before it (≥ the stale window: this process stalled, not the server)
                "send_gap_before_ms": [
                    _max_gap_ms(sends, t - LOOKBACK_NS, t) for t, _, _ in transitions
                ],
                "re_engaged": [t for t in engages if t_mark <= t <= t_stop],
                "twin_messages": binary[0],
                "twin_bytes": binary[1],
            }
        )
    )
    return 0


def _receiver(ws: Any, first: threading.Event, counts: list[int]) -> None:
    from websockets.exceptions import ConnectionClosed

    with contextlib.suppress(ConnectionClosed):
        for raw in ws:
            counts[0] += 1
            counts[1] += len(raw)
            if isinstance(raw, bytes):
                counts[2] += 1
                first.set()


def _receive_until_stop(ws: Any, what: str) -> int:
    """Receive and discard everything on `ws`; `ready` after the first binary message, then
    the messages and bytes of the window."""
    first = threading.Event()
    counts = [0, 0, 0]  # messages, bytes, binary messages
    thread = threading.Thread(target=_receiver, args=(ws, first, counts), daemon=True)
    thread.start()
    got_one = first.wait(20)
    words = _commands()
    _say("ready")
    t_mark, at_mark = time.monotonic(), list(counts)
    while (word := words.get()) != "stop":
        if word == "mark":
            t_mark, at_mark = time.monotonic(), list(counts)
    seconds = time.monotonic() - t_mark
    messages, nbytes, binary = (now - then for now, then in zip(counts, at_mark, strict=True))
    ws.close()
    thread.join(timeout=5)
    _say(
        json.dumps(
            {
                "what": what,
                "received_before_ready": got_one,
                "messages": messages,
                "messages_per_s": round(messages / seconds, 1),
                "binary_messages_per_s": round(binary / seconds, 1),
                "kbytes_per_s": round(nbytes / 1e3 / seconds, 1),
            }
        )
    )
    return 0


def dashboard_main(argv: list[str]) -> int:
    """A viser client through /dashboard: the same subprotocol as viser's page, one camera
    message (viser counts a client as connected only after it), then receive and discard."""
    import msgspec
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    ws = connect(
        argv[0],
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=10,
    )
    camera = {
        "type": "ViewerCameraMessage",
        "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (1.5, 0.0, 0.9),
        "fov": 0.9,
        "near": 0.01,
        "far": 100.0,
        "image_height": 700,
        "image_width": 1024,
        "look_at": (0.4, 0.0, 0.3),
        "up_direction": (0.0, 0.0, 1.0),
    }
    ws.send(msgspec.msgpack.encode(camera))
    return _receive_until_stop(ws, "dashboard")


def twin_main(argv: list[str]) -> int:
    """One more /ws socket that sends nothing (a viewer, not the operator): the twin's poses."""
    from websockets.sync.client import connect

    return _receive_until_stop(connect(argv[0], open_timeout=10, max_size=2**22), "twin")


def webrtc_main(argv: list[str]) -> int:
    """An aiortc viewer (tests/tools/video_probe.Viewer) of every camera; ready once every
    offered camera has decoded frames; then the frames and capture→decode latency of the window."""
    return asyncio.run(_webrtc(argv[0]))


async def _webrtc(ws_url: str) -> int:
    from server.cameras.webrtc import use_loopback_only
    from tests.tools.video_probe import Viewer

    use_loopback_only()
    viewer = Viewer(ws_url, warmup_s=1.0)
    task = asyncio.ensure_future(viewer.run(24 * 3600.0))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if task.done():
            task.result()  # it failed: say why
        offered = len(viewer.offer["cameras"]) if viewer.offer else -1
        tracks = viewer.tracks.values()
        if len(viewer.tracks) == offered and all(t.times for t in tracks):
            break
        await asyncio.sleep(0.1)
    loop = asyncio.get_running_loop()
    _say("ready")
    t_mark = time.monotonic()
    marks = {n: (len(t.times), len(t.latency_ms)) for n, t in viewer.tracks.items()}
    while (word := (await loop.run_in_executor(None, sys.stdin.readline)).strip()) != "stop":
        if not word:
            break  # EOF
        if word == "mark":
            t_mark = time.monotonic()
            marks = {n: (len(t.times), len(t.latency_ms)) for n, t in viewer.tracks.items()}
    seconds = time.monotonic() - t_mark
    cameras = {}
    for name, t in viewer.tracks.items():
        n0, l0 = marks.get(name, (0, 0))
        latency = t.latency_ms[l0:]
        cameras[name] = {
            "fps": round((len(t.times) - n0) / seconds, 1),
            "latency_p50_ms": _pct(latency, 50),
            "latency_p95_ms": _pct(latency, 95),
            "size": t.size,
        }
    if viewer.pc is not None:
        await viewer.pc.close()
    while not task.done():  # asyncio.wait_for in Python 3.11 can swallow a cancellation
        task.cancel()
        await asyncio.wait([task], timeout=0.5)
    offered_names = [c["name"] for c in viewer.offer["cameras"]] if viewer.offer else []
    _say(json.dumps({"offered": offered_names, "cameras": cameras, "errors": viewer.errors}))
    return 0


STALL_PROBE_PRIORITY = 50  # above every xrteach thread (the core's control thread: 20)
STALL_MS = 8.0  # a 1 ms sleep that took longer than this: the whole machine stalled


def stall_probe_main(argv: list[str]) -> int:
    """A real-time thread above every other that sleeps 1 ms at a time and notes each wake-up
    more than `STALL_MS` late: when even it could not run, no thread of this machine could (the
    host took the CPUs away). Prints `{"stalls": [[t_start_ms, t_end_ms], ...]}` (monotonic)."""
    from robots.realtime import make_realtime

    # Without real time a stall may be this process's own: none are claimed then.
    real_time = make_realtime(STALL_PROBE_PRIORITY).startswith("SCHED_FIFO")
    stalls: list[list[float]] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            t0 = time.monotonic()
            time.sleep(0.001)
            t1 = time.monotonic()
            if (t1 - t0) * 1e3 > STALL_MS and real_time:
                stalls.append([round(t0 * 1e3, 3), round(t1 * 1e3, 3)])

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    _say("ready")
    while (word := sys.stdin.readline().strip()) not in ("stop", ""):
        if word == "mark":
            stalls.clear()
    stop.set()
    thread.join(1.0)
    _say(json.dumps({"real_time": real_time, "stalls": stalls}))
    return 0


ROLES = {
    "stall-probe": stall_probe_main,
    "operator": operator_main,
    "dashboard-viewer": dashboard_main,
    "twin-viewer": twin_main,
    "webrtc-viewer": webrtc_main,
}


# -- the parent -----------------------------------------------------------------------------------
class Child:
    """`python -m bench.bench_load ROLE ARGS` in its own process (at `nice`): it says
    `ready` when set up; `mark` starts its window; `stop` ends it and it prints one JSON line."""

    def __init__(self, role: str, args: list[str], log: Path, *, nice: int) -> None:
        self.role = role
        self.log_path = log
        cmd = [sys.executable, "-m", "bench.bench_load", role, *args]
        if nice and (nice > 0 or os.geteuid() == 0):
            cmd = ["nice", "-n", str(nice), *cmd]
        self._log: IO[str] = log.open("w")
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            env=_env(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        self._stopped = False
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, name=f"{role}-out", daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line.strip())
        self._lines.put(None)

    def _next(self, timeout_s: float) -> str:
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            line = ""
        if not line:
            self._log.flush()
            tail = self.log_path.read_text(errors="replace")[-2000:]
            why = "exited" if self.proc.poll() is not None else f"silent for {timeout_s:.0f} s"
            raise RuntimeError(f"{self.role} {why}:\n{tail}")
        return line

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        while self._next(timeout_s) != "ready":
            pass

    def say(self, word: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(word + "\n")
        self.proc.stdin.flush()

    def stop(self) -> None:
        if not self._stopped and self.proc.poll() is None:
            self._stopped = True
            with contextlib.suppress(OSError):
                self.say("stop")

    def result(self, timeout_s: float = 90.0) -> dict[str, Any]:
        """Its JSON line after `stop`; a client that fails or does not answer is reported as
        `{"error": ...}` (the row's server numbers stand on their own)."""
        self.stop()
        try:
            out: dict[str, Any] = json.loads(self._next(timeout_s))
        except (RuntimeError, ValueError) as exc:
            return {"error": str(exc)[-1500:]}
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)
        return out

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def _estop_cycles(server: Any, cycles: int) -> list[dict[str, Any]]:
    """E-stop, clear, engage, `cycles` times, at a random phase against the 10 Hz status."""
    rng = np.random.default_rng(16)
    out = []
    for _ in range(cycles):
        time.sleep(0.3 + 0.2 * rng.random())
        t0 = time.monotonic_ns()
        reply = server.post("/api/estop", json={"reason": "benchmark"})
        t1 = time.monotonic_ns()
        t2 = None
        while time.monotonic_ns() - t0 < 2e9:
            if server.status()["teleop"]["state"] == "estopped":
                t2 = time.monotonic_ns()
                break
        time.sleep(0.35)  # the operator's socket shows it (≤ 100 ms status period, and load)
        server.post("/api/estop/clear")
        deadline = time.monotonic() + 5
        while server.post("/api/teleop/engage").status_code != 200:
            if time.monotonic() > deadline:
                raise RuntimeError(
                    "could not engage again after an e-stop: " + server.log()[-2000:]
                )
            time.sleep(0.05)
        out.append(
            {
                "t_ns": t0,
                "reply_state": reply.json().get("state") if reply.status_code == 200 else None,
                "rest_ms": (t1 - t0) / 1e6,
                "status_ms": None if t2 is None else (t2 - t0) / 1e6,
            }
        )
    return out


def _estop_summary(cycles: list[dict[str, Any]], transitions: list[list[Any]]) -> dict[str, Any]:
    shown = [t for t, state, _ in transitions if state == "estopped"]
    socket_ms = []
    for c in cycles:
        later = [t for t in shown if t >= c["t_ns"]]
        c["socket_ms"] = (
            (later[0] - c["t_ns"]) / 1e6 if later and later[0] - c["t_ns"] < 1e9 else None
        )
        if c["socket_ms"] is not None:
            socket_ms.append(c["socket_ms"])

    def pp(values: list[float]) -> dict[str, float | None]:
        return {"p50": _pct(values, 50), "p99": _pct(values, 99), "max": _pct(values, 100)}

    return {
        "cycles": len(cycles),
        "replies_estopped": sum(c["reply_state"] == "estopped" for c in cycles),
        "rest_round_trip_ms": pp([c["rest_ms"] for c in cycles]),
        "status_shows_ms": pp([c["status_ms"] for c in cycles if c["status_ms"] is not None]),
        "operator_socket_shows_ms": pp(socket_ms),
        "not_seen_on_socket": sum(c["socket_ms"] is None for c in cycles),
    }


def _row(setup: str, loads: set[str], duration_s: float, workdir: Path, estop: int = 0) -> Any:
    """One server, operator and set of loads; the window's numbers (or the e-stop cycles')."""
    from tests.tools.launch import start_server

    extra = ["--robot", setup]
    if loads & {"webrtc", "record"}:
        extra += CAMERA_ARGS + RECORD_ARGS
    if "webrtc" in loads:
        extra.append("--webrtc-loopback")
    server = start_server(workdir, *extra, dashboard="dashboard" in loads, timeout_s=120)
    children: list[Child] = []
    try:
        rate = float(server.status()["control"]["rate_hz"])
        ws_url = server.ws_url
        operator = Child(
            "operator",
            [
                "--ws",
                ws_url,
                "--base",
                server.base_url,
                "--token",
                server.token,
                "--rate",
                str(rate),
            ],
            workdir / "operator.log",
            nice=OPERATOR_NICE,
        )
        children.append(operator)
        operator.wait_ready()
        if "dashboard" in loads:
            url = server.base_url.replace("http", "ws", 1) + f"/dashboard?token={server.token}"
            children.append(Child("dashboard-viewer", [url], workdir / "dashboard.log", nice=NICE))
        if "twin" in loads:
            children.append(Child("twin-viewer", [ws_url], workdir / "twin.log", nice=NICE))
        if "webrtc" in loads:
            for i in range(WEBRTC_VIEWERS):
                log = workdir / f"webrtc{i}.log"
                children.append(Child("webrtc-viewer", [ws_url], log, nice=NICE))
        children.append(Child("stall-probe", [], workdir / "stall-probe.log", nice=0))
        for child in children[1:]:
            child.wait_ready()
        if "record" in loads:
            r = server.post("/api/recording/start", json={"task": "benchmark: a slow circle"})
            if r.status_code != 200:
                raise RuntimeError(f"recording/start: {r.status_code} {r.text}")
        time.sleep(SETTLE_S)
        load_start = os.getloadavg()[0]
        steal_start = _steal_ms()
        before = server.get("/api/telemetry").json()["control"]
        for child in children:
            child.say("mark")
        cycles = []
        if estop:
            cycles = _estop_cycles(server, estop)
        else:
            time.sleep(duration_s)
        window = f"?since_tick={before['ticks']}&since_frame={before['frames_commanded']}"
        telemetry = server.get("/api/telemetry" + window).json()
        status = server.status()
        load_end = os.getloadavg()[0]
        steal = _steal_ms() - steal_start
        for child in children:
            child.stop()  # all at once: a starved viewer may take a while to answer
        recording = None
        if "record" in loads:
            recording = server.post("/api/recording/stop", json={"keep": True}).json()
        results = {child.role + str(i): child.result() for i, child in enumerate(children)}
    finally:
        for child in children:
            child.kill()
        server.stop()
    op = results.pop("operator0")
    probe = results.pop(next(k for k in results if k.startswith("stall-probe")))
    if estop:
        summary = _estop_summary(cycles, op["transitions"])
        summary["robot_halt_ms"] = telemetry["control"].get("estop_ms")  # when the server has it
        summary["loads"] = sorted(loads)
        summary["loadavg_1min"] = [round(load_start, 2), round(load_end, 2)]
        return summary
    t0, t1 = op["window"]
    pauses = [
        (t, r, gap)
        for (t, s, r), gap in zip(op["transitions"], op["send_gap_before_ms"], strict=True)
        if s == "paused" and t0 <= t <= t1
    ]
    # Stale input: the watchdog ("input stale") or the lease's idle expiry ("operator
    # disconnected": the socket stays open all along), whichever saw the silence first.
    stale = [(r, gap) for _, r, gap in pauses if "stale" in r or "disconnected" in r]
    control = telemetry["control"]
    misses = [m for m in control.get("recent_misses", []) if t0 / 1e6 <= m["t_ms"] <= t1 / 1e6]
    stalls = probe.get("stalls", [])

    def in_stall(miss: dict[str, float]) -> bool:  # the gap before the late tick overlaps one
        return any(s0 < miss["t_ms"] and s1 > miss["t_ms"] - miss["gap_ms"] for s0, s1 in stalls)

    n_missed = control["deadline_misses"] - before["deadline_misses"]
    # Whose each miss is: the host's when the stall probe could not run over its gap either,
    # else the stage of ours that overran (server/telemetry.py MISS_STAGES).
    whose = [{**m, "whose": "host" if in_stall(m) else m.get("stage", "?")} for m in misses]
    row: dict[str, Any] = {
        "loads": sorted(loads),
        "server_args": extra,
        "window_s": round((t1 - t0) / 1e9, 1),
        "rate_hz": rate,
        "pipeline_ms": telemetry["pipeline_ms"],
        "stages_ms": telemetry["stages_ms"],  # where the pipeline's time goes (decode … command)
        "control_period_ms": control["period_ms"],
        "control_work_ms": control["work_ms"],
        # Missed deadlines, and those of them during a machine stall (the stall probe, a
        # real-time thread above every other, could not run either: the host took the CPUs).
        "deadline_misses": n_missed,
        "deadline_misses_machine_stalled": sum(in_stall(m) for m in misses),
        "missed_gaps_ms": [m["gap_ms"] for m in misses],
        "misses": whose,  # the newest 32 at most
        "missed_by": {k: sum(m["whose"] == k for m in whose) for k in {m["whose"] for m in whose}},
        "machine_stalls_ms": [round(s1 - s0, 1) for s0, s1 in stalls],
        "ticks": control["ticks"] - before["ticks"],
        "frames_commanded": control["frames_commanded"] - before["frames_commanded"],
        "wrist_jumps": control.get("wrist_jumps", 0) - before.get("wrist_jumps", 0),
        "frames_sent": op["frames_sent"],
        # … while this operator's frames kept coming (no gap of the stale window in its sends):
        "stale_pauses": sum(not _stalled(gap) for _, gap in stale),
        "stale_pauses_operator_stalled": sum(_stalled(gap) for _, gap in stale),
        "stale_reasons": [
            f"{r} (operator's longest send gap before: {gap} ms)" for r, gap in stale
        ],
        "other_pauses": [r for _, r, _ in pauses if "stale" not in r and "disconnected" not in r],
        "re_engaged": len(op["re_engaged"]),
        "operator_send_gap_ms": op["send_gap_ms"],
        "operator_status_gap_ms": op["status_gap_ms"],
        "loadavg_1min": [round(load_start, 2), round(load_end, 2)],
        # CPU time the host took from this (virtual) machine's CPUs in the window: when it comes
        # in one piece every process stalls at once, the core's real-time threads too.
        "steal_ms": steal,
        "clients": results,
    }
    if status.get("dashboard"):
        row["dashboard"] = {k: status["dashboard"][k] for k in ("clients", "updates")}
    if recording is not None:
        row["recording"] = {k: recording.get(k) for k in ("frames", "dropped")}
    if "webrtc" in loads:
        row["video_cameras"] = {
            name: {k: cam.get(k) for k in ("fps", "viewers")}
            for name, cam in status["video"]["cameras"].items()
        }
    row["goals_met"] = goals_met(row)
    return row


def goals_met(row: dict[str, Any]) -> dict[str, bool]:
    return {
        "pipeline_p99<=2ms": row["pipeline_ms"]["p99"] <= GOALS["pipeline_p99_ms"],
        "control_period_p99<=12.5ms": row["control_period_ms"]["p99"]
        <= GOALS["control_period_p99_ms"],
        # The host stopping the whole machine is no deadline xrteach can keep (shown apart).
        "0_missed_deadlines": row["deadline_misses"] - row["deadline_misses_machine_stalled"]
        <= GOALS["deadline_misses"],
        "0_stale_pauses": row["stale_pauses"] <= GOALS["stale_pauses"],
    }


def _steal_ms() -> float:
    """Total steal time of all CPUs so far [ms] (/proc/stat; 0 where there is none)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _line(setup: str, name: str, row: dict[str, Any]) -> str:
    if "error" in row:
        return f"load: {setup} {name}: FAILED {row['error'].splitlines()[-1]}"
    p, c = row["pipeline_ms"], row["control_period_ms"]
    failed = [k for k, ok in row["goals_met"].items() if not ok]
    return (
        f"load: {setup:15s} {name:9s} pipeline p50 {p['p50']:.2f} p99 {p['p99']:.2f} ms | "
        f"period p50 {c['p50']:.2f} p99 {c['p99']:.2f} ms | {row['deadline_misses']} missed "
        f"({row.get('deadline_misses_machine_stalled', 0)} in machine stalls"
        + "".join(f", {n} {k}" for k, n in sorted(row.get("missed_by", {}).items()))
        + ") | "
        + "stage p99 "
        + "/".join(f"{v['p99']:.2f}" for v in row.get("stages_ms", {}).values())
        + " | "
        f"{row['stale_pauses']} stale (+{row['stale_pauses_operator_stalled']} operator stalled) | "
        f"load {row['loadavg_1min'][1]:.1f}, steal {row.get('steal_ms', 0):.0f} ms | "
        + ("goals met" if not failed else "missed: " + ", ".join(failed))
    )


def _loads_of(row: str) -> set[str]:
    return set(LOADS) if row == "all" else set() if row == "none" else {row}


def run_here(
    duration_s: float, setups: list[str], rows: list[str], estop_cycles: int
) -> dict[str, Any]:
    import traceback

    from bench.run import machine

    os.environ.update(_env())  # the server's MENAGERIE_ROOT and MUJOCO_GL
    m = machine()
    result: dict[str, Any] = {
        "duration_s": duration_s,
        "settle_s": SETTLE_S,
        "date": m["date"],
        "commit": m["commit"],
        "machine": f"{m['cpu']}, {m['cores']} cores, {m['memory_gib']} GiB",
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
        "in_netns": os.environ.get("XRTEACH_BENCH_NETNS") == "1",
        "goals": GOALS,
        "setups": {},
    }
    for setup in setups:
        out: dict[str, Any] = {"rows": {}}
        for name in rows:
            with tempfile.TemporaryDirectory(prefix="xrteach-load-") as tmp:
                try:
                    row = _row(setup, _loads_of(name), duration_s, Path(tmp))
                except Exception:
                    row = {"error": traceback.format_exc(limit=4)}
            out["rows"][name] = row
            print(_line(setup, name, row), file=sys.stderr, flush=True)
        if estop_cycles:
            loads = set().union(*(_loads_of(n) for n in rows))
            with tempfile.TemporaryDirectory(prefix="xrteach-load-") as tmp:
                try:
                    out["estop"] = _row(setup, loads, 0, Path(tmp), estop=estop_cycles)
                except Exception:
                    out["estop"] = {"error": traceback.format_exc(limit=4)}
            e = out["estop"]
            if "error" not in e:
                print(
                    f"load: {setup:15s} e-stop ({'+'.join(e['loads']) or 'no load'}): REST "
                    f"p50 {e['rest_round_trip_ms']['p50']} p99 {e['rest_round_trip_ms']['p99']} ms,"
                    f" status p99 {e['status_shows_ms']['p99']} ms, socket p99 "
                    f"{e['operator_socket_shows_ms']['p99']} ms",
                    file=sys.stderr,
                    flush=True,
                )
        result["setups"][setup] = out
    result["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    return result


def run(
    duration_s: float = DURATION_S,
    setups: list[str] | None = None,
    rows: list[str] | None = None,
    estop_cycles: int = ESTOP_CYCLES,
) -> dict[str, Any]:
    """`make bench`: every row of both setups, inside a loopback-only network namespace when
    this machine can make one."""
    from tests.tools.video_probe import in_loopback_netns

    setups = list(setups or SETUPS)
    rows = list(rows or ROWS)
    prefix = in_loopback_netns()
    if prefix is None:
        return run_here(duration_s, setups, rows, estop_cycles)
    args = ["--duration", str(duration_s), "--setups", ",".join(setups)]
    args += ["--loads", ",".join(rows), "--estop-cycles", str(estop_cycles), "--here"]
    proc = subprocess.run(
        [*prefix, sys.executable, "-m", "bench.bench_load", *args],
        cwd=REPO,
        env={**_env(), "XRTEACH_BENCH_NETNS": "1"},
        stdout=subprocess.PIPE,
        text=True,
        timeout=len(setups) * (len(rows) * (duration_s + 90) + 120) + 120,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"bench_load exited with {proc.returncode}")
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def write(result: dict[str, Any]) -> None:
    """Into bench/results.json (`suites.load`) and docs/benchmarks.md, keeping the other suites
    and the machine and commit they were measured on (this one carries its own)."""
    from bench.run import DOC, RESULTS, machine, write_doc

    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"suites": {}}
    results.setdefault("machine", machine())
    results["suites"]["load"] = result
    RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    write_doc(results)
    print(f"load: wrote {RESULTS.relative_to(REPO)} and {DOC.relative_to(REPO)}", file=sys.stderr)


def main(argv: list[str]) -> int:
    if argv and argv[0] in ROLES:
        return ROLES[argv[0]](argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=DURATION_S, help="seconds per row")
    parser.add_argument("--setups", default=",".join(SETUPS), help="comma-separated setups")
    parser.add_argument(
        "--loads", default=",".join(ROWS), help=f"comma-separated rows of: {', '.join(ROWS)}"
    )
    parser.add_argument("--estop-cycles", type=int, default=ESTOP_CYCLES, help="0: no e-stop row")
    parser.add_argument("--write", action="store_true", help="into results.json and the docs")
    parser.add_argument("--here", action="store_true", help=argparse.SUPPRESS)  # in the netns
    args = parser.parse_args(argv)
    setups = [s for s in args.setups.split(",") if s]
    rows = [r for r in args.loads.split(",") if r]
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        parser.error(f"--loads: unknown {', '.join(unknown)} (choose from {', '.join(ROWS)})")
    started = dt.datetime.now(dt.timezone.utc)
    if args.here:
        result = run_here(args.duration, setups, rows, args.estop_cycles)
    else:
        result = run(args.duration, setups, rows, args.estop_cycles)
    print(json.dumps(result))
    took = (dt.datetime.now(dt.timezone.utc) - started).total_seconds()
    print(f"load: {took:.0f} s", file=sys.stderr)
    if args.write:
        write(result)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
