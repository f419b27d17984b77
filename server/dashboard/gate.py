"""The dashboard's only door: viser's page and socket served through the xrteach server.

viser has no login hook, so it listens on a loopback port that nobody is told, and this module
serves its client page at `/dashboard/` and relays its socket at `WS /dashboard` — where the
token and Origin checks of the headset already live:

- `GET /dashboard/?token=<token>` checks the token, sets an HttpOnly, SameSite=Strict cookie
  (a value derived from the token: it opens the dashboard and nothing else) and redirects to
  `/dashboard/`, so the token leaves the address bar. Without the token or the cookie: 401.
- `WS /dashboard` needs the cookie (or `?token=`) and an Origin of this server (else HTTP 403
  before the handshake); then it opens viser's socket with a per-start secret header and relays
  messages both ways.
- viser's own port refuses every connection without that secret header (closed before viser
  reads a message), and a GUI event from a client that was not admitted is ignored
  (`Dashboard.admitted`), so the raw port is neither a view nor a control.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import logging
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.websockets import WebSocketState
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, WebSocketException
from websockets.typing import Subprotocol

from server.auth import origin_allowed, token_matches
from server.text import printable

log = logging.getLogger(__name__)

COOKIE = "xrteach_dashboard"
PROXY_HEADER = "X-Xrteach-Dashboard-Proxy"
MAX_MESSAGE_BYTES = 50 * 1024 * 1024  # viser's own limit (its render replies are large)

router = APIRouter(include_in_schema=False)

_DENIED_PAGE = """<!doctype html><meta charset="utf-8"><title>xrteach dashboard</title>
<h1>The dashboard needs the token</h1>
<p>Open the dashboard URL printed by <code>xrteach serve</code>: it ends in
<code>/dashboard/?token=…</code> (the same token as the headset URL, or the one given with
<code>--token</code>).</p>"""


def cookie_value(token: str) -> str:
    """What the dashboard cookie holds: derived from the token, good for the dashboard only."""
    return hmac.new(token.encode(), b"xrteach dashboard cookie", hashlib.sha256).hexdigest()


def client_page() -> Path:
    """viser's built single-file client (the page its own port would serve)."""
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


def _allowed(token: str | None, cookie: str | None, expected: str) -> bool:
    if token is not None:
        return token_matches(token, expected)
    return cookie is not None and hmac.compare_digest(
        cookie.encode(), cookie_value(expected).encode()
    )


def _denied(status: int = 401) -> HTMLResponse:
    return HTMLResponse(_DENIED_PAGE, status_code=status, headers={"Cache-Control": "no-store"})


@router.get("/dashboard")
def dashboard_no_slash(request: Request) -> Response:
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse("/dashboard/" + query, status_code=307)


@router.get("/dashboard/")
def dashboard_page(request: Request) -> Response:
    expected: str = request.app.state.token
    if request.app.state.runtime.dashboard is None:
        return HTMLResponse(
            "<!doctype html><title>xrteach</title><p>The dashboard is off (--no-dashboard).</p>",
            status_code=404,
        )
    token = request.query_params.get("token")
    if token is not None:
        if not token_matches(token, expected):
            return _denied()
        reply = RedirectResponse("/dashboard/", status_code=303)
        reply.set_cookie(
            COOKIE,
            cookie_value(expected),
            path="/dashboard",
            httponly=True,
            samesite="strict",
            secure=request.url.scheme == "https",
        )
        return reply
    if not _allowed(None, request.cookies.get(COOKIE), expected):
        return _denied()
    page = client_page()
    return Response(
        page.read_bytes(),
        media_type="text/html; charset=utf-8",
        headers={"Cache-Control": "no-store"},
    )


async def dashboard_socket(ws: WebSocket) -> None:
    """`WS /dashboard`: Origin and token first, then relay to viser's loopback socket."""
    origin = ws.headers.get("origin")
    if not origin_allowed(origin, ws.headers.get("host")):
        log.warning("refused a dashboard socket from another origin: %s", printable(origin))
        await ws.close(code=1008)  # before accept: the browser sees HTTP 403
        return
    expected: str = ws.app.state.token
    if not _allowed(ws.query_params.get("token"), ws.cookies.get(COOKIE), expected):
        log.warning("refused a dashboard socket without the token")
        await ws.close(code=1008)
        return
    dashboard: Any = ws.app.state.runtime.dashboard
    if dashboard is None or dashboard.port is None:
        await ws.close(code=1008)
        return
    offered = [Subprotocol(p) for p in ws.scope.get("subprotocols", [])]
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{dashboard.port}",
            subprotocols=offered or None,
            additional_headers={PROXY_HEADER: dashboard.proxy_secret},
            max_size=MAX_MESSAGE_BYTES,
            compression=None,
            open_timeout=5.0,
            ping_interval=None,
        )
    except (OSError, TimeoutError, WebSocketException) as exc:
        log.warning("dashboard socket: viser did not answer (%s)", type(exc).__name__)
        log.debug("dashboard socket: viser did not answer: %s", exc)  # names its private port
        await ws.close(code=1011)
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    await _relay(ws, upstream)


async def _relay(ws: WebSocket, upstream: ClientConnection) -> None:
    async def down() -> None:
        with contextlib.suppress(ConnectionClosed):
            async for message in upstream:
                if isinstance(message, bytes):
                    await ws.send_bytes(message)
                else:
                    await ws.send_text(message)

    async def up() -> None:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await upstream.close()
        code = upstream.close_code  # viser's reason (e.g. 1002: client and server versions differ)
        if ws.application_state is WebSocketState.CONNECTED:
            with contextlib.suppress(RuntimeError, WebSocketDisconnect, OSError):
                if code is not None and 1000 <= code < 5000 and code not in (1005, 1006):
                    await ws.close(code=code, reason=upstream.close_reason or "")
                else:
                    await ws.close()
