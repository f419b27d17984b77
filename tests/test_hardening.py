"""Hardening: security headers on every response, Swagger UI from this server, request timeouts,
HSTS over TLS, a private key that is 0600 from the start."""

from __future__ import annotations

import os
import socket
import ssl
import stat
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.tools.launch import RunningServer, start_server


def _assert_hardened(r: httpx.Response) -> None:
    h = r.headers
    where = f"{r.request.method} {r.request.url.path} ({r.status_code})"
    assert h.get("x-content-type-options") == "nosniff", where
    assert h.get("x-frame-options") == "DENY", where
    assert "frame-ancestors 'none'" in h.get("content-security-policy", ""), where
    assert h.get("referrer-policy") == "no-referrer", where  # the headset URL carries the token


def test_security_headers_on_every_response(server: RunningServer) -> None:
    responses = [
        server.get("/"),
        server.get("/app.js"),
        server.get("/api/status"),
        server.get("/docs"),
        server.get("/openapi.json"),
        server.get("/dashboard/"),  # --no-dashboard: 404, still with the headers
        server.get("/no/such/page"),
        httpx.post(server.base_url + "/api/estop", timeout=5),  # 401 from the token check
        server.post("/api/teleop/scale", {"scale": "x"}),  # 422
    ]
    assert [r.status_code for r in responses] == [200, 200, 200, 200, 200, 404, 404, 401, 422]
    for r in responses:
        _assert_hardened(r)
        assert "strict-transport-security" not in r.headers  # plain HTTP: HSTS means nothing
    page_csp = responses[0].headers["content-security-policy"]
    assert "script-src 'self';" in page_csp and "unsafe-eval" not in page_csp


def test_docs_come_from_this_server_not_a_cdn(server: RunningServer) -> None:
    page = server.get("/docs").text
    assert "<script" in page and "http" not in page.replace("/openapi.json", "")  # no other host
    assert "<script>" not in page  # no inline script: the CSP allows none
    js = server.get("/swagger/swagger-ui-bundle.js")
    assert js.status_code == 200 and len(js.content) > 500_000
    assert "javascript" in js.headers["content-type"]
    assert server.get("/swagger/swagger-ui.css").status_code == 200
    assert "SwaggerUIBundle" in server.get("/docs/init.js").text


@pytest.fixture(scope="module")
def tls_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(Path(tmp_path_factory.mktemp("tls")), "--request-timeout", "1", https=True)
    yield srv
    srv.stop()


def test_hsts_over_tls_and_a_private_key_that_was_never_readable(
    tls_server: RunningServer,
) -> None:
    r = tls_server.get("/api/status")
    assert r.headers.get("strict-transport-security") == "max-age=31536000"
    _assert_hardened(r)
    config = tls_server.log_path.parent / "config" / "xrteach"
    key = config / "key.pem"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert stat.S_IMODE(config.stat().st_mode) == 0o700
    assert not any(p.name.endswith(".tmp") for p in config.iterdir())


def test_key_file_is_created_0600_before_any_byte_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from server import tls

    modes: list[int] = []
    real_fdopen = os.fdopen

    def spy(fd: int, *a: object, **k: object):  # type: ignore[no-untyped-def]
        modes.append(stat.S_IMODE(os.fstat(fd).st_mode))
        return real_fdopen(fd, *a, **k)  # type: ignore[call-overload]

    monkeypatch.setattr(tls.os, "fdopen", spy)
    os.umask(0o022)
    _, key = tls.ensure_certificate(tmp_path / "certs", ["10.0.0.7"])
    assert modes == [0o600]  # the file was 0600 when it was still empty
    assert stat.S_IMODE(key.stat().st_mode) == 0o600


def _open_tls(srv: RunningServer) -> ssl.SSLSocket:
    port = int(srv.base_url.rsplit(":", 1)[1])
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    raw = socket.create_connection(("127.0.0.1", port), timeout=10)
    return ctx.wrap_socket(raw, server_hostname="localhost")


def _seconds_until_closed(conn: ssl.SSLSocket) -> tuple[float, bytes]:
    t0 = time.monotonic()
    got = b""
    try:
        while True:
            chunk = conn.recv(4096)
            if not chunk:
                break
            got += chunk
    except (ConnectionResetError, ssl.SSLError, TimeoutError):
        pass
    return time.monotonic() - t0, got


def test_half_open_requests_are_closed_after_the_request_timeout(
    tls_server: RunningServer,
) -> None:
    # Headers that never end.
    with _open_tls(tls_server) as conn:
        conn.sendall(b"GET /api/status HTTP/1.1\r\nHost: localhost\r\nX-Slow: 1\r\n")
        waited, got = _seconds_until_closed(conn)
    assert 0.8 < waited < 3.0 and got == b"", (waited, got)
    # Nothing at all after the TLS handshake.
    with _open_tls(tls_server) as conn:
        waited, got = _seconds_until_closed(conn)
    assert 0.8 < waited < 3.0 and got == b"", (waited, got)
    # A body that never comes: 408 in JSON.
    with _open_tls(tls_server) as conn:
        conn.sendall(
            b"POST /api/teleop/scale HTTP/1.1\r\nHost: localhost\r\n"
            + f"Authorization: Bearer {tls_server.token}\r\n".encode()
            + b'Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{"sca'
        )
        waited, got = _seconds_until_closed(conn)
    assert 0.8 < waited < 3.0, (waited, got)
    assert got.startswith(b"HTTP/1.1 408") and b"request_timeout" in got, got[:300]
    # And the server still answers.
    assert tls_server.get("/api/status").status_code == 200
