"""`xrteach` command line: `serve` runs the server, `robots` lists the setups."""

from __future__ import annotations

import argparse
import errno
import io
import logging
import os
import signal
import socket
import sys
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from server.config import Settings, default_text, env_name

if TYPE_CHECKING:
    from robots.spec import RobotSpec

log = logging.getLogger("server.cli")


def _default_note(name: str, is_bool: bool) -> str:
    """The help's last words: the default, or the XRTEACH_ variable in force and the default."""
    env = env_name(name)
    value = os.environ.get(env)
    if value is not None:
        shown = "***" if name == "token" else value  # a secret stays out of the help
        return f" [{env}={shown} in force; default: {default_text(name)}]"
    return "" if is_bool else f" [default: {default_text(name)}]"


def _add_settings_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per Settings field (`--no-dashboard` for `no_dashboard`); the values left as
    None are the XRTEACH_ variables' or the defaults (`_settings_from_args`)."""
    for name, field in Settings.model_fields.items():
        flag = "--" + name.replace("_", "-")
        is_bool = field.annotation is bool
        help_text = (field.description or "").replace("%", "%%") + _default_note(name, is_bool)
        if is_bool:
            parser.add_argument(flag, dest=name, action="store_true", default=None, help=help_text)
            continue
        choices = None
        if typing.get_origin(field.annotation) is typing.Literal:
            choices = list(typing.get_args(field.annotation))
        parser.add_argument(flag, dest=name, default=None, choices=choices, help=help_text)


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


def _given_flags(settings: Settings, given: set[str]) -> str:
    """The settings given by flag or XRTEACH_ variable, as flags (`--port 9000 --http`)."""
    parts = []
    for name in Settings.model_fields:
        if name not in given:
            continue
        flag = "--" + name.replace("_", "-")
        value = getattr(settings, name)
        if isinstance(value, bool):
            parts.append(flag if value else f"{flag}=false")
        elif name == "token":
            parts.append(f"{flag} ***")
        elif name == "dashboard_port":  # viser's private port: nobody is told (docs/safety.md)
            parts.append(f"{flag} (private)")
        else:
            parts.append(f"{flag} {value if str(value) else repr('')}")
    return " ".join(parts) or "none (all defaults)"


def summary(
    settings: Settings,
    *,
    backend: str,
    task: str = "",
    cert_dir: Path | None = None,
    cameras: Sequence[str] = (),
    given: set[str] | None = None,
) -> list[str]:
    """The start-up summary: what is served and where, each value as resolved."""
    bind = settings.bind_host()
    where = {"0.0.0.0": "all IPv4 interfaces", "::": "all interfaces"}.get(bind, "this address")
    lines = [
        f"xrteach — serving robot setup '{settings.robot}' ({backend}"
        + (f", task {task})" if task else ")"),
        f"  listening     {settings.scheme()}://{bind}:{settings.port} ({where})",
        "  certificate   "
        + (f"{cert_dir} (self-signed)" if cert_dir is not None else "none (plain HTTP, --http)"),
        f"  dataset       {settings.dataset_dir().resolve()}: {settings.fps} samples/s, "
        f"camera video recorded as {settings.video_codec} (--video-codec)",
    ]
    if cameras:
        lines.append(
            f"  cameras       {', '.join(cameras)} at {settings.camera_size}, "
            f"{settings.camera_fps:g} frames/s; streamed to the headset as {settings.stream_codec} "
            "(--stream-codec)"
        )
    else:
        lines.append("  cameras       none (nothing streamed to the headset or recorded as video)")
    lines.append(f"  given         {_given_flags(settings, given or set())}")
    return lines


def banner(
    settings: Settings,
    lan: list[str],
    *,
    backend: str = "sim",
    task: str = "",
    cert_dir: Path | None = None,
    cameras: Sequence[str] = (),
    given: set[str] | None = None,
) -> str:
    scheme = settings.scheme()
    port = settings.port
    bind = settings.bind_host()
    lines = [
        "",
        *summary(
            settings, backend=backend, task=task, cert_dir=cert_dir, cameras=cameras, given=given
        ),
    ]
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


class _SafeRecords(logging.Filter):
    """Every record a handler writes is data: secrets redacted, control characters escaped.

    Each string argument (and each argument that is not a number: an exception, a path) is
    redacted and escaped through `server.text.printable` in place (uvicorn's access formatter
    unpacks its five args, so they must stay); a secret or control character that only shows
    once the message is put together (the websockets debug dump logs a header's name and value
    as two args) replaces the message with its clean text. Attacker-controllable values (an
    Origin, a path, a header, a task name, a reason) reach the terminal as `\\x9b`, never as
    the byte that would drive it (docs/safety.md).
    """

    def filter(self, record: logging.LogRecord) -> bool:
        from server.auth import redact
        from server.text import printable

        def clean(value: object) -> object:
            if value is None or isinstance(value, (bool, int, float)):
                return value
            if not isinstance(value, str):
                text = str(value)
                safe = printable(redact(text))
                return value if safe == text else safe
            return printable(redact(value))

        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple) and record.args:
            record.args = tuple(clean(a) for a in record.args)
        elif isinstance(record.args, dict) and record.args:
            record.args = {k: clean(v) for k, v in record.args.items()}
        try:
            full = record.getMessage()
        except (TypeError, ValueError):
            return True  # the handler reports the bad format itself
        safe = printable(redact(full))
        if safe != full:
            record.msg, record.args = safe, ()
        return True


_SAFE = _SafeRecords()


def _redact_tokens_in_logs() -> None:
    """Every handler that writes logs filters secrets and escapes control characters, whichever
    logger a record came from.

    A filter on a logger sees only that logger's own records, not those propagated from its
    children (websockets.server, the dashboard relay's client): so the filter goes on handlers.
    """
    for name in ("", "uvicorn", "uvicorn.error", "uvicorn.access", "websockets"):
        for handler in logging.getLogger(name).handlers:
            if _SAFE not in handler.filters:
                handler.addFilter(_SAFE)


def _fail(message: str) -> int:
    """A start-up error: one line with the fix; its traceback only at --log-level debug."""
    log.debug("start-up failed: %s", message, exc_info=sys.exc_info()[0] is not None)
    print(f"xrteach: {message}", file=sys.stderr)
    return 2


def _make_server(config: Any) -> Any:
    """uvicorn's server, stopped in order by SIGINT or SIGTERM, at once by a second one."""
    import uvicorn

    class Server(uvicorn.Server):
        # uvicorn raises a caught signal again once it has stopped (a KeyboardInterrupt
        # traceback for SIGINT): the stop it asked for is done, so this server just returns.
        def handle_exit(self, sig: int, frame: FrameType | None) -> None:
            name = signal.Signals(sig).name
            if self.should_exit:
                # The core halts the robot when its pipes close, and exits (server/core/child.py).
                print(
                    f"xrteach: {name} again: exiting at once, an episode being recorded is cut "
                    "(the next start recovers it, docs/recording.md)",
                    file=sys.stderr,
                    flush=True,
                )
                os._exit(128 + sig)
            log.info(
                "%s: stopping: the robot is held, an episode being recorded is kept "
                "(again: at once)",
                name,
            )
            self.should_exit = True

    return Server(config)


def serve(args: argparse.Namespace) -> int:
    try:
        return _serve(args)
    except KeyboardInterrupt:  # Ctrl-C before the server runs: the core exits with us
        print("xrteach: interrupted while starting", file=sys.stderr)
        return 130


def _serve(args: argparse.Namespace) -> int:
    try:
        settings = _settings_from_args(args)
    except ValidationError as exc:
        for err in exc.errors():
            flag = "--" + "-".join(str(p) for p in err["loc"]).replace("_", "-")
            print(f"xrteach: {flag}: {err['msg']}", file=sys.stderr)
        return 2
    given = {k for k, v in vars(args).items() if k in Settings.model_fields and v is not None}
    given |= {k for k in Settings.model_fields if env_name(k) in os.environ}
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    from robots.registry import UnknownSetup, get_setup

    try:
        setup = get_setup(settings.robot)
    except UnknownSetup as exc:
        return _fail(f"--robot: {exc}")
    backend = setup.backend_for(settings.backend)
    if backend is None:
        return _fail(
            f"--backend: setup {settings.robot!r} can be driven by "
            f"{', '.join(setup.backends)}, not {settings.backend!r} (see `xrteach robots`)"
        )
    task = ""
    if setup.make_sim is not None:  # our scenes' tasks (libero's worker resolves its own)
        from robots.registry import UnknownTask

        if settings.task.strip() and backend != "sim":
            return _fail(
                f"--task: the {settings.backend} backend has no success checks; "
                "--task picks a task of the simulation (--backend sim)"
            )
        try:
            scene_task = setup.task(settings.task)
        except UnknownTask as exc:
            return _fail(f"--task: {exc}")
        task = scene_task.name if scene_task is not None else ""
    else:
        task = settings.task or settings.libero_task
    from server.cameras import parse_devices, selected_sim_cameras

    try:  # before anything starts: these fail as one line, not from inside the runtime
        cameras = selected_sim_cameras(settings.cameras, setup.spec.cameras)
        if setup.make_sim is not None and backend != "sim":
            cameras = []  # a real robot has no scene to render (the runtime warns)
        cameras += [name for name, _device in parse_devices(settings.camera_devices)]
    except ValueError as exc:
        return _fail(str(exc))
    size = settings.synthetic_camera_size
    cameras += [f"synthetic{i} ({size})" for i in range(settings.synthetic_cameras)]
    host = settings.bind_host()
    if not _port_free(host, settings.port):
        return _fail(
            f"port {settings.port} on {host} is already in use: "
            "choose another with --port (or XRTEACH_PORT)"
        )
    if settings.token is None:
        from server.config import new_token

        settings = settings.model_copy(update={"token": new_token()})
    core = None
    if settings.core == "process":  # its start-up runs while the server imports its own
        from server.core.launch import spawn_core

        core = spawn_core(settings)

    import uvicorn

    from robots.base import RobotUnavailable
    from robots.menagerie import ModelUnavailable
    from server.app import create_app
    from server.hardening import TimedHttpProtocol
    from server.tls import config_dir, ensure_certificate, lan_addresses
    from server.ws import ReadStampedProtocol

    lan = lan_addresses()
    ssl: dict[str, Any] = {}
    cert_dir: Path | None = None
    if not settings.http:
        cert_dir = Path(settings.cert_dir or config_dir()).resolve()
        cert, key = ensure_certificate(cert_dir, lan)
        ssl = {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}
    app = None
    try:
        app = create_app(settings, freeze_heap=True, core=core)
        # A driver connects here, before anything is served: no half-started server.
        app.state.runtime.connect()
    except (ModelUnavailable, RobotUnavailable) as exc:
        code = _fail(str(exc))
        if app is not None:
            app.state.runtime.stop()  # the core process, told in order
        return code
    from server.terminal import HELP, watch_terminal

    print(
        banner(settings, lan, backend=backend, task=task, cert_dir=cert_dir, cameras=cameras,
               given=given),
        flush=True,
    )  # fmt: skip
    if watch_terminal(app.state.runtime.session) is not None:
        print(HELP, flush=True)

    config = uvicorn.Config(
        app,
        host=host,
        port=settings.port,
        log_level=settings.log_level,
        ws=ReadStampedProtocol,  # each message stamped at its socket read (server/ws.py)
        ws_max_size=2 * 1024 * 1024,
        # No permessage-deflate: it compressed every socket's 10 Hz status (the same text for
        # all) once per socket. With 100 idle sockets, /api/status p50 / p99 were 131 / 2398 ms
        # with it and 43 / 322 ms without (bench_status on the shared 2-core host, load average
        # 22 and 14: noisy). viser's own server turns it off too ("too slow").
        ws_per_message_deflate=False,
        ws_ping_interval=5.0,
        ws_ping_timeout=10.0,
        lifespan="on",
        access_log=settings.log_level == "debug",
        # closes connections that do not finish their headers in time
        http=type("Timed", (TimedHttpProtocol,), {"header_timeout_s": settings.request_timeout}),
        timeout_keep_alive=5,
        # a stop waits this long for open requests and sockets, then closes them
        timeout_graceful_shutdown=1,
        **ssl,
    )
    _redact_tokens_in_logs()  # after uvicorn.Config: it installs its log handlers
    server = _make_server(config)
    server.run()
    return 0 if server.started else 1


def end_effectors(spec: RobotSpec) -> str:
    """What `xrteach robots` says a setup moves: "7-DoF arm + gripper", "2 × (7-DoF arm +
    gripper)", "7-DoF arm + 16-DoF hand"."""
    hands = {h.arm or h.name: h for h in spec.hands}
    parts = []
    for arm in spec.arms:
        hand = hands.get(arm.name)
        tool = (
            f"{len(hand.joint_names)}-DoF hand"
            if hand is not None
            else "gripper"
            if arm.gripper is not None
            else "no gripper"
        )
        parts.append(f"{len(arm.joint_names)}-DoF arm + {tool}")
    if len(parts) > 1 and len(set(parts)) == 1:
        return f"{len(parts)} × ({parts[0]})"
    return ", ".join(parts)


def robots_cmd(_: argparse.Namespace) -> int:
    from robots.registry import get_setup, setup_names

    for name in setup_names():
        setup = get_setup(name)
        spec = setup.spec
        cams = ", ".join(spec.cameras) or "none"
        backends = ", ".join(setup.backends)
        print(
            f"{name:16s} {end_effectors(spec)}, {spec.control_rate_hz:.0f} Hz, cameras: {cams}, "
            f"backends: {backends} — {spec.description}"
        )
        for line in setup.task_lines():
            print(line)
        for line in setup.details() if setup.details is not None else ():
            print(line)
    return 0


def needs_command(parser: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    """What a command with subcommands does when none is given: say which there are."""

    def missing(_: argparse.Namespace) -> int:
        print(parser.format_help(), file=sys.stderr)
        print(f"{parser.prog}: which command? one of those listed above", file=sys.stderr)
        return 2

    return missing


def main(argv: Sequence[str] | None = None) -> int:
    # Headless rendering by default, set before anything imports MuJoCo or PyOpenGL; PyOpenGL
    # must agree with MuJoCo, or the GL context fails with "no platform library".
    gl = os.environ.setdefault("MUJOCO_GL", "egl")
    if gl in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    parser = argparse.ArgumentParser(
        prog="xrteach",
        description="Teleoperate a robot from a WebXR headset's hand tracking and record "
        "LeRobot datasets. `xrteach COMMAND --help` shows a command's options.",
    )
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    parser.set_defaults(func=needs_command(parser))
    p_serve = sub.add_parser(
        "serve",
        help="run the teleoperation server",
        usage="xrteach serve [options]",
        description="Serve the headset page, the REST API and the dashboard, and drive the "
        "robot setup. Each option is also an XRTEACH_<NAME> environment variable (the option "
        "wins); docs/configuration.md says more of each.",
    )
    _add_settings_flags(p_serve)
    p_serve.set_defaults(func=serve)
    p_robots = sub.add_parser("robots", help="list the robot setups, their tasks and backends")
    p_robots.set_defaults(func=robots_cmd)
    from server.recording.commands import add_commands

    add_commands(sub, needs_command)  # episodes list|check|export, replay
    from server.demos.cli import add_command as add_demos

    add_demos(sub)  # demos
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":
    sys.exit(main())
