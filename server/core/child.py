"""The control core process: `LocalCore` behind the shared slots and the two command pipes.

Started by `ProcessCore` (server/core/process.py) with multiprocessing's spawn. It exits when
told to stop or when the server goes away (its pipes close): either way the robot is halted
and stopped first. It ignores SIGINT and SIGTERM: a terminal's Ctrl-C, `timeout` and systemd
signal the whole process group, and the stop is the server's to run in order (robot held,
recording kept, then this process told to stop); its workers (LIBERO's) inherit that.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import mujoco

from robots.base import RecoverFailed, RobotUnavailable
from robots.menagerie import ModelUnavailable
from robots.registry import UnknownBackend
from server.auth import redact
from server.config import Settings
from server.control import ControlSnapshot
from server.core import wire
from server.core.launch import SNAPSHOT_BYTES, Layout
from server.core.local import LocalCore
from server.core.process import error_reply
from server.core.shm import FRAME_SLOT_BYTES, SeqSlot, SharedBlock, SharedFrames
from server.hearing import Hearing
from server.session import SessionError
from server.telemetry import Telemetry
from server.worker import (
    freeze_heap,
    make_realtime,
    name_native_thread,
    real_time_allowed,
    start_thread,
)

log = logging.getLogger("server.core")

Op = Callable[..., Any]

# The core's scheduling priority, relative to the server's (nice; lower runs first). It needs
# little CPU but must get it on time: raised where the system allows it (root or CAP_SYS_NICE),
# else left as it is. Relative, so that a server started under `nice -n 19` stays a background
# job (its core at 9, and no real-time threads: `real_time_allowed`, server/worker.py).
CORE_NICE = -10


def _start(core: LocalCore) -> str:
    core.start()
    return core.control.scheduling  # what the control thread got (`make_realtime`)


def _reset_sim(core: LocalCore, seed: int | None = None) -> None:
    # The seed was checked at the door (REST body: an int in 0 … SEED_MAX); still an int here.
    core.reset_sim(None if seed is None else int(seed))


def _engage(core: LocalCore) -> str:
    core.frames.get()  # the newest frame's freshness first: it may not have been read yet
    return core.session.engage().value


FAST_OPS: dict[str, Op] = {
    "engage": _engage,
    "pause": lambda core, reason: core.session.pause(reason).value,
    "estop": lambda core, reason, t_ns: core.session.estop(reason, t_request_ns=t_ns).value,
    "clear_estop": lambda core: core.session.clear_estop().value,
    "set_scale": lambda core, scale: core.session.set_scale(float(scale)),
    "operator_changed": lambda core, connected: core.session.operator_changed(bool(connected)),
    "ping": lambda core: time.monotonic_ns(),
}
SLOW_OPS: dict[str, Op] = {
    "connect": lambda core: core.connect(),
    "start": _start,
    "stop": lambda core: None,  # the serve loop ends; the core stops on the way out
    "home": lambda core: core.home(),
    "recover": lambda core: core.recover(),
    "reset_sim": _reset_sim,
}


# Errors whose message says what to fix: the server's caller reports them (`xrteach serve`
# prints one line, REST replies carry it); a traceback only at --log-level debug.
_EXPECTED = (ModelUnavailable, RobotUnavailable, RecoverFailed, UnknownBackend)


def _ignore_group_signals() -> None:
    """SIGINT and SIGTERM ignored from here on, and by every process this one starts.

    `ProcessCore` starts this process with both blocked, so one sent to the group while it
    was starting waits, pending; ignoring them discards it, then they are unblocked.
    """
    stop_signals = {signal.SIGINT, signal.SIGTERM}
    for sig in stop_signals:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stop_signals)


def _serve(conn: Connection, ops: dict[str, Op], core: LocalCore) -> str:
    """Answer requests until `stop` or the server is gone; returns why it ended."""
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return "the server went away"
        rid: object = None
        try:
            request = json.loads(data)
            rid = request.get("id")
            op = ops[request["op"]]
            reply: dict[str, Any] = {"id": rid, "ok": True, "value": op(core, **request["args"])}
        except Exception as exc:  # every failure is a reply; the core stays up
            reply = {"id": rid, "ok": False, "error": error_reply(exc)}
            if isinstance(exc, _EXPECTED):
                log.debug("core request %r: %s", request.get("op"), exc, exc_info=True)
            elif not isinstance(exc, SessionError):
                log.warning("core request failed: %s", exc, exc_info=True)
        reply["session"] = list(core.session.versioned())
        try:
            conn.send_bytes(json.dumps(reply).encode())
        except (EOFError, OSError):
            return "the server went away"
        if reply["ok"] and ops is SLOW_OPS and request.get("op") == "stop":
            return "stopped"


def _lite(snap: ControlSnapshot) -> ControlSnapshot:
    """What crosses to the server: the inputs' source and clutch, not their poses."""
    inputs = {
        side: dataclasses.replace(s, position=None, rotation=None, joints=None, controller=None)
        for side, s in snap.inputs.items()
    }
    return dataclasses.replace(snap, inputs=inputs)


class _RedactFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        record.msg = redact(record.getMessage())
        record.args = ()
        return True


def core_main(
    settings_json: str,
    block_path: str,
    layout_fields: dict[str, int],
    model_path: str,
    fast: Connection,
    slow: Connection,
    wake: Connection,
) -> None:
    _ignore_group_signals()  # first: no Ctrl-C may land in the set-up below
    settings = Settings.model_validate_json(settings_json)
    threading.current_thread().name = "xrteach-core"  # `ps` shows the process so, not "python"
    name_native_thread(threading.current_thread())
    logging.basicConfig(
        level=settings.log_level.upper(),
        format="%(asctime)s %(levelname)s %(name)s [core]: %(message)s",
    )
    for handler in logging.getLogger().handlers:
        handler.addFilter(_RedactFilter())
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    inherited_nice = os.getpriority(os.PRIO_PROCESS, 0)
    try:  # before any thread starts: every thread of the core inherits it
        os.setpriority(os.PRIO_PROCESS, 0, max(-20, inherited_nice + CORE_NICE))
    except OSError as exc:
        log.info("the control core keeps its priority (nice %d not allowed: %s)", CORE_NICE, exc)
    rt_priority = real_time_allowed(settings.rt_priority, inherited_nice)
    layout = Layout(**layout_fields)
    try:
        block = SharedBlock(Path(block_path), layout.size, create=False)
    except FileNotFoundError:  # the server gave up on this start (a Ctrl-C) and removed it
        log.info("control core stopping: the server went away while it started")
        return
    telemetry = Telemetry(buffer=block.buf[layout.telemetry : layout.size])
    holder: list[LocalCore] = []

    def input_seen(t_ns: int, sender_gap_ns: int) -> None:
        if holder:
            holder[0].session.input_seen(t_ns, sender_gap_ns)

    frames = SharedFrames(
        SeqSlot(block.buf, layout.frames, FRAME_SLOT_BYTES), wake.fileno(), input_seen
    )
    try:
        core = LocalCore(settings, frames=frames, telemetry=telemetry)
    except Exception as exc:  # RobotUnavailable, UnknownBackend, a bad model: say so, exit
        with contextlib.suppress(OSError):  # the server may be gone already
            slow.send_bytes(json.dumps({"ok": False, "error": error_reply(exc)}).encode())
        return
    core.rt_priority = rt_priority
    hearing = Hearing(block.buf[layout.hearing : layout.hearing + Hearing.BYTES])
    core.session.heard_ns = hearing.heard_ns  # the server's event loop beats it
    holder.append(core)
    sim = core.sim
    if sim is not None:
        mujoco.mj_saveModel(sim.model, model_path)
    snapshots = SeqSlot(block.buf, layout.snapshot, SNAPSHOT_BYTES)

    def publish(snap: ControlSnapshot) -> None:
        payload = {
            "snap": _lite(snap),
            "session": core.session.versioned(),
            "qpos": sim.qpos_snapshot() if sim is not None else None,
        }
        data = wire.dumps(payload)
        if len(data) <= SNAPSHOT_BYTES:
            snapshots.write(data)

    core.control.on_publish = publish
    # A first snapshot before start (sims); a driver has no state before it connects, so its
    # first tick publishes the first one.
    with contextlib.suppress(Exception):
        core.control.publish(time.monotonic_ns())
    frozen, before_ms, after_ms = freeze_heap()
    log.info(
        "garbage collector: %d objects frozen; a full collection takes %.1f ms (was %.1f ms)",
        frozen,
        after_ms,
        before_ms,
    )
    ready = {"ok": True, "backend": core.backend, "sim_model": sim is not None}
    try:
        slow.send_bytes(json.dumps(ready).encode())
    except OSError:  # the server went away while this started (a Ctrl-C during its start-up)
        log.info("control core stopping: the server went away while it started")
        core.stop()
        return

    def serve_fast() -> None:  # e-stops must not wait for the CPU either
        make_realtime(rt_priority)
        _serve(fast, FAST_OPS, core)

    start_thread(serve_fast, "core-fast")
    why = _serve(slow, SLOW_OPS, core)
    log.info("control core stopping: %s", why)
    if why != "stopped":
        core.session.estop("the server went away")  # halt the robot before stopping it
    core.stop()
