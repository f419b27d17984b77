"""HTTP hardening: timeouts for slow or half-open requests, and security headers on every page.

- `TimedHttpProtocol` (uvicorn's httptools protocol): a connection must finish a request's headers
  within HEADER_TIMEOUT_S of opening (or of the request's first byte), else it is closed.
- `RequestLimits` (ASGI): a request body must arrive within BODY_TIMEOUT_S, else 408.
- `JsonBodies` (ASGI): an API body without a content type, or sent as a form (curl's `-d`
  default), is read as the JSON it is.
- `SecurityHeaders` (ASGI): nosniff, no framing (CSP frame-ancestors 'none' + X-Frame-Options),
  no referrer (the headset URL carries the token), a CSP per page, HSTS over TLS.
"""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from server.text import printable

log = logging.getLogger(__name__)

HEADER_TIMEOUT_S = 10.0
BODY_TIMEOUT_S = 10.0

_COMMON = "base-uri 'none'; object-src 'none'; frame-ancestors 'none'; form-action 'self'"
# The headset page: one bundled module script, WebGL textures from blobs, the socket and REST.
CSP_PAGE = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; media-src 'self' blob:; connect-src 'self'; "
    f"font-src 'self' data:; worker-src 'self' blob:; {_COMMON}"
)
# viser's client is one HTML file with inline scripts, blob workers and WebAssembly (zstd, and a
# sorter whose Emscripten embind glue calls `Function(...)`: 'unsafe-eval', as 'wasm-unsafe-eval'
# covers compiling WebAssembly only). Inline scripts already run here; the other pages allow neither.
CSP_DASHBOARD = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' blob:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "connect-src 'self' data: blob:; font-src 'self' data:; worker-src 'self' blob:; "
    f"{_COMMON}"
)
# Swagger UI (served from static/swagger/, no CDN): its styles are inline, its logo is data:.
CSP_DOCS = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    f"img-src 'self' data:; connect-src 'self'; {_COMMON}"
)


def csp_for(path: str) -> str:
    if path.startswith("/dashboard"):
        return CSP_DASHBOARD
    if path.startswith(("/docs", "/swagger/")):
        return CSP_DOCS
    return CSP_PAGE


class TimedHttpProtocol(HttpToolsProtocol):
    """Closes a connection that does not finish a request's headers in HEADER_TIMEOUT_S."""

    header_timeout_s = HEADER_TIMEOUT_S

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._header_timer: asyncio.TimerHandle | None = None
        self._arm_header_timer()

    def _arm_header_timer(self) -> None:
        self._cancel_header_timer()
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _cancel_header_timer(self) -> None:
        timer = getattr(self, "_header_timer", None)
        if timer is not None:
            timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            log.info(
                "closed a connection that sent no complete request in %.0f s", self.header_timeout_s
            )
            self.transport.close()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm_header_timer()

    def on_headers_complete(self) -> None:
        self._cancel_header_timer()
        super().on_headers_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)


class RequestLimits:
    """A request body that does not arrive in `body_timeout_s` gets 408 and the socket closes.

    The 408 is sent from here (FastAPI would turn any error while reading the body into a 400);
    the app then sees a disconnect, and whatever it still sends is dropped.
    """

    def __init__(self, app: ASGIApp, body_timeout_s: float = BODY_TIMEOUT_S) -> None:
        self.app = app
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        body_done = False
        started = False
        timed_out = False

        async def timed_receive() -> Message:
            nonlocal body_done, timed_out, started
            if body_done or timed_out:
                return await receive() if not timed_out else {"type": "http.disconnect"}
            try:
                message = await asyncio.wait_for(receive(), self.body_timeout_s)
            except TimeoutError:
                timed_out = True
                log.info(
                    "%s %s: the request body did not come in time",
                    scope["method"],
                    printable(scope["path"]),
                )
                if not started:
                    started = True
                    await send(_timeout_response(self.body_timeout_s))
                    await send(
                        {"type": "http.response.body", "body": _timeout_body(self.body_timeout_s)}
                    )
                return {"type": "http.disconnect"}
            if message["type"] != "http.request" or not message.get("more_body", False):
                body_done = True
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if timed_out:
                return  # the 408 went out already
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        await self.app(scope, timed_receive, tracked_send)


def _timeout_body(seconds: float) -> bytes:
    return json.dumps(
        {
            "error": {
                "code": "request_timeout",
                "message": f"the request body did not arrive in {seconds:.0f} s",
            }
        }
    ).encode()


def _timeout_response(seconds: float) -> Message:
    return {
        "type": "http.response.start",
        "status": 408,
        "headers": [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(_timeout_body(seconds))).encode()),
            (b"connection", b"close"),
        ],
    }


FORM = b"application/x-www-form-urlencoded"


class JsonBodies:
    """Every `/api/` body is JSON: one sent without a content type, or labelled a form (what
    `curl -d '{...}'` sends without `-H 'Content-Type: application/json'`), is read as JSON, so
    it parses instead of getting a 422 that names no header. Safe to accept: no endpoint takes a
    form, and a state change needs the `Authorization` header, which a cross-site form cannot
    send.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            scope["type"] == "http"
            and scope["method"] in ("POST", "PUT", "PATCH")
            and scope["path"].startswith("/api/")
        ):
            headers = [(k, v) for k, v in scope["headers"] if k != b"content-type"]
            given = [v for k, v in scope["headers"] if k == b"content-type"]
            if not given or given[0].split(b";")[0].strip().lower() == FORM:
                headers.append((b"content-type", b"application/json"))
                scope = {**scope, "headers": headers}
        await self.app(scope, receive, send)


class SecurityHeaders:
    """Security headers on every HTTP response (pages, API, static files, errors)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra: list[tuple[bytes, bytes]] = [
            (b"x-content-type-options", b"nosniff"),
            (b"x-frame-options", b"DENY"),
            (b"referrer-policy", b"no-referrer"),
            (b"cross-origin-opener-policy", b"same-origin"),
            (b"content-security-policy", csp_for(scope["path"]).encode()),
        ]
        if scope.get("scheme") == "https":
            extra.append((b"strict-transport-security", b"max-age=31536000"))

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers: list[Any] = list(message.get("headers", []))
                present = {bytes(k).lower() for k, _ in headers}
                headers += [(k, v) for k, v in extra if k not in present]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)
