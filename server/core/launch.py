"""Spawning the control core process, before the server imports its web stack.

`xrteach serve` calls `spawn_core` as soon as its flags are checked, so the core's own start-up
(its imports, the robot's model, the first snapshot: ~2 s) runs while the server imports
FastAPI, aiortc and viser (~2.4 s); `ProcessCore` (server/core/process.py) then takes the
launched process over and waits for it to say it is ready. Only what spawning needs is imported
here: the shared block, the pipes and the settings.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import multiprocessing as mp
import signal
import time
from collections.abc import Iterator
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from server.config import Settings
from server.core.shm import FRAME_SLOT_BYTES, SeqSlot, SharedBlock
from server.telemetry import Telemetry

SNAPSHOT_BYTES = 4 << 20  # JSON of one snapshot (a LIBERO scene's qpos included): ~10-40 kB


@dataclasses.dataclass(frozen=True)
class Layout:
    """Offsets of the slots in the one shared block."""

    frames: int
    snapshot: int
    hearing: int
    telemetry: int
    size: int

    @classmethod
    def make(cls) -> Layout:
        frames = 0
        snapshot = frames + SeqSlot.bytes_needed(FRAME_SLOT_BYTES)
        hearing = (snapshot + SeqSlot.bytes_needed(SNAPSHOT_BYTES) + 63) // 64 * 64
        telemetry = hearing + 64
        return cls(frames, snapshot, hearing, telemetry, telemetry + Telemetry.shared_bytes())


@dataclasses.dataclass(frozen=True)
class CoreLaunch:
    """A core process started and not yet ready: the server's ends of its pipes and memory."""

    settings_json: str  # the settings it was started with (`ProcessCore` checks they agree)
    process: BaseProcess
    block: SharedBlock
    layout: Layout
    model_path: Path  # where the core saves a simulation's model (MJB) for the server
    fast: Connection  # immediate commands (engage, pause, e-stop, …)
    slow: Connection  # start, home, recover, sim reset; the ready message comes on it
    wake: Connection  # the server writes a byte per frame; the control loop waits on it
    started_s: float  # time.monotonic() at spawn


@contextlib.contextmanager
def _stop_signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread while it starts the core, which inherits the
    mask and ignores them before it unblocks them (child.py): one sent to the process group in
    the meantime reaches the server when this ends, and never the core."""
    # multiprocessing's resource tracker, started by the first spawn, unblocks both once it
    # runs: started first, so the core is spawned with them still blocked.
    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _core_entry(*args: Any) -> None:
    """The spawned process's target, so that the server never imports the core's modules."""
    from server.core.child import core_main

    core_main(*args)


def spawn_core(settings: Settings) -> CoreLaunch:
    """Start the core process for `settings` (final: the token included); returns at once."""
    layout = Layout.make()
    block = SharedBlock.create("core", layout.size)
    # Unlinked by `ProcessCore` once both sides mapped it; this is for a server that fails
    # before it gets there (the core itself, a daemon, ends with the server).
    atexit.register(block.unlink)
    ctx = mp.get_context("spawn")  # a fresh interpreter: no locks or threads inherited
    fast_parent, fast_child = ctx.Pipe()
    slow_parent, slow_child = ctx.Pipe()
    wake_r, wake_w = ctx.Pipe(duplex=False)
    model_path = block.path.with_name(block.path.name + ".mjb")
    settings_json = settings.model_dump_json()
    process = ctx.Process(
        target=_core_entry,
        name="xrteach-core",
        args=(
            settings_json,
            str(block.path),
            dataclasses.asdict(layout),
            str(model_path),
            fast_child,
            slow_child,
            wake_r,
        ),
        daemon=True,
    )
    started = time.monotonic()
    with _stop_signals_blocked():
        process.start()
    # It ignores SIGTERM (child.py), so multiprocessing's `terminate` at exit would wait for it:
    # a server that exits before `ProcessCore` took it over (or after, once that has closed its
    # pipes and waited) kills what is left.
    atexit.register(_kill_if_alive, process)
    for conn in (fast_child, slow_child, wake_r):
        conn.close()
    return CoreLaunch(
        settings_json=settings_json,
        process=process,
        block=block,
        layout=layout,
        model_path=model_path,
        fast=fast_parent,
        slow=slow_parent,
        wake=wake_w,
        started_s=started,
    )


def _kill_if_alive(process: BaseProcess) -> None:
    if process.is_alive():
        process.kill()
        process.join(2.0)
