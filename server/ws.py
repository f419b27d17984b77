"""`WS /ws`: binary hand frames in, JSON control messages both ways (docs/protocol.md)."""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import time
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect
from starlette.websockets import WebSocketState

from server.auth import origin_allowed, token_matches
from server.cameras.webrtc import VideoError
from server.control import ReceivedFrame
from server.protocol import PROTOCOL_VERSION, FrameError, decode_frame
from server.runtime import Runtime
from server.session import SessionError

log = logging.getLogger(__name__)

MAX_TEXT_BYTES = 64 * 1024
GARBAGE_CLOSE_AFTER_NS = 1_000_000_000
ERROR_INTERVAL_NS = 1_000_000_000  # at most one error message per code per second
STATUS_INTERVAL_S = 0.1
# Frames closer together than this are skipped undecoded (counted): no headset renders above
# 1 kHz, and a flooding client must not turn the event loop into a decoder that starves the rest.
MIN_FRAME_GAP_NS = 1_000_000
# The twin's pose messages (60 Hz at the source): look twice per period, so polling does not
# beat against the producer and halve the rate.
POSE_POLL_S = 1 / 120

_conn_ids = itertools.count(1)


class Connection:
    """One client socket: its seq tracking, garbage timer and rate-limited errors."""

    def __init__(self, ws: WebSocket, runtime: Runtime) -> None:
        self.ws = ws
        self.runtime = runtime
        self.id = next(_conn_ids)
        self.newest_seq: int | None = None
        self.last_accepted_ns = 0
        self.bad_since_ns: int | None = None
        self._last_error_ns: dict[str, int] = {}
        self.closed = False

    async def send_json(self, message: dict[str, Any]) -> None:
        if self.closed or self.ws.application_state is not WebSocketState.CONNECTED:
            return
        try:
            await self.ws.send_text(json.dumps(message, separators=(",", ":")))
        except (WebSocketDisconnect, RuntimeError):
            self.closed = True

    async def send_bytes(self, data: bytes) -> None:
        if self.closed or self.ws.application_state is not WebSocketState.CONNECTED:
            return
        try:
            await self.ws.send_bytes(data)
        except (WebSocketDisconnect, RuntimeError):
            self.closed = True

    async def error(self, code: str, message: str, *, rate_limited: bool = True) -> None:
        now = time.monotonic_ns()
        if rate_limited:
            if now - self._last_error_ns.get(code, -ERROR_INTERVAL_NS) < ERROR_INTERVAL_NS:
                return
            self._last_error_ns[code] = now
        await self.send_json({"type": "error", "code": code, "message": message})

    async def rejected(self, code: str, message: str, now_ns: int) -> None:
        """Count a rejected input; close the socket after a second of nothing else."""
        self.runtime.telemetry.frame_rejected(code)
        if self.bad_since_ns is None:
            self.bad_since_ns = now_ns
        await self.error(code, message)
        if now_ns - self.bad_since_ns >= GARBAGE_CLOSE_AFTER_NS:
            log.warning("closing connection %d: only rejected input for 1 s", self.id)
            self.closed = True
            await self.ws.close(code=1008, reason="only invalid input for 1 s")

    # -- binary ------------------------------------------------------------------------------------
    async def on_bytes(self, data: bytes) -> None:
        t_recv = time.monotonic_ns()
        if not self.runtime.claim_operator(self.id):
            self.runtime.telemetry.frame_rejected("not_operator")
            await self.error(
                "not_operator", "another client is the operator; frames from this one are ignored"
            )
            return
        if t_recv - self.last_accepted_ns < MIN_FRAME_GAP_NS:
            self.runtime.telemetry.frame_skipped()
            return
        try:
            frame = decode_frame(data, self.newest_seq)
        except FrameError as exc:
            await self.rejected(exc.code, exc.message, t_recv)
            return
        self.newest_seq = frame.seq
        self.last_accepted_ns = t_recv
        self.bad_since_ns = None
        self.runtime.submit_frame(ReceivedFrame(frame, t_recv, time.monotonic_ns()))

    # -- text ----------------------------------------------------------------------------------------
    async def on_text(self, text: str) -> None:
        now = time.monotonic_ns()
        if len(text) > MAX_TEXT_BYTES:
            await self.rejected(
                "too_large", f"text messages are at most {MAX_TEXT_BYTES} bytes", now
            )
            return
        try:
            message = json.loads(text)
        except (ValueError, RecursionError):
            await self.rejected("bad_json", "text messages must be JSON objects", now)
            return
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            await self.rejected("bad_json", 'a message is a JSON object with a "type" string', now)
            return
        self.bad_since_ns = None
        await self.handle(message)

    async def handle(self, message: dict[str, Any]) -> None:
        kind = message["type"]
        session = self.runtime.session
        if kind == "ping":
            await self.send_json(
                {"type": "pong", "t_ms": message.get("t_ms"), "server_ns": time.monotonic_ns()}
            )
            return
        if kind == "estop":  # anyone connected may stop the robot
            session.estop("e-stop from a headset")
            await self.ack(kind)
            return
        if kind in ("record_start", "record_stop"):
            await self.record(kind, message)
            return
        if kind in ("video_request", "webrtc_answer", "video_stats"):
            await self.video(kind, message)
            return
        if kind == "take_over":  # an explicit hand-over: the old operator becomes a viewer
            self.runtime.take_over(self.id)
            await self.ack(kind)
            return
        if kind not in ("engage", "pause", "scale", "estop_clear", "robot_home", "robot_recover"):
            await self.error(
                "unknown_type",
                f"unknown message type {kind!r}; see docs/protocol.md",
                rate_limited=False,
            )
            return
        if not self.runtime.claim_operator(self.id):
            await self.error("not_operator", "only the operator can do that", rate_limited=False)
            return
        try:
            if kind == "engage":
                session.engage()
            elif kind == "pause":
                session.pause("paused by the operator")
            elif kind == "estop_clear":
                session.clear_estop()
            elif kind in ("robot_home", "robot_recover"):
                if message.get("confirm") is not True:
                    raise SessionError(
                        "confirm_required",
                        f'{kind} needs "confirm": true (the operator checked the robot is clear)',
                        400,
                    )
                if kind == "robot_home":
                    self.runtime.home()
                else:
                    await asyncio.to_thread(self.runtime.recover)  # a driver may take a while
            else:
                scale = message.get("scale")
                if isinstance(scale, bool) or not isinstance(scale, (int, float)):
                    raise SessionError("bad_value", '"scale" must be a number', 422)
                session.set_scale(float(scale))
        except SessionError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)
            return
        await self.ack(kind)

    async def record(self, kind: str, message: dict[str, Any]) -> None:
        """Recording from the headset HUD: the same service as REST (commit runs off the loop)."""
        if not self.runtime.claim_operator(self.id):
            await self.error("not_operator", "only the operator can do that", rate_limited=False)
            return
        recorder = self.runtime.recorder
        try:
            if kind == "record_start":
                task = message.get("task")
                if not isinstance(task, str):
                    raise SessionError("bad_task", '"task" must be a non-empty string', 422)
                result = await asyncio.to_thread(recorder.start, task)
            else:
                keep = message.get("keep", True)
                if not isinstance(keep, bool):
                    raise SessionError("bad_value", '"keep" must be true or false', 422)
                result = await asyncio.to_thread(recorder.stop, keep)
        except SessionError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)
            return
        await self.send_json(
            {
                "type": "ack",
                "request": kind,
                "state": self.runtime.session.state.value,
                "recording": result,
            }
        )

    async def video(self, kind: str, message: dict[str, Any]) -> None:
        """WebRTC signaling (docs/protocol.md, "Video"): any client may watch the cameras."""
        video = self.runtime.video
        try:
            if kind == "video_request":
                await self.send_json(await video.offer(self.id, self.send_json))
            elif kind == "webrtc_answer":
                await video.answer(self.id, message.get("sdp"))
            else:
                video.report(self.id, message)
        except VideoError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)

    async def ack(self, kind: str) -> None:
        await self.send_json(
            {"type": "ack", "request": kind, "state": self.runtime.session.state.value}
        )

    async def status_loop(self) -> None:
        while not self.closed:
            await asyncio.sleep(STATUS_INTERVAL_S)
            status = self.runtime.status()
            status["type"] = "status"
            status["role"] = "operator" if self.runtime.is_operator(self.id) else "viewer"
            await self.send_json(status)

    async def pose_loop(self, twin: Any) -> None:
        """The twin's newest pose message, when there is a new one; a slow socket skips some."""
        source = twin.poses
        source.subscribe()
        sent = 0
        try:
            while not self.closed:
                await asyncio.sleep(POSE_POLL_S)
                message, version = source.latest()
                if message is not None and version != sent:
                    sent = version
                    await self.send_bytes(message)  # waits while the socket is full: no backlog
        finally:
            source.unsubscribe()


async def websocket_endpoint(ws: WebSocket) -> None:
    runtime: Runtime = ws.app.state.runtime
    if not origin_allowed(ws.headers.get("origin"), ws.headers.get("host")):
        log.warning("refused a WebSocket from another origin: %s", ws.headers.get("origin"))
        await ws.close(code=1008)  # before accept: the browser sees HTTP 403
        return
    await ws.accept()
    if not token_matches(ws.query_params.get("token"), ws.app.state.token):
        await ws.send_text(
            json.dumps(
                {
                    "type": "error",
                    "code": "unauthorized",
                    "message": "open the URL printed by the server (it carries ?token=...), "
                    "or add ?token=<token> to the socket URL",
                }
            )
        )
        await ws.close(code=1008, reason="missing or wrong token")
        return
    conn = Connection(ws, runtime)
    # The first client to stream frames (or send a control request) while nobody does becomes
    # the operator until it disconnects; the others are viewers.
    await conn.send_json(
        {
            "type": "hello",
            "protocol": PROTOCOL_VERSION,
            "role": "viewer" if runtime.has_operator() else "operator",
            "setup": runtime.spec.setup,
        }
    )
    status_task = asyncio.create_task(conn.status_loop())
    twin = getattr(ws.app.state, "twin", None)
    pose_task = asyncio.create_task(conn.pose_loop(twin)) if twin is not None else None
    try:
        while not conn.closed:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                break
            if message.get("bytes") is not None:
                await conn.on_bytes(message["bytes"])
            elif message.get("text") is not None:
                await conn.on_text(message["text"])
            # A queued message is returned without yielding to the event loop: yield here, or a
            # flooding client would starve REST requests and the other sockets.
            await asyncio.sleep(0)
    except WebSocketDisconnect:
        pass
    finally:
        conn.closed = True
        status_task.cancel()
        await runtime.video.drop(conn.id, "socket closed")
        if pose_task is not None:
            pose_task.cancel()
        runtime.release_operator(conn.id)
