"""`xrteach` command line: `serve` runs the server, `robots` lists the setups."""

from __future__ import annotations

import argparse
import errno
import io
import logging
import os
import socket
import sys
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from server.config import Settings


def _add_settings_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per Settings field (`--no-dashboard` for `no_dashboard`), defaults from env."""
    for name, field in Settings.model_fields.items():
        flag = "--" + name.replace("_", "-")
        help_text = field.description or ""
        if field.annotation is bool:
            parser.add_argument(flag, dest=name, action="store_true", default=None, help=help_text)
            continue
        choices = None
        if typing.get_origin(field.annotation) is typing.Literal:
            choices = list(typing.get_args(field.annotation))
        parser.add_argument(
            flag,
            dest=name,
            default=None,
            choices=choices,
            help=f"{help_text} (default: {field.default})",
        )


def _settings_from_args(args: argparse.Namespace) -> Settings:
    given = {k: v for k, v in vars(args).items() if k in Settings.model_fields and v is not None}
    return Settings(**given)


def _port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return False
            raise
    return True


def _qr(text: str) -> str:
    try:
        import qrcode
    except ImportError:  # pragma: no cover - a dependency, but never fatal for the banner
        return ""
    qr = qrcode.QRCode(border=1)
    qr.add_data(text)
    out = io.StringIO()
    qr.print_ascii(out=out, invert=True)
    return out.getvalue()


def banner(settings: Settings, lan: list[str]) -> str:
    scheme = settings.scheme()
    port = settings.port
    bind = settings.bind_host()
    lines = ["", f"xrteach — serving robot setup '{settings.robot}'", ""]
    shown = {**settings.model_dump(), "token": "***"}  # the token is in the URLs below only
    lines.append("settings: " + ", ".join(f"{k}={v}" for k, v in shown.items()))
    lines.append("")
    query = f"?token={settings.token}" if settings.token else ""
    urls: list[str] = []
    if bind in ("0.0.0.0", "::"):
        urls += [f"{scheme}://{ip}:{port}/{query}" for ip in lan]
    elif bind not in ("127.0.0.1", "localhost", "::1"):
        urls.append(f"{scheme}://{bind}:{port}/{query}")
    local = f"{scheme}://localhost:{port}/"
    if urls:
        lines.append(f"  Headset (Quest browser, same network):  {urls[0]}")
        for u in urls[1:]:
            lines.append(f"                                          {u}")
        if scheme == "https":
            lines.append("    first visit: accept the self-signed certificate (Advanced → Proceed)")
    lines.append(
        f"  Headset over USB: adb reverse tcp:{port} tcp:{port}, then open {local}"
        + query
        + ("" if settings.http else "  (plain HTTP: add --http)")
    )
    lines.append(f"  Desktop emulator (no headset):          {local}{query}&emulate=1")
    lines.append(f"  API docs:                               {local}docs")
    lines.append(f"  Live status:                            {local}api/status")
    lines.append(
        "  REST calls that change state need: Authorization: Bearer <the token= of these URLs>"
    )
    if not settings.no_dashboard:
        lines.append(f"  Dashboard (desktop browser):            {local}dashboard/{query}")
    if settings.http and bind not in ("127.0.0.1", "localhost", "::1"):
        lines.append(
            "  WARNING: plain HTTP on a network interface: anyone on it can reach the robot"
        )
    if urls:
        lines.append("")
        lines.append(f"  Scan with the headset: {urls[0]}")
        lines.append(_qr(urls[0]))
    return "\n".join(lines)


class _RedactTokens(logging.Filter):
    """Secrets out of every record a handler writes; the record's format and args stay usable.

    Each string argument is redacted in place (uvicorn's access formatter unpacks its five
    args, so they must stay); a secret that only shows once the message is put together (the
    websockets debug dump logs a header's name and value as two args) replaces the message with
    its redacted text.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        from server.auth import redact

        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple) and record.args:
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
            try:
                full = record.getMessage()
            except (TypeError, ValueError):
                return True  # the handler reports the bad format itself
            clean = redact(full)
            if clean != full:
                record.msg, record.args = clean, ()
        return True


_REDACT = _RedactTokens()


def _redact_tokens_in_logs() -> None:
    """Every handler that writes logs filters secrets, whichever logger a record came from.

    A filter on a logger sees only that logger's own records, not those propagated from its
    children (websockets.server, the dashboard relay's client): so the filter goes on handlers.
    """
    for name in ("", "uvicorn", "uvicorn.error", "uvicorn.access", "websockets"):
        for handler in logging.getLogger(name).handlers:
            if _REDACT not in handler.filters:
                handler.addFilter(_REDACT)


def serve(args: argparse.Namespace) -> int:
    try:
        settings = _settings_from_args(args)
    except ValidationError as exc:
        for err in exc.errors():
            flag = "--" + "-".join(str(p) for p in err["loc"]).replace("_", "-")
            print(f"xrteach: {flag}: {err['msg']}", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    from robots.registry import UnknownSetup, get_setup

    try:
        setup = get_setup(settings.robot)
    except UnknownSetup as exc:
        print(f"xrteach: --robot: {exc}", file=sys.stderr)
        return 2
    if setup.backend_for(settings.backend) is None:
        print(
            f"xrteach: --backend: setup {settings.robot!r} can be driven by "
            f"{', '.join(setup.backends)}, not {settings.backend!r} (see `xrteach robots`)",
            file=sys.stderr,
        )
        return 2
    if setup.make_sim is not None:  # our scenes' tasks (libero's worker resolves its own)
        from robots.registry import UnknownTask

        if settings.task.strip() and setup.backend_for(settings.backend) != "sim":
            print(
                f"xrteach: --task: the {settings.backend} backend has no success checks; "
                "--task picks a task of the simulation (--backend sim)",
                file=sys.stderr,
            )
            return 2
        try:
            setup.task(settings.task)
        except UnknownTask as exc:
            print(f"xrteach: --task: {exc}", file=sys.stderr)
            return 2
    host = settings.bind_host()
    if not _port_free(host, settings.port):
        print(
            f"xrteach: port {settings.port} on {host} is already in use: "
            "choose another with --port (or XRTEACH_PORT)",
            file=sys.stderr,
        )
        return 2

    import uvicorn

    from robots.base import RobotUnavailable
    from robots.menagerie import ModelUnavailable
    from server.app import create_app
    from server.hardening import TimedHttpProtocol
    from server.tls import config_dir, ensure_certificate, lan_addresses

    lan = lan_addresses()
    ssl: dict[str, Any] = {}
    if not settings.http:
        cert_dir = settings.cert_dir or config_dir()
        cert, key = ensure_certificate(Path(cert_dir), lan)
        ssl = {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}
    if settings.token is None:
        from server.auth import new_token

        settings = settings.model_copy(update={"token": new_token()})
    try:
        app = create_app(settings, freeze_heap=True)
        # A driver connects here, before anything is served: no half-started server.
        app.state.runtime.connect()
    except (ModelUnavailable, RobotUnavailable) as exc:
        print(f"xrteach: {exc}", file=sys.stderr)
        return 2
    from server.terminal import HELP, watch_terminal

    print(banner(settings, lan), flush=True)
    if watch_terminal(app.state.runtime.session) is not None:
        print(HELP, flush=True)
    config = uvicorn.Config(
        app,
        host=host,
        port=settings.port,
        log_level=settings.log_level,
        ws_max_size=2 * 1024 * 1024,
        ws_ping_interval=5.0,
        ws_ping_timeout=10.0,
        lifespan="on",
        access_log=settings.log_level == "debug",
        # closes connections that do not finish their headers in time
        http=type("Timed", (TimedHttpProtocol,), {"header_timeout_s": settings.request_timeout}),
        timeout_keep_alive=5,
        **ssl,
    )
    _redact_tokens_in_logs()  # after uvicorn.Config: it installs its log handlers
    uvicorn.Server(config).run()
    return 0


def robots_cmd(_: argparse.Namespace) -> int:
    from robots.registry import get_setup, setup_names

    for name in setup_names():
        setup = get_setup(name)
        spec = setup.spec
        dof = len(spec.arm_joint_names)
        grippers = len(spec.gripper_names)
        cams = ", ".join(spec.cameras) or "none"
        hands = "".join(f" + {len(h.joint_names)}-DoF hand" for h in spec.hands)
        backends = ", ".join(get_setup(name).backends)
        print(
            f"{name:16s} {dof} arm DoF{hands} + {grippers} gripper(s), "
            f"{spec.control_rate_hz:.0f} Hz, cameras: {cams}, backends: {backends} — "
            f"{spec.description}"
        )
        for line in setup.task_lines():
            print(line)
        for line in setup.details() if setup.details is not None else ():
            print(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # Headless rendering by default, set before anything imports MuJoCo or PyOpenGL; PyOpenGL
    # must agree with MuJoCo, or the GL context fails with "no platform library".
    gl = os.environ.setdefault("MUJOCO_GL", "egl")
    if gl in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    parser = argparse.ArgumentParser(prog="xrteach", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_serve = sub.add_parser("serve", help="run the teleoperation server")
    _add_settings_flags(p_serve)
    p_serve.set_defaults(func=serve)
    p_robots = sub.add_parser("robots", help="list the robot setups")
    p_robots.set_defaults(func=robots_cmd)
    from server.recording.commands import add_commands

    add_commands(sub)  # episodes list|check, replay
    from server.demos.cli import add_command as add_demos

    add_demos(sub)  # demos
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":
    sys.exit(main())
