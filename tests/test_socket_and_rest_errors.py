"""Bad input over /ws and REST: clear errors, counted, never motion, garbage closes with 1008."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from retarget.synthetic_hand import head_pose, synthetic_hand
from server.protocol import encode_frame
from tests.conftest import RunningServer
from tests.tools.client import HandStreamer, recv_json


def test_rejected_frames_get_error_messages_and_counters_and_no_motion(
    server: RunningServer,
) -> None:
    server.post("/api/estop/clear")
    with HandStreamer(server.ws_url):
        time.sleep(0.3)
        assert server.post("/api/teleop/engage").status_code == 200
        time.sleep(0.3)
        before = server.status()
        p0 = np.array(before["robot"]["end_effectors"]["right"]["position"])
        # A second socket claims nothing (the streamer is the operator); frames there are refused.
        with connect(server.ws_url) as ws:
            assert recv_json(ws, want="hello")["role"] == "viewer"  # the streamer holds the lease
            ws.send(encode_frame(seq=1, t_ms=0, right_hand=synthetic_hand((0.5, 1.0, -0.9))))
            assert recv_json(ws, want="error")["code"] == "not_operator"
        time.sleep(0.5)
        after = server.status()
        p1 = np.array(after["robot"]["end_effectors"]["right"]["position"])
        assert np.linalg.norm(p1 - p0) < 0.002
        assert after["input"]["rejected_by_code"].get("not_operator", 0) >= 1
    server.post("/api/teleop/pause")


def test_garbage_only_connection_is_closed_with_1008(server: RunningServer) -> None:
    before = server.status()["input"]["frames_rejected"]
    codes = set()
    t0 = time.monotonic()
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        bad = [
            b"junk",
            b"XRH2" + bytes(1568),
            encode_frame(seq=1, t_ms=0, right_hand=np.full((25, 7), np.nan)),
        ]
        try:
            for i in range(400):
                ws.send(bad[i % len(bad)])
                time.sleep(0.005)
                while True:
                    try:
                        msg = recv_json(ws, timeout=0.001)
                    except TimeoutError:
                        break
                    if msg.get("type") == "error":
                        codes.add(msg["code"])
            recv_json(ws, timeout=2)  # only the close can end this (a TimeoutError fails)
            raise AssertionError("the server kept a garbage-only connection open")
        except ConnectionClosed as exc:
            assert exc.rcvd is not None and exc.rcvd.code == 1008
    elapsed = time.monotonic() - t0
    assert 0.9 < elapsed < 3.0
    assert {"bad_size", "bad_magic", "non_finite"} <= codes
    status = server.status()
    assert status["input"]["frames_rejected"] >= before + 100
    assert status["teleop"]["state"] != "engaged"


def test_json_control_messages_engage_pause_and_refuse_bad_values(server: RunningServer) -> None:
    server.post("/api/estop/clear")
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        frame = encode_frame(
            seq=1, t_ms=0, head=head_pose(), right_hand=synthetic_hand((0.2, 1.2, -0.3))
        )
        ws.send(frame)
        ws.send(json.dumps({"type": "engage"}))
        assert recv_json(ws, want="ack") == {"type": "ack", "request": "engage", "state": "engaged"}
        ws.send(json.dumps({"type": "scale", "scale": "big"}))
        assert recv_json(ws, want="error")["code"] == "bad_value"
        ws.send(json.dumps({"type": "fly"}))
        assert recv_json(ws, want="error")["code"] == "unknown_type"
        ws.send("{not json")
        assert recv_json(ws, want="error")["code"] == "bad_json"
        ws.send(frame)  # the lease lapses after --stale-after-ms without a frame
        ws.send(json.dumps({"type": "pause"}))
        assert recv_json(ws, want="ack")["state"] == "paused"
        ws.send(frame)
        status = recv_json(ws, want="status")
        assert status["teleop"]["state"] == "paused" and status["role"] == "operator"


@pytest.mark.parametrize(
    "raw",
    [
        '{"type": "scale", "scale": ' + "9" * 400 + "}",  # OverflowError in float() once
        '{"type": "scale", "scale": 1e999}',  # json reads inf
        '{"type": "scale", "scale": NaN}',
        '{"type": "scale", "scale": -Infinity}',
        '{"type": "scale", "scale": 99}',
        '{"type": "scale", "scale": true}',
        '{"type": "scale", "scale": [1]}',
        '{"type": "scale"}',
    ],
)
def test_bad_scale_values_get_an_error_and_the_socket_stays(
    server: RunningServer, raw: str
) -> None:
    server.post("/api/estop/clear")
    scale0 = server.status()["teleop"]["scale"]
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        ws.send(
            encode_frame(
                seq=1, t_ms=0, head=head_pose(), right_hand=synthetic_hand((0.2, 1.2, -0.3))
            )
        )
        ws.send(raw)
        error = recv_json(ws, want="error")
        assert error["code"] == "bad_value" and "scale" in error["message"]
        ws.send(json.dumps({"type": "ping", "t_ms": 5}))
        assert recv_json(ws, want="pong")["t_ms"] == 5  # still open and answering
    assert server.status()["teleop"]["scale"] == scale0
    # REST refuses the same values with 422, in JSON, with the socket's code.
    body = raw.replace('"type": "scale", ', "")
    r = httpx.post(
        server.base_url + "/api/teleop/scale",
        content=body,
        headers={**server.auth, "Content-Type": "application/json"},
        timeout=5,
    )
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_value", r.text


def test_ping_echoes_only_finite_numbers(server: RunningServer) -> None:
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        for t_ms, echoed in (("NaN", None), ("1e999", None), ('{"a": 1}', None), ("12.5", 12.5)):
            ws.send('{"type": "ping", "t_ms": ' + t_ms + "}")
            pong = ws.recv(timeout=2)
            while '"pong"' not in pong:
                pong = ws.recv(timeout=2)
            assert "NaN" not in pong and "Infinity" not in pong  # strict JSON for browsers
            assert json.loads(pong)["t_ms"] == echoed


def test_pings_do_not_keep_a_junk_socket_open(server: RunningServer) -> None:
    t0 = time.monotonic()
    with connect(server.ws_url) as ws:
        recv_json(ws, want="hello")
        try:
            for i in range(300):
                ws.send(b"junk")
                if i % 20 == 0:
                    ws.send(json.dumps({"type": "ping"}))  # valid, but keeps nothing alive
                time.sleep(0.01)
                while True:  # read what came (a full client queue would hide the close)
                    try:
                        ws.recv(timeout=0.001)
                    except TimeoutError:
                        break
            raise AssertionError("pings kept a junk socket open")
        except ConnectionClosed as exc:
            assert exc.rcvd is None or exc.rcvd.code == 1008
    assert 0.9 < time.monotonic() - t0 < 3.5


def test_rest_errors_are_json_with_code_and_message(server: RunningServer) -> None:
    r = server.post("/api/teleop/scale", {"scale": "fast"})
    assert r.status_code == 422
    assert r.json()["error"]["code"] == "bad_value" and "scale" in r.json()["error"]["message"]
    r = server.post("/api/teleop/scale", {})
    assert r.status_code == 422
    r = httpx.post(
        server.base_url + "/api/teleop/scale", content=b"\xff\x00", headers=server.auth, timeout=5
    )
    assert r.status_code == 422
    r = server.get("/api/nothing-here")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    r = server.post("/api/teleop/engage")  # no operator streaming now
    assert r.status_code == 409 and "show your hands" in r.json()["error"]["message"]


def test_a_json_body_needs_no_content_type_header(server: RunningServer) -> None:
    """What `curl -d '{"scale": 0.4}'` sends (a form content type), and no content type at all,
    are read as the JSON they are; a form that is not JSON gets a 422 that says so."""

    def post(body: bytes, content_type: str | None) -> httpx.Response:
        headers = dict(server.auth)
        if content_type is not None:
            headers["Content-Type"] = content_type
        return httpx.post(
            server.base_url + "/api/teleop/scale", content=body, headers=headers, timeout=5
        )

    try:
        for content_type, scale in [
            ("application/x-www-form-urlencoded", 0.4),  # curl -d
            ("Application/X-WWW-Form-Urlencoded; charset=utf-8", 0.45),
            (None, 0.5),
            ("application/json", 0.55),
        ]:
            r = post(json.dumps({"scale": scale}).encode(), content_type)
            assert r.status_code == 200, (content_type, r.text)
            assert server.status()["teleop"]["scale"] == scale
        r = post(b"scale=0.7", "application/x-www-form-urlencoded")  # a real form: not JSON
        assert r.status_code == 422 and "JSON" in r.json()["error"]["message"], r.text
        assert server.status()["teleop"]["scale"] == 0.55
    finally:
        server.post("/api/teleop/scale", {"scale": 1.0})


def test_estop_from_rest_holds_until_cleared(server: RunningServer) -> None:
    with HandStreamer(server.ws_url) as op:
        time.sleep(0.3)
        server.post("/api/estop/clear")
        assert server.post("/api/teleop/engage").status_code == 200
        assert server.post("/api/estop").json()["state"] == "estopped"
        p0 = np.array(server.status()["robot"]["end_effectors"]["right"]["position"])
        op.move_right([0, 0, -0.1], 0.5)
        time.sleep(0.5)
        p1 = np.array(server.status()["robot"]["end_effectors"]["right"]["position"])
        assert np.linalg.norm(p1 - p0) < 0.002
        assert server.post("/api/teleop/engage").status_code == 409
        assert server.post("/api/estop/clear").json()["state"] == "idle"


def test_openapi_docs_are_served(server: RunningServer) -> None:
    assert server.get("/docs").status_code == 200
    paths = server.get("/openapi.json").json()["paths"]
    for path in ("/api/status", "/api/teleop/engage", "/api/teleop/scale", "/api/estop"):
        assert path in paths
