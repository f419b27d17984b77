"""Access: a token on /ws and on mutating REST calls, the Origin check, one operator lease."""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from retarget.synthetic_hand import head_pose, synthetic_hand
from server.auth import origin_allowed, redact
from server.client import HandStreamer, recv_json
from server.launch import RunningServer, start_server
from server.protocol import encode_frame


def frame(seq: int) -> bytes:
    return encode_frame(
        seq=seq, t_ms=0.0, head=head_pose(), right_hand=synthetic_hand((0.2, 1.2, -0.3))
    )


@pytest.mark.parametrize("path", ["/api/teleop/engage", "/api/estop", "/api/recording/start"])
def test_mutating_rest_calls_need_the_token(server: RunningServer, path: str) -> None:
    r = httpx.post(server.base_url + path, json={"task": "t"}, timeout=5)
    assert r.status_code == 401
    assert "Authorization: Bearer" in r.json()["error"]["message"]
    r = httpx.post(
        server.base_url + path, json={"task": "t"}, headers={"Authorization": "Bearer nope"}
    )
    assert r.status_code == 401
    assert server.status()["teleop"]["state"] != "estopped"


def test_read_only_calls_stay_open(server: RunningServer) -> None:
    for path in ("/api/status", "/api/telemetry", "/openapi.json"):
        assert httpx.get(server.base_url + path, timeout=5).status_code == 200


def test_socket_without_token_is_refused_and_moves_nothing(server: RunningServer) -> None:
    base = server.ws_url.split("?")[0]
    before = server.status()["input"]["frames_accepted"]
    for url in (base, base + "?token=wrong"):
        with connect(url) as ws:
            assert recv_json(ws, "error")["code"] == "unauthorized"
            with pytest.raises(ConnectionClosed):  # closed with 1008
                ws.send(frame(1))
                ws.recv(timeout=2)
    assert server.status()["input"]["frames_accepted"] == before


def test_socket_from_another_origin_is_refused(server: RunningServer) -> None:
    with (
        pytest.raises(InvalidStatus) as err,
        connect(server.ws_url, origin="https://evil.example"),  # type: ignore[arg-type]
    ):
        pass
    assert err.value.response.status_code == 403
    host = server.base_url.split("://")[1]
    with connect(server.ws_url, origin=f"http://{host}") as ws:  # type: ignore[arg-type]
        assert recv_json(ws, "hello")["protocol"] == 1


def test_origin_rule() -> None:
    assert origin_allowed(None, "127.0.0.1:8443")
    assert origin_allowed("https://127.0.0.1:8443", "127.0.0.1:8443")
    assert not origin_allowed("https://127.0.0.1:9999", "127.0.0.1:8443")
    assert not origin_allowed("null", "127.0.0.1:8443")


def test_viewer_cannot_drive_until_it_takes_over(server: RunningServer) -> None:
    server.post("/api/estop/clear")
    with HandStreamer(server.ws_url) as operator:
        time.sleep(0.3)
        assert server.post("/api/teleop/engage").status_code == 200
        with HandStreamer(server.ws_url) as viewer:  # streams too: refused until it takes over
            time.sleep(0.3)
            hello = next(m for m in viewer.messages if m.get("type") == "hello")
            assert hello["role"] == "viewer"
            assert any(e["code"] == "not_operator" for e in viewer.errors())
            viewer.send_json({"type": "pause"})
            time.sleep(0.2)
            assert server.status()["teleop"]["state"] == "engaged"  # refused: not the operator
            viewer.send_json({"type": "take_over"})
            time.sleep(0.3)
            status = server.status()
            assert status["teleop"]["state"] == "paused"  # nothing jumps at a hand-over
            assert "taken over" in status["teleop"]["reason"]
            p0 = np.array(status["robot"]["end_effectors"]["right"]["position"])
            operator.move_right([0, 0, -0.1], 0.5)  # the old operator is now ignored
            time.sleep(0.3)
            p1 = np.array(server.status()["robot"]["end_effectors"]["right"]["position"])
            assert np.linalg.norm(p1 - p0) < 0.002
            n_refused = sum(e["code"] == "not_operator" for e in operator.errors())
            assert n_refused >= 1
            assert server.post("/api/teleop/engage").status_code == 200  # the viewer's hands now
            roles = [m["role"] for m in list(viewer.messages)[-5:] if m.get("type") == "status"]
            assert roles and roles[-1] == "operator"
            server.post("/api/teleop/pause")


def _role(ws: ClientConnection) -> str:
    """The role in the next status message, after skipping what is already queued.

    Statuses come every 100 ms, so the one after the queue is at most one period old. (Waiting
    for a gap in the stream instead never ends while statuses keep coming.)"""
    while True:
        try:
            recv_json(ws, timeout=0.01)
        except TimeoutError:
            break
    return str(recv_json(ws, "status", timeout=2.0)["role"])


def _streamer_role(streamer: HandStreamer) -> str:
    statuses = [m for m in list(streamer.messages) if m.get("type") == "status"]
    return str(statuses[-1]["role"]) if statuses else "?"


def test_the_lease_goes_to_the_first_valid_hand_frame_and_roles_are_truthful(
    server: RunningServer,
) -> None:
    server.post("/api/estop/clear")
    time.sleep(0.3)  # any earlier holder's lease has lapsed
    with connect(server.ws_url) as a:
        assert recv_json(a, "hello")["role"] == "none"  # nobody is told "operator" at connect
        a.send(b"XRH1" + bytes(40))  # malformed: rejected before it could take anything
        a.send(encode_frame(seq=1, t_ms=0.0, head=head_pose()))  # valid, but no hand
        a.send(json.dumps({"type": "engage"}))
        assert recv_json(a, "error")["code"] == "bad_size"
        error = recv_json(a, "error")
        assert error["code"] == "not_operator" and "take_over" in error["message"]
        assert _role(a) == "none" and not server.status()["teleop"]["operator_connected"]
        with HandStreamer(server.ws_url) as b:  # streams tracked hands: the first valid one wins
            time.sleep(0.4)
            hello = next(m for m in list(b.messages) if m.get("type") == "hello")
            assert hello["role"] == "none"
            assert _streamer_role(b) == "operator"
            assert _role(a) == "viewer"
            assert server.status()["teleop"]["operator_connected"]
            a.send(frame(1))
            assert recv_json(a, "error")["code"] == "not_operator"


def test_an_idle_operator_loses_the_lease_after_the_stale_window(server: RunningServer) -> None:
    server.post("/api/estop/clear")
    time.sleep(0.3)
    stale_s = 0.150  # --stale-after-ms default
    with HandStreamer(server.ws_url) as a, connect(server.ws_url) as b:
        recv_json(b, "hello")
        time.sleep(0.3)
        assert _streamer_role(a) == "operator"
        b.send(frame(1))
        assert recv_json(b, "error")["code"] == "not_operator"  # a streams: b is refused
        a.sending = False  # a stays connected and sends nothing: idle
        t_last = time.monotonic()
        while server.status()["teleop"]["operator_connected"]:
            assert time.monotonic() - t_last < 2.0, "an idle socket kept the lease"
            time.sleep(0.01)
        idle = time.monotonic() - t_last
        assert stale_s * 0.5 < idle < stale_s + 0.4, idle  # the streamer's last frame is ~11 ms old
        b.send(frame(2))  # the headset (b) gets the lease back
        time.sleep(0.05)
        assert server.status()["teleop"]["operator_connected"]
        time.sleep(0.2)
        assert _streamer_role(a) != "operator"


def test_the_token_never_reaches_the_log(server: RunningServer) -> None:
    with HandStreamer(server.ws_url):
        time.sleep(0.3)
    after_banner = server.log().split("Started server process", 1)[1]  # the banner shows URLs
    assert "WebSocket /ws?token=***" in after_banner
    assert server.token not in after_banner
    assert redact("GET /ws?token=abc123&x=1") == "GET /ws?token=***&x=1"


def test_debug_logging_works_and_no_log_carries_a_secret(tmp_path: Path) -> None:
    from server.dashboard.gate import COOKIE, cookie_value

    srv = start_server(tmp_path, "--log-level", "debug", dashboard=True)
    try:
        header = {"Authorization": f"Bearer {srv.token}"}
        with connect(srv.ws_url, additional_headers=header) as ws:  # a client that sends both
            recv_json(ws, "hello")
        assert srv.post("/api/teleop/pause").status_code == 200
        base = srv.base_url
        with httpx.Client(base_url=base, timeout=10) as client:
            assert client.get(f"/dashboard/?token={srv.token}").status_code == 303
            assert client.get("/dashboard/").status_code == 200
        cookie = f"{COOKIE}={cookie_value(srv.token)}"
        ws_url = base.replace("http", "ws") + "/dashboard"
        import viser

        with connect(
            ws_url,
            additional_headers={"Cookie": cookie, "Origin": base},
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
        ) as relay:  # the relay's own upstream handshake carries the viser secret header
            relay.recv(timeout=5)
        time.sleep(0.5)
    finally:
        srv.stop()
    log = srv.log().split("Started server process", 1)[1]  # the banner shows URLs, for the operator
    assert "Logging error" not in log and "Traceback" not in log, log[-3000:]
    assert "DEBUG" in log and '"GET /dashboard/ HTTP/1.1" 200' in log  # debug and access lines
    assert "WebSocket /ws?token=***" in log
    assert "authorization: Bearer ***" in log.replace("Authorization", "authorization")
    for secret in (srv.token, cookie_value(srv.token)):
        assert secret not in log
    assert "x-xrteach-dashboard-proxy: ***" in log.lower()


def test_redact_hides_every_kind_of_secret() -> None:
    assert redact("GET /ws?token=abc123&x=1") == "GET /ws?token=***&x=1"
    assert redact("< authorization: Bearer abc.def") == "< authorization: Bearer ***"
    assert redact("cookie: a=1; xrteach_dashboard=deadbeef; b=2") == (
        "cookie: a=1; xrteach_dashboard=***; b=2"
    )
    assert redact("> X-Xrteach-Dashboard-Proxy: s3cr3t") == "> X-Xrteach-Dashboard-Proxy: ***"


def test_generated_tokens_never_look_like_a_flag() -> None:
    from server.auth import new_token

    tokens = {new_token() for _ in range(2000)}
    assert len(tokens) == 2000
    assert not any(t.startswith("-") for t in tokens)
    assert all(len(t) == 16 for t in tokens)
