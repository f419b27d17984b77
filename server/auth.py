"""Who may move the robot: a token on `/ws` and on every mutating REST call, and an Origin check.

Read-only calls (`GET /api/status`, `/api/telemetry`, episode listings, `/docs`) stay open so a
monitor needs no secret; anything that changes state needs `Authorization: Bearer <token>`.
"""

from __future__ import annotations

import hmac
import re
from collections.abc import Awaitable, Callable
from urllib.parse import urlsplit

from fastapi import Request, Response
from fastapi.responses import JSONResponse

from server.config import new_token as new_token  # made there: `serve` needs it before this

MUTATING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
_SECRETS_IN_TEXT = [
    re.compile(r"(token=)[^&\s\"']+"),
    re.compile(r"(authorization:\s*bearer\s+)[^\s\"']+", re.IGNORECASE),
    re.compile(r"(xrteach_dashboard=)[^;\s\"']+"),
    re.compile(r"(x-xrteach-dashboard-proxy:\s*)[^\s\"']+", re.IGNORECASE),
]


def token_matches(given: str | None, expected: str) -> bool:
    return given is not None and hmac.compare_digest(given.encode(), expected.encode())


def redact(text: str) -> str:
    """Hide secrets in text that may reach a log: ?token=, Bearer headers, dashboard cookies."""
    for pattern in _SECRETS_IN_TEXT:
        text = pattern.sub(r"\1***", text)
    return text


def origin_allowed(origin: str | None, host: str | None) -> bool:
    """Browsers send Origin on WebSockets: it must be this server (same host:port).

    A client without Origin (a script, a test, a robot-side tool) is not a browser page and is
    judged by its token alone.
    """
    if origin is None:
        return True
    if origin == "null" or host is None:
        return False
    return urlsplit(origin).netloc.lower() == host.lower()


def bearer_token(request: Request) -> str | None:
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def require_token_middleware(
    token: str,
) -> Callable[[Request, Callable[[Request], Awaitable[Response]]], Awaitable[Response]]:
    async def middleware(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        if (
            request.method in MUTATING_METHODS
            and request.url.path.startswith("/api/")
            and not token_matches(bearer_token(request), token)
        ):
            return JSONResponse(
                {
                    "error": {
                        "code": "unauthorized",
                        "message": "this call changes the robot's state: send "
                        "'Authorization: Bearer <token>' with the token printed at start-up "
                        "(the token= part of the headset URL), or set one with --token",
                    }
                },
                status_code=401,
            )
        return await call_next(request)

    return middleware
