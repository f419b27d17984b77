"""The FastAPI app factory: routes, the socket, static files and the runtime's lifespan."""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import AsyncIterator, Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from server import worker
from server.api import router
from server.auth import MUTATING_METHODS, new_token, require_token_middleware
from server.config import Settings
from server.core.launch import CoreLaunch
from server.dashboard.gate import dashboard_socket
from server.dashboard.gate import router as dashboard_router
from server.hardening import JsonBodies, RequestLimits, SecurityHeaders
from server.messages import FIELD_ERRORS, EstopBody, refusal
from server.recording.routes import router as recording_router
from server.runtime import Runtime
from server.session import SessionError
from server.text import printable
from server.twin.routes import router as twin_router
from server.worker import (
    OBSERVER_NICE,
    make_realtime,
    name_this_thread,
    pool_thread_started,
    real_time_allowed,
)
from server.ws import HEARING, websocket_endpoint

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"

_MISSING_PAGE = """<!doctype html><meta charset="utf-8"><title>xrteach</title>
<h1>xrteach server is running</h1>
<p>The headset page is not built: run <code>make install</code> (or <code>npm run build</code>).</p>
<p>API docs: <a href="/docs">/docs</a>, live status: <a href="/api/status">/api/status</a>.</p>"""


# /docs without inline script (the CSP allows scripts from this server only, see hardening.py).
_DOCS_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>xrteach API</title><link rel="stylesheet" href="/swagger/swagger-ui.css"></head>
<body><div id="swagger-ui"></div><script src="/swagger/swagger-ui-bundle.js"></script>
<script src="/docs/init.js"></script></body></html>"""
_DOCS_INIT = """window.ui = SwaggerUIBundle({url: "/openapi.json", dom_id: "#swagger-ui",
  deepLinking: true, presets: [SwaggerUIBundle.presets.apis]});"""
_NO_SWAGGER = """<!doctype html><meta charset="utf-8"><title>xrteach API</title>
<p>Swagger UI is not built: run <code>make install</code> (it copies it from the npm package
swagger-ui-dist into static/swagger/). The API description is at
<a href="/openapi.json">/openapi.json</a>.</p>"""


def _error(status: int, code: str, message: str) -> JSONResponse:
    return JSONResponse({"error": {"code": code, "message": message}}, status_code=status)


def dashboard_url(settings: Settings) -> str:
    """The dashboard's address on this server (without the token)."""
    return f"{settings.scheme()}://localhost:{settings.port}/dashboard/"


def _start_dashboard(runtime: Runtime, settings: Settings) -> Any:
    """viser on a private loopback port, reached only through /dashboard (server/dashboard)."""
    from server.dashboard import Dashboard

    dashboard = Dashboard(runtime, port=settings.dashboard_port, public_url=dashboard_url(settings))
    dashboard.start()
    runtime.dashboard = dashboard
    return dashboard


def _make_twin(runtime: Runtime) -> Any:
    """The headset twin (server/twin); None if it cannot be made: teleoperation goes on without."""
    from server.twin import Twin

    try:
        return Twin(runtime)
    except Exception:
        log.exception("the robot twin is unavailable for setup %s", runtime.spec.setup)
        return None


def create_app(
    settings: Settings | None = None,
    runtime: Runtime | None = None,
    *,
    freeze_heap: bool = False,
    core: CoreLaunch | None = None,
) -> FastAPI:
    """The server. `freeze_heap`: once started, put what start-up made out of the garbage
    collector's reach (`server.worker.freeze_heap`); for a process that is only this server
    (`xrteach serve`), not for one that hosts other things (a test runner). `core`: the control
    core process, spawned before this module was imported (`xrteach serve`)."""
    settings = settings or Settings()
    if settings.token is None:  # safe by default: nobody moves the robot without the token
        settings = settings.model_copy(update={"token": new_token()})
    assert settings.token is not None
    runtime = runtime or Runtime(settings, core=core)
    twin = _make_twin(runtime)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[dict[str, object]]:
        # The loop's executor runs aiortc's video encoders (and `to_thread` calls): nicer
        # threads, so the event loop itself gets the CPU first (docs/architecture.md).
        asyncio.get_running_loop().set_default_executor(
            ThreadPoolExecutor(
                thread_name_prefix="executor",
                initializer=pool_thread_started,
                initargs=(OBSERVER_NICE,),
            )
        )
        name_this_thread("xrteach")  # the loop's thread: so `ps -L`, `top -H` show it
        # The loop reads the operator's frames and e-stops: real time (below the core's control
        # thread), so a busy machine does not make it wait for a CPU (docs/architecture.md).
        priority = real_time_allowed(
            max(1, settings.rt_priority // 2) if settings.rt_priority else 0,
            os.getpriority(os.PRIO_PROCESS, 0),
        )
        runtime.event_loop_scheduling = make_realtime(priority)
        log.info("event loop: %s", runtime.event_loop_scheduling)
        runtime.start()
        heartbeat = asyncio.create_task(runtime.hearing.run())
        if twin is not None:
            twin.start()
        dashboard = None
        try:
            if not settings.no_dashboard:
                dashboard = _start_dashboard(runtime, settings)
            if freeze_heap:
                frozen, before_ms, after_ms = worker.freeze_heap()
                log.info(
                    "garbage collector: %d objects frozen; a full collection takes %.1f ms "
                    "(was %.1f ms)",
                    frozen,
                    after_ms,
                    before_ms,
                )
            # uvicorn hands the lifespan's state to its protocols: the socket reader holds the
            # hearing back while its reading is paused (server/ws.py ReadStampedProtocol).
            yield {HEARING: runtime.hearing}
        finally:
            heartbeat.cancel()
            if dashboard is not None:
                runtime.dashboard = None
                dashboard.stop()
            await runtime.video.close()  # every WebRTC peer
            if twin is not None:
                twin.stop()
            runtime.stop()

    app = FastAPI(
        title="xrteach",
        version="0.1.0",
        description="WebXR hand-tracking teleoperation: REST control and live status. "
        "The hand stream and JSON control messages use WS /ws (docs/protocol.md).",
        lifespan=lifespan,
        docs_url=None,  # our own /docs: Swagger UI from static/swagger/, no CDN
        redoc_url=None,
    )
    app.state.runtime = runtime
    app.state.settings = settings
    app.state.twin = twin
    app.state.token = settings.token
    app.middleware("http")(require_token_middleware(settings.token))
    app.add_middleware(JsonBodies)

    @app.middleware("http")
    async def fresh_status_after_a_change(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        """A call that changed something: the status its caller reads next is built anew."""
        response = await call_next(request)
        if request.method in MUTATING_METHODS and request.url.path.startswith("/api/"):
            runtime.status_changed()
        return response

    app.add_middleware(RequestLimits, body_timeout_s=settings.request_timeout)
    app.add_middleware(SecurityHeaders)  # outermost: on every response, errors included

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        if not (STATIC_DIR / "swagger" / "swagger-ui-bundle.js").exists():
            return HTMLResponse(_NO_SWAGGER, status_code=503)
        return HTMLResponse(_DOCS_PAGE)

    @app.get("/docs/init.js", include_in_schema=False)
    def docs_init() -> Response:
        return Response(_DOCS_INIT, media_type="application/javascript")

    @app.exception_handler(SessionError)
    async def session_error(_: Request, exc: SessionError) -> JSONResponse:
        return _error(exc.status, exc.code, exc.message)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        kind = request.url.path.removeprefix("/api/").replace("/", "_")
        # An e-stop is never refused for its body: it stops first, then says what was wrong.
        stopped = ""
        if request.url.path == "/api/estop":
            runtime.session.estop(EstopBody().reason)
            stopped = "the robot is e-stopped (with the default reason); "
        for err in exc.errors():  # a field of server/messages.py: the socket's code and words
            loc = tuple(err.get("loc", ()))
            if len(loc) >= 2 and loc[0] == "body" and loc[1] in FIELD_ERRORS:
                refused = refusal(kind, {**err, "loc": loc[1:]})
                return _error(422, refused.code, stopped + refused.message)
        parts = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
            parts.append(f"{where}: {err.get('msg', 'invalid')}")
        return _error(422, "bad_request", stopped + ("; ".join(parts) or "invalid request body"))

    @app.exception_handler(Exception)
    async def unexpected_error(request: Request, exc: Exception) -> JSONResponse:
        log.exception("%s %s failed", request.method, printable(request.url.path))
        return _error(
            500,
            "server_error",
            f"the server failed on this request ({type(exc).__name__}); see its log",
        )

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return _error(exc.status_code, code, str(exc.detail))

    app.include_router(router)
    app.include_router(recording_router)
    app.include_router(twin_router)
    app.include_router(dashboard_router)
    app.add_api_websocket_route("/ws", websocket_endpoint)
    app.add_api_websocket_route("/dashboard", dashboard_socket)

    static_dir = STATIC_DIR
    if (static_dir / "index.html").exists():
        app.mount("/", StaticFiles(directory=static_dir, html=True), name="static")
    else:

        @app.get("/", include_in_schema=False)
        def missing_page() -> HTMLResponse:
            return HTMLResponse(_MISSING_PAGE)

    return app
