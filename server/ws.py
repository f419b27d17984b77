"""`WS /ws`: binary hand frames in, JSON control messages both ways (docs/protocol.md)."""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import time
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect
from pydantic import BaseModel
from starlette.websockets import WebSocketState
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from server.auth import origin_allowed, token_matches
from server.cameras.webrtc import VideoError
from server.control import ReceivedFrame
from server.hearing import Hearing
from server.messages import (
    Ack,
    ClientMessage,
    Engage,
    ErrorMessage,
    EstopClear,
    Hello,
    MessageError,
    Pause,
    Pong,
    RecordStart,
    RecordStop,
    RobotHome,
    Role,
    Scale,
    VideoRequest,
    VideoStats,
    WebrtcAnswer,
    decode_client,
    dump_json,
)
from server.protocol import (
    FLAG_LEFT_CONTROLLER,
    FLAG_LEFT_HAND,
    FLAG_RIGHT_CONTROLLER,
    FLAG_RIGHT_HAND,
    PROTOCOL_VERSION,
    FrameError,
    decode_frame,
    peek_t_ms,
)
from server.runtime import Runtime
from server.session import SessionError
from server.text import encoded_size, printable

log = logging.getLogger(__name__)

MAX_TEXT_BYTES = 64 * 1024
# A socket whose rejected messages keep coming for a second (gaps under a second, at least
# GARBAGE_MIN_MESSAGES of them) with no accepted frame or control request in between is closed
# with 1008. Pings do not count as accepted: they keep nothing alive.
GARBAGE_CLOSE_AFTER_NS = 1_000_000_000
GARBAGE_MIN_MESSAGES = 5
ERROR_INTERVAL_NS = 1_000_000_000  # at most one error message per code per second
STATUS_INTERVAL_S = 0.1
# Frames closer together than this are skipped undecoded (counted): no headset renders above
# 1 kHz, and a flooding client must not turn the event loop into a decoder that starves the rest.
MIN_FRAME_GAP_NS = 1_000_000
# The twin's pose messages (60 Hz at the source): look twice per period, so polling does not
# beat against the producer and halve the rate.
POSE_POLL_S = 1 / 120

# The key under which a received message carries its socket read's time.monotonic_ns(); the
# socket's key in its scope; the lifespan state's key of the server's `Hearing`.
READ_NS = "xrteach.read_ns"
READER = "xrteach.reader"
HEARING = "xrteach.hearing"

_conn_ids = itertools.count(1)
TRACKED_INPUT = FLAG_LEFT_HAND | FLAG_RIGHT_HAND | FLAG_LEFT_CONTROLLER | FLAG_RIGHT_CONTROLLER

NOT_OPERATOR = (
    "only the operator can do that: the first tracked hand frame takes a free lease, "
    'or send {"type": "take_over"}'
)
# Kinds only the lease holder may send (a viewer gets not_operator before any value check).
OPERATOR_ONLY = frozenset(
    {"engage", "pause", "scale", "estop_clear", "robot_home", "robot_recover"}
    | {"record_start", "record_stop"}
)


class _StampingQueue(asyncio.Queue[Any]):
    """The protocol's queue of ASGI events: each received message gets its read's time."""

    def __init__(self, protocol: ReadStampedProtocol) -> None:
        super().__init__()
        self._protocol = protocol

    def put_nowait(self, item: Any) -> None:
        if item.get("type") == "websocket.receive":
            item[READ_NS] = self._protocol.read_ns
        super().put_nowait(item)


class ReadStampedProtocol(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, with each message stamped at the socket read that brought
    it (`READ_NS`): the earliest the server knew of a frame. The handler runs later (the event
    loop hands the message on), and under load much later; the watchdog and the pipeline
    latency start at the read (docs/architecture.md, "Timestamps and staleness").

    While uvicorn has paused reading (its handler has messages queued), the socket holds the
    server's `Hearing` back at its last read: what came after waits in the kernel, unheard.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.read_ns = 0
        self.queue = _StampingQueue(self)

    def _hearing(self) -> Hearing | None:
        hearing = self.app_state.get(HEARING)
        return hearing if isinstance(hearing, Hearing) else None

    def handle_connect(self, event: Any) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)
        if scope is not None:
            scope[READER] = id(self)  # the handler names its socket to the hearing by it

    def data_received(self, data: bytes) -> None:
        self.read_ns = time.monotonic_ns()  # the messages parsed from `data` came in this read
        super().data_received(data)
        hearing = self._hearing()
        if self.read_paused and hearing is not None:
            hearing.hold(id(self), self.read_ns)

    async def receive(self) -> Any:
        message = await super().receive()
        hearing = self._hearing()
        if not self.read_paused and hearing is not None:
            hearing.release(id(self))  # reading again: the kernel's bytes will be read
        return message

    def connection_lost(self, exc: Exception | None) -> None:
        hearing = self._hearing()
        if hearing is not None:
            hearing.release(id(self))
        super().connection_lost(exc)


def role(runtime: Runtime, conn_id: int) -> Role:
    """What a socket is told: "operator" (holds the lease), "viewer" (another does), "none"."""
    if runtime.is_operator(conn_id):
        return "operator"
    return "viewer" if runtime.has_operator() else "none"


class Connection:
    """One client socket: its seq tracking, garbage timer and rate-limited errors."""

    def __init__(self, ws: WebSocket, runtime: Runtime) -> None:
        self.ws = ws
        self.runtime = runtime
        self.id = next(_conn_ids)
        self.newest_seq: int | None = None
        self.last_accepted_ns = 0
        # The operator's own clock: its newest frame time [ms], and the longest gap between
        # its frames since the last one handed to the core (a silence in a late-read batch).
        self.sent_ms: float | None = None
        self.sender_gap_ms = 0.0
        self.reader = ws.scope.get(READER)  # its ReadStampedProtocol (None under a test client)
        self.bad_since_ns: int | None = None  # start of the current run of rejected input
        self.bad_last_ns = 0
        self.bad_count = 0
        self._last_error_ns: dict[str, int] = {}
        self.closed = False

    async def send_json(self, message: BaseModel) -> None:
        """Send one message of server/messages.py (validated when it was built)."""
        await self.send_text(dump_json(message))

    async def send_text(self, text: str) -> None:
        if self.closed or self.ws.application_state is not WebSocketState.CONNECTED:
            return
        try:
            await self.ws.send_text(text)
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
        await self.send_json(ErrorMessage(code=code, message=message))

    async def rejected(self, code: str, message: str, now_ns: int) -> None:
        """Count a rejected input; close the socket after a second of nothing else."""
        self.runtime.telemetry.frame_rejected(code)
        if self.bad_since_ns is None or now_ns - self.bad_last_ns > GARBAGE_CLOSE_AFTER_NS:
            self.bad_since_ns, self.bad_count = now_ns, 0  # a new run of junk
        self.bad_last_ns = now_ns
        self.bad_count += 1
        await self.error(code, message)
        if (
            now_ns - self.bad_since_ns >= GARBAGE_CLOSE_AFTER_NS
            and self.bad_count >= GARBAGE_MIN_MESSAGES
        ):
            log.warning("closing connection %d: only rejected input for 1 s", self.id)
            self.closed = True
            await self.ws.close(code=1008, reason="only invalid input for 1 s")

    def accepted(self) -> None:
        """A valid frame or control request ends a run of junk (a ping does not)."""
        self.bad_since_ns = None

    # -- binary ------------------------------------------------------------------------------------
    def note_sent(self, data: bytes) -> None:
        """Follow the sender's frame timestamps, skipped frames too: after a stall of this
        server, a gap between them is a silence the server could not hear."""
        t_ms = peek_t_ms(data)
        if t_ms is None:
            return
        if self.sent_ms is not None and t_ms > self.sent_ms:
            self.sender_gap_ms = max(self.sender_gap_ms, t_ms - self.sent_ms)
        if self.sent_ms is None or t_ms > self.sent_ms:
            self.sent_ms = t_ms

    async def on_bytes(self, data: bytes, t_read: int | None = None) -> None:
        t_woke = time.monotonic_ns()
        t_recv = t_read or t_woke  # the socket read, where the server stamps it
        runtime = self.runtime
        runtime.expire_idle_operator(t_recv)
        if runtime.has_operator() and not runtime.is_operator(self.id):
            runtime.telemetry.frame_rejected("not_operator")
            await self.error(
                "not_operator", "another client is the operator; frames from this one are ignored"
            )
            return
        self.note_sent(data)
        if t_woke - self.last_accepted_ns < MIN_FRAME_GAP_NS:  # this loop's CPU: its own clock
            runtime.telemetry.frame_skipped()
            return
        try:
            frame = decode_frame(data, self.newest_seq)
        except FrameError as exc:
            await self.rejected(exc.code, exc.message, t_recv)
            return
        self.newest_seq = frame.seq
        self.last_accepted_ns = t_woke
        self.accepted()
        # The lease goes to a valid frame with a tracked hand or controller (validated above,
        # never before); the holder renews it with every valid frame.
        if not runtime.is_operator(self.id) and not frame.flags & TRACKED_INPUT:
            return
        if not runtime.claim_operator(self.id, t_recv):
            runtime.telemetry.frame_rejected("not_operator")
            await self.error(
                "not_operator", "another client is the operator; frames from this one are ignored"
            )
            return
        runtime.hearing.operator_reader = self.reader  # whose paused reads hold `heard` back
        gap_ns, self.sender_gap_ms = int(self.sender_gap_ms * 1e6), 0.0
        runtime.submit_frame(
            ReceivedFrame(
                frame, t_recv, time.monotonic_ns(), t_woke_ns=t_woke, sender_gap_ns=gap_ns
            )
        )

    # -- text ----------------------------------------------------------------------------------------
    async def on_text(self, text: str) -> None:
        now = time.monotonic_ns()
        # In bytes: a character is up to 4 of them in UTF-8, so only long texts need counting.
        if len(text) > MAX_TEXT_BYTES // 4 and encoded_size(text) > MAX_TEXT_BYTES:
            await self.rejected(
                "too_large", f"text messages are at most {MAX_TEXT_BYTES} bytes in UTF-8", now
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
        if message["type"] != "ping":
            self.accepted()
        try:
            await self.handle(message)
        except Exception:  # a bug in one handler must not drop the socket or the server
            log.exception("connection %d: handling %.40r failed", self.id, message["type"])
            await self.error(
                "server_error",
                "the server could not handle that message (logged)",
                rate_limited=False,
            )

    async def handle(self, message: dict[str, Any]) -> None:
        if message["type"] in OPERATOR_ONLY and not self.runtime.is_operator(self.id):
            await self.error("not_operator", NOT_OPERATOR, rate_limited=False)
            return
        try:
            msg = decode_client(message)  # unknown_type, bad_value, ... (server/messages.py)
        except MessageError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)
            return
        await self.dispatch(msg)

    async def dispatch(self, msg: ClientMessage) -> None:
        kind = msg.type
        session = self.runtime.session
        if msg.type == "ping":
            await self.send_json(Pong(t_ms=msg.t_ms, server_ns=time.monotonic_ns()))
            return
        if msg.type == "estop":  # anyone connected may stop the robot
            session.estop("e-stop from a headset")
            await self.ack(kind)
            return
        if isinstance(msg, (RecordStart, RecordStop)):
            await self.record(msg)
            return
        if isinstance(msg, (VideoRequest, WebrtcAnswer, VideoStats)):
            await self.video(msg)
            return
        if msg.type == "take_over":  # an explicit hand-over: the old operator becomes a viewer
            self.runtime.take_over(self.id)
            await self.ack(kind)
            return
        try:
            if isinstance(msg, Engage):
                session.engage()
            elif isinstance(msg, Pause):
                session.pause("paused by the operator")
            elif isinstance(msg, EstopClear):
                session.clear_estop()
            elif isinstance(msg, RobotHome):
                self.runtime.home()
            elif isinstance(msg, Scale):
                session.set_scale(msg.scale)  # the range is checked by the session, as for REST
            else:  # robot_recover
                await asyncio.to_thread(self.runtime.recover)  # a driver may take a while
        except SessionError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)
            return
        await self.ack(kind)

    async def record(self, msg: RecordStart | RecordStop) -> None:
        """Recording from the headset HUD: the same service as REST (commit runs off the loop)."""
        recorder = self.runtime.recorder
        try:
            if isinstance(msg, RecordStart):
                result = await asyncio.to_thread(recorder.start, msg.task)
            else:
                result = await asyncio.to_thread(recorder.stop, msg.keep)
        except SessionError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)
            return
        self.runtime.status_changed()
        await self.send_json(
            Ack.model_validate(
                {
                    "request": msg.type,
                    "state": self.runtime.session.state.value,
                    "recording": result,
                }
            )
        )

    async def video(self, msg: VideoRequest | WebrtcAnswer | VideoStats) -> None:
        """WebRTC signaling (docs/protocol.md, "Video"): any client may watch the cameras."""
        video = self.runtime.video
        try:
            if isinstance(msg, VideoRequest):
                await self.send_json(await video.offer(self.id, self.send_json))
            elif isinstance(msg, WebrtcAnswer):
                await video.answer(self.id, msg.sdp)
            else:
                video.report(self.id, msg)
        except VideoError as exc:
            await self.error(exc.code, exc.message, rate_limited=False)

    async def ack(self, kind: str) -> None:
        self.runtime.status_changed()  # before the ack: a status read after it shows the change
        await self.send_json(Ack(request=kind, state=self.runtime.session.state.value))

    async def status_loop(self) -> None:
        failures = 0
        while not self.closed:
            await asyncio.sleep(STATUS_INTERVAL_S)
            self.runtime.expire_idle_operator()
            try:
                text = self.runtime.status_message_json(role(self.runtime, self.id))
            except Exception:  # e.g. a status field server/messages.py does not define: a bug
                failures += 1
                if failures == 1:  # once per socket: the log must not fill at 10 Hz
                    log.exception("connection %d: the status does not fit its model", self.id)
                    await self.error(
                        "server_error", "the server could not build its status (logged)"
                    )
                continue
            await self.send_text(text)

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
        log.warning(
            "refused a WebSocket from another origin: %s", printable(ws.headers.get("origin"))
        )
        await ws.close(code=1008)  # before accept: the browser sees HTTP 403
        return
    await ws.accept()
    if not token_matches(ws.query_params.get("token"), ws.app.state.token):
        unauthorized = ErrorMessage(
            code="unauthorized",
            message="open the URL printed by the server (it carries ?token=...), "
            "or add ?token=<token> to the socket URL",
        )
        await ws.send_text(dump_json(unauthorized))
        await ws.close(code=1008, reason="missing or wrong token")
        return
    conn = Connection(ws, runtime)
    # Nobody is the operator at connect: the first valid hand frame takes a free lease.
    runtime.expire_idle_operator()
    await conn.send_json(
        Hello(protocol=PROTOCOL_VERSION, role=role(runtime, conn.id), setup=runtime.spec.setup)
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
                await conn.on_bytes(message["bytes"], message.get(READ_NS))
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
