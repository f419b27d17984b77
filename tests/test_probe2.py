"""The second outside probe (issue 27), each finding as a test: one text rule and one type rule on
every door (REST, /ws, the dashboard), limits in bytes, a failed commit that loses nothing and
leaves nothing behind, viser's own port no door at all, logs as data, one status for many watchers.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from retarget.synthetic_hand import head_pose, synthetic_hand
from server.config import Settings
from server.protocol import encode_frame
from server.recording.check import check_dataset
from server.recording.dataset import Dataset
from server.runtime import Runtime
from tests.setup_helpers import wait_for
from tests.tools.client import recv_json
from tests.tools.launch import RunningServer, free_port, start_server

# What the probe sent: each must be refused, with the same code and message on every door.
BAD_TASKS = {
    "lone surrogate": "a\ud800b",
    "C1 control": "a\x9bb",
    "escape": "a\x1b[31mb",
    "too long in bytes": "é" * 300,  # 300 characters, 600 bytes (the limit is 500 bytes)
}
TRUTHY = [1, "1", "yes", "on"]  # not `true`
FALSY = ["no", 0, "false", "off"]  # not `false`


def _post(server: RunningServer, path: str, body: object) -> httpx.Response:
    """POST `body` as JSON with \\u escapes (a lone surrogate is valid JSON, not valid UTF-8)."""
    return httpx.post(
        server.base_url + path,
        content=json.dumps(body),
        headers={**server.auth, "Content-Type": "application/json"},
        timeout=5.0,
    )


def _operator(ws: ClientConnection) -> None:
    """A tracked hand frame: this socket takes (or renews) the lease."""
    ws.send(
        encode_frame(seq=1, t_ms=0, head=head_pose(), right_hand=synthetic_hand((0.2, 1.2, -0.3)))
    )


def _ask(ws: ClientConnection, message: dict[str, Any]) -> dict[str, Any]:
    """Send a control message as the operator; the ack or error it gets."""
    _operator(ws)
    ws.send(json.dumps(message))
    while True:
        reply = recv_json(ws, timeout=5)
        if reply["type"] in ("ack", "error"):
            return reply


# -- 1. text rules in one place -------------------------------------------------------------------
@pytest.mark.parametrize("what", list(BAD_TASKS))
def test_a_bad_task_gets_the_same_422_on_rest_and_the_socket_and_nothing_starts(
    server: RunningServer, what: str
) -> None:
    task = BAD_TASKS[what]
    r = _post(server, "/api/recording/start", {"task": task})
    assert r.status_code == 422, r.text
    rest = r.json()["error"]
    assert rest["code"] == "bad_task", rest
    assert not server.status()["recording"]["active"]
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        reply = _ask(ws, {"type": "record_start", "task": task})
        assert reply == {"type": "error", **rest}  # the same code and words
        status = recv_json(ws, want="status")  # the status still comes (no server_error)
        assert not status["recording"]["active"]
    assert server.get("/api/recording").status_code == 200
    assert not server.status()["recording"]["active"]


def test_a_bad_estop_reason_is_refused_but_the_robot_stops(server: RunningServer) -> None:
    server.post("/api/estop/clear")
    r = server.post("/api/estop", {"reason": "stop\x9b[2J"})
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_text", r.text
    assert r.json()["error"]["message"].startswith("the robot is e-stopped")
    status = server.status()["teleop"]
    assert status["state"] == "estopped" and "\x9b" not in status["reason"]
    server.post("/api/estop/clear")
    r = _post(server, "/api/estop", {"reason": 5})
    assert r.status_code == 422 and server.status()["teleop"]["state"] == "estopped"
    server.post("/api/estop/clear")
    r = server.post("/api/estop", {"reason": "bumped the table"})
    assert r.status_code == 200 and "(bumped the table)" in r.json()["reason"]
    server.post("/api/estop/clear")


# -- 3. strict types on every door ------------------------------------------------------------------
@pytest.mark.parametrize("value", TRUTHY)
@pytest.mark.parametrize("door", ["home", "recover"])
def test_confirm_is_json_true_only_on_rest_and_the_socket(
    server: RunningServer, door: str, value: object
) -> None:
    server.post("/api/estop/clear")
    r = server.post(f"/api/robot/{door}", {"confirm": value})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["code"] == "confirm_required"
    assert not server.status()["robot"]["homing"]
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        reply = _ask(ws, {"type": f"robot_{door}", "confirm": value})
        assert reply["type"] == "error" and reply["code"] == "confirm_required", reply
    assert not server.status()["robot"]["homing"]


@pytest.mark.parametrize("value", FALSY)
def test_keep_is_json_false_only_on_rest_and_the_socket(
    server: RunningServer, value: object
) -> None:
    r = server.post("/api/recording/start", {"task": "keep or not"})
    assert r.status_code == 200, r.text
    try:
        r = server.post("/api/recording/stop", {"keep": value})
        assert r.status_code == 422 and r.json()["error"]["code"] == "bad_value", r.text
        assert server.status()["recording"]["active"]  # not thrown away
        with connect(server.ws_url) as ws:
            recv_json(ws, want="hello")
            reply = _ask(ws, {"type": "record_stop", "keep": value})
            assert reply["type"] == "error" and reply["code"] == "bad_value", reply
        assert server.status()["recording"]["active"]
    finally:
        assert server.post("/api/recording/stop", {"keep": False}).status_code == 200


@pytest.mark.parametrize("value", [True, "1", "0.5", None])
def test_scale_is_a_json_number_only_on_rest(server: RunningServer, value: object) -> None:
    before = server.status()["teleop"]["scale"]
    r = server.post("/api/teleop/scale", {"scale": value})
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_value", r.text
    assert server.status()["teleop"]["scale"] == before


# -- 4. limits in bytes -------------------------------------------------------------------------------
def test_the_socket_text_limit_counts_bytes_not_characters(server: RunningServer) -> None:
    emoji = "\U0001f600" * 60_000  # 60 000 characters, 240 000 bytes in UTF-8
    message = json.dumps({"type": "ping", "pad": emoji}, ensure_ascii=False)
    assert len(message) < 64 * 1024 < len(message.encode())
    with connect(server.ws_url, max_size=None) as ws:
        recv_json(ws, want="hello")
        ws.send(message)
        assert recv_json(ws, want="error")["code"] == "too_large"
        just_under = json.dumps(
            {"type": "ping", "t_ms": 1, "pad": "é" * 32_000}, ensure_ascii=False
        )
        assert len(just_under.encode()) < 64 * 1024
        ws.send(just_under)
        assert recv_json(ws, want="pong")["t_ms"] == 1


# -- 6. logs are data -----------------------------------------------------------------------------------
def test_an_unauthenticated_origin_reaches_the_log_escaped(server: RunningServer) -> None:
    # The raw bytes the probe sent: C1 controls CSI (0x9B) and NEL (0x85) are valid header bytes.
    host = server.base_url.removeprefix("http://")
    request = (
        f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
    ).encode() + b"Origin: https://evil.example\x9b2J\x85end\r\n\r\n"
    with socket.create_connection(tuple(host.split(":")), timeout=5) as sock:  # type: ignore[arg-type]
        sock.sendall(request)
        assert b" 403 " in sock.recv(4096).split(b"\r\n")[0]  # refused before the handshake
    assert wait_for(lambda: "evil.example" in server.log(), timeout=3)
    raw = server.log_path.read_bytes().decode("utf-8", errors="strict")
    for ch in ("\x9b", "\x85"):
        assert ch not in raw, f"U+{ord(ch):04X} reached the log"
    assert "evil.example\\x9b2J\\x85end" in raw


def test_the_one_log_helper_escapes_every_string_argument() -> None:
    import logging

    from server.cli import _SafeRecords

    record = logging.LogRecord(
        "x", logging.WARNING, __file__, 1, "refused %s from %r: %s", ("a\x9bb", "c\u202ed", 7), None
    )
    assert _SafeRecords().filter(record)
    # %r shows the escaped text's repr: the backslash doubled, the character still not there.
    assert record.getMessage() == "refused a\\x9bb from 'c\\\\u202ed': 7"
    record = logging.LogRecord(
        "x", logging.INFO, __file__, 1, "task %s", (ValueError("x\x1by"),), None
    )
    assert _SafeRecords().filter(record)
    assert record.getMessage() == "task x\\x1by"


# -- 7. many watchers cost one status ------------------------------------------------------------------
def _status_p99_ms(server: RunningServer, n: int) -> float:
    times = []
    with httpx.Client(base_url=server.base_url, timeout=30) as client:
        for _ in range(n):
            t0 = time.perf_counter()
            assert client.get("/api/status").status_code == 200
            times.append((time.perf_counter() - t0) * 1e3)
            time.sleep(0.01)
    times.sort()
    return times[int(0.99 * (len(times) - 1))]


def test_a_hundred_idle_sockets_share_one_status(tmp_path: Path) -> None:
    """With 100 idle authenticated sockets the status is built once per period for all of them
    (not 100 times), and /api/status answers within a time a user would not notice. The
    < 100 ms p99 target is bench_status (`sockets_100`), on a quiet machine; this
    test's 500 ms is a HUD lagging half a second (the probe saw 746 ms)."""
    srv = start_server(tmp_path)
    stop = threading.Event()
    ready = threading.Event()

    async def watch() -> None:  # 100 idle watchers reading what they are sent, on one loop
        from websockets.asyncio.client import connect as aconnect

        conns = [await aconnect(srv.ws_url) for _ in range(100)]
        ready.set()

        async def drain(conn: Any) -> None:
            with contextlib.suppress(ConnectionClosed):
                async for _ in conn:
                    pass

        tasks = [asyncio.create_task(drain(c)) for c in conns]
        while not stop.is_set():
            await asyncio.sleep(0.05)
        for c in conns:
            await c.close()
        await asyncio.gather(*tasks, return_exceptions=True)

    watchers = threading.Thread(target=lambda: asyncio.run(watch()), daemon=True)
    watchers.start()
    try:
        assert ready.wait(60), "100 sockets did not connect"
        time.sleep(1.0)
        builds0 = srv.status()["server"]["status_builds"]
        t0 = time.monotonic()
        p99 = _status_p99_ms(srv, 200)
        builds = srv.status()["server"]["status_builds"] - builds0
        periods = (time.monotonic() - t0) / 0.1
        assert builds <= periods + 10, f"{builds} status builds in {periods:.0f} periods"
        assert p99 < 500.0, f"/api/status p99 {p99:.0f} ms with 100 idle sockets"
    finally:
        stop.set()
        watchers.join(timeout=10)
        srv.stop()


# -- in-process: the dashboard and an injected commit failure ---------------------------------------
class _InProcess:
    """The whole app in this process (uvicorn in a thread), so a test can reach its objects."""

    def __init__(self, tmp: Path, **settings: Any) -> None:
        import uvicorn

        from server.app import create_app

        self.port = free_port()
        base = dict(
            http=True, host="127.0.0.1", port=self.port, dataset=tmp / "data", cameras="none"
        )
        self.app = create_app(Settings(**{**base, **settings}))
        self.token: str = self.app.state.token
        self.runtime: Runtime = self.app.state.runtime
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn-test", daemon=True)

    def __enter__(self) -> _InProcess:
        self.thread.start()
        assert wait_for(lambda: self.server.started, timeout=60), "app did not start"
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)

    def post(self, path: str, body: object) -> httpx.Response:
        return httpx.post(
            f"http://127.0.0.1:{self.port}{path}",
            content=json.dumps(body),
            headers={"Authorization": f"Bearer {self.token}", "Content-Type": "application/json"},
            timeout=60,  # a commit on a loaded machine
        )


@pytest.fixture(scope="module")
def dash_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_InProcess]:
    with _InProcess(Path(tmp_path_factory.mktemp("dash")), dashboard_port=0) as running:
        yield running


def _viser_socket(app: _InProcess, *, relay: bool) -> ClientConnection:
    import viser

    from server.dashboard.gate import COOKIE, cookie_value

    dash = app.runtime.dashboard
    if relay:
        url = f"ws://127.0.0.1:{app.port}/dashboard"
        headers = {
            "Origin": f"http://127.0.0.1:{app.port}",
            "Cookie": f"{COOKIE}={cookie_value(app.token)}",
        }
    else:
        url, headers = f"ws://127.0.0.1:{dash.port}", {}
    return connect(
        url,
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        additional_headers=headers,
        max_size=None,
    )


def _viser_send(ws: ClientConnection, *messages: Any) -> None:
    import msgspec

    for m in messages:  # one frame each, as viser's client sends them
        ws.send(msgspec.msgpack.encode(m.as_serializable_dict()))


@contextlib.contextmanager
def _pipelined(port: int, messages: list[Any]) -> Iterator[None]:
    """viser's protocol to its own port, the messages in the same write as the handshake (as a
    local attacker would send them: read by viser whatever the gate does after connecting)."""
    import msgspec
    import viser

    def frame(payload: bytes) -> bytes:  # a masked binary frame (mask 0: XOR changes nothing)
        n = len(payload)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big")
        return b"\x82" + size + b"\0\0\0\0" + payload

    request = (
        f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: viser-v{viser.__version__}\r\n\r\n"
    ).encode()
    body = b"".join(frame(msgspec.msgpack.encode(m.as_serializable_dict())) for m in messages)
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        sock.sendall(request + body)
        yield


def _camera() -> Any:
    from viser import _messages as vm

    return vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(1.0, 1.0, 1.0),
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=480,
        image_width=640,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )


def _update(handle: Any, value: object) -> Any:
    from viser import _messages as vm

    return vm.GuiUpdateMessage(uuid=handle._impl.uuid, updates={"value": value})


def _drain(ws: ClientConnection, seconds: float) -> list[bytes]:
    got: list[bytes] = []
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            got.append(ws.recv(timeout=max(0.01, deadline - time.monotonic())))  # type: ignore[arg-type]
    except (TimeoutError, ConnectionClosed):
        pass
    return got


def test_viser_port_changes_no_handle_broadcasts_nothing_and_is_no_view(
    dash_app: _InProcess,
) -> None:
    dash = dash_app.runtime.dashboard
    g = dash._gui
    scale0 = float(g["scale"].value)
    task0 = g["task"].value
    with _viser_socket(dash_app, relay=True) as watcher:
        _viser_send(watcher, _camera())
        _drain(watcher, 1.0)  # the scene's backlog
        assert wait_for(lambda: dash.clients() == 1, timeout=5)
        dropped = dash.dropped
        injected = [
            _camera(),
            _update(g["task"], "injected-task"),
            _update(g["scale"], 0.35),
            *[_update(box, False) for box in g["layers"].values()],
        ]
        with _pipelined(dash.port, injected):  # in viser's buffer before the gate closes it
            seen = _drain(watcher, 1.0)
            assert dash.clients() == 1  # the raw client was never a view
        # viser reads what was queued once the gate's close is over (here: the socket's end).
        seen += _drain(watcher, 1.5)
        assert g["task"].value == task0 and float(g["scale"].value) == scale0
        assert all(box.value is True for box in g["layers"].values())
        assert dash.scene.robot_root.visible
        assert not any(b"injected-task" in m for m in seen)  # nothing went to the watcher
        assert dash_app.runtime.session.scale == scale0
        assert dash.dropped > dropped  # its messages came in, and were dropped


def test_viser_port_is_not_in_the_log_above_debug(tmp_path: Path) -> None:
    srv = start_server(tmp_path, dashboard=True, timeout_s=120)
    try:
        args = srv.process.args
        assert isinstance(args, list)
        port = args[args.index("--dashboard-port") + 1]
        assert srv.status()["dashboard"] is not None
        assert f":{port}" not in srv.log() and f" {port}" not in srv.log()
    finally:
        srv.stop()


@pytest.mark.parametrize(
    ("which", "value"),
    [("task", "a\x9bb"), ("task", "é" * 300), ("task", 5), ("scale", "0.5"), ("scale", True)]
    + [("layer", v) for v in FALSY],
)
def test_dashboard_events_follow_the_same_rules(
    dash_app: _InProcess, which: str, value: object
) -> None:
    dash = dash_app.runtime.dashboard
    g = dash._gui
    handle = g["layers"]["robot"] if which == "layer" else g[which]
    before = handle.value
    refused = dash.events_refused
    with _viser_socket(dash_app, relay=True) as ws:
        _viser_send(ws, _camera(), _update(handle, value))
        deadline = time.monotonic() + 10
        while dash.events_refused == refused and time.monotonic() < deadline:
            _drain(ws, 0.2)
        said = dash.message
        if which == "task":
            _viser_send(ws, _update(g["buttons"]["record"], True))
            _drain(ws, 0.5)
    assert handle.value == before, f"{which} took {value!r}"
    assert dash.scene.robot_root.visible
    assert not dash_app.runtime.recorder.active
    assert dash.events_refused == refused + 1
    if which == "task" and isinstance(value, str):
        rest = dash_app.post("/api/recording/start", {"task": value}).json()["error"]["message"]
        assert rest in said  # the same words as REST and the socket


def test_a_failed_commit_sets_the_episode_aside_and_leaves_nothing_in_the_dataset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with _InProcess(tmp_path, no_dashboard=True, synthetic_cameras=1) as app:
        rec = app.runtime.recorder
        root = rec.root
        assert app.post("/api/recording/start", {"task": "first"}).status_code == 200
        time.sleep(1.2)
        assert app.post("/api/recording/stop", {"keep": True}).status_code == 200
        assert check_dataset(root) == []

        def disk_full(self: Dataset) -> None:
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(Dataset, "_write_episodes", disk_full)  # after data, videos, tasks
        assert app.post("/api/recording/start", {"task": "a new task"}).status_code == 200
        time.sleep(1.2)
        r = app.post("/api/recording/stop", {"keep": True})
        monkeypatch.undo()
        assert r.status_code == 500, r.text
        error = r.json()["error"]
        assert error["code"] == "commit_failed"
        assert ".orphans/episode-000001" in error["message"], error
        orphan = next((root / ".orphans").iterdir())
        assert (orphan / "data.parquet").is_file()
        # The staged video and its committed copy (moved back), the journal, and why.
        assert len(list(orphan.glob("*.mp4"))) == 2
        assert "No space left" in (orphan / "error.txt").read_text()
        # Nothing of it stayed in the dataset: its files and its new task were taken back.
        assert sorted(p.name for p in (root / "data" / "chunk-000").iterdir()) == [
            "file-000.parquet"
        ]
        videos = list((root / "videos").rglob("*.mp4"))
        assert [p.name for p in videos] == ["file-000.mp4"]
        problems = check_dataset(root)
        assert len(problems) == 1 and ".orphans/episode-000001" in problems[0], problems
        assert app.runtime.status()["recording"]["error"] is not None
        # The next episode takes index 1 and commits.
        assert app.post("/api/recording/start", {"task": "third"}).status_code == 200
        time.sleep(1.2)
        r = app.post("/api/recording/stop", {"keep": True})
        assert r.status_code == 200 and r.json()["episode"]["index"] == 1, r.text


def test_episodes_check_finds_files_info_does_not_count(tmp_path: Path) -> None:
    with _InProcess(tmp_path, no_dashboard=True, synthetic_cameras=1) as app:
        root = app.runtime.recorder.root
        assert app.post("/api/recording/start", {"task": "only"}).status_code == 200
        time.sleep(1.2)
        assert app.post("/api/recording/stop", {"keep": True}).status_code == 200
    # What the probe found after a lost commit: episode 1's files, info.json counting one episode.
    shutil.copy(root / "data/chunk-000/file-000.parquet", root / "data/chunk-000/file-001.parquet")
    video = next((root / "videos").rglob("file-000.mp4"))
    shutil.copy(video, video.with_name("file-001.mp4"))
    problems = check_dataset(root)
    assert len(problems) == 2, problems
    for p in problems:
        assert "file-001" in p and "not counted" in p and "mv " in p, p
