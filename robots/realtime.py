"""Threads the operating system can tell apart, and real-time scheduling for those that must run
the moment they wake (Linux SCHED_FIFO).

Used by the control core and the server's event loop (server/worker.py re-exports these) and
by drivers' streaming threads (robots/drivers/franka.py); docs/architecture.md "Scheduling".
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Collection
from typing import Any

__all__ = [
    "make_realtime",
    "name_native_thread",
    "name_new_threads",
    "name_python_threads",
    "name_this_thread",
    "real_time_allowed",
    "start_thread",
]

_COMM_BYTES = 15  # Linux keeps a thread's name in 16 bytes, the last one NUL


def name_native_thread(thread: threading.Thread) -> None:
    """Give a started thread's OS thread its Python name (first 15 bytes), so `top -H`,
    `ps -L -o tid,comm,cls,rtprio` and `chrt -p TID` show "control-loop" rather than "python"
    (Python < 3.14 does not). Best effort: a no-op where /proc is missing (not Linux)."""
    tid = thread.native_id
    if tid is None:
        return
    name = thread.name.encode("utf-8", "replace")[:_COMM_BYTES]
    with contextlib.suppress(OSError), open(f"/proc/self/task/{tid}/comm", "wb") as comm:
        comm.write(name)


def name_this_thread(name: str) -> None:
    """Name the calling thread `name`, in Python and in the OS: for a thread a library started
    (the event loop's executor, viser's callback pool). Cheap when it already has that name."""
    thread = threading.current_thread()
    if thread.name != name:
        thread.name = name
        name_native_thread(thread)


def name_new_threads(before: Collection[threading.Thread], name: str) -> None:
    """Name `name` (`name-1`, `name-2`, … when several) every thread not in `before`: those a
    library's constructor just started, such as viser's server loop."""
    new = [t for t in threading.enumerate() if t not in before and t.native_id is not None]
    for i, thread in enumerate(new):
        thread.name = name if len(new) == 1 else f"{name}-{i + 1}"
        name_native_thread(thread)


def name_python_threads() -> None:
    """Give every Python thread but the main one its Python name in the OS: for those a library
    started without it (the video service sweeps once a viewer's peer is up)."""
    main = threading.main_thread()
    for thread in threading.enumerate():
        if thread is not main:
            name_native_thread(thread)


def start_thread(
    target: Callable[..., Any], name: str, *args: Any, daemon: bool = True
) -> threading.Thread:
    """Start `target(*args)` in a new thread called `name`, named so in the OS as well."""
    thread = threading.Thread(target=target, args=args, name=name, daemon=daemon)
    thread.start()
    name_native_thread(thread)
    return thread


def real_time_allowed(priority: int, inherited_nice: int) -> int:
    """The SCHED_FIFO priority to use: none when the server was started nicer than normal
    (`nice -n 19 xrteach serve` is a background job, and stays one)."""
    return priority if inherited_nice <= 0 else 0


def make_realtime(priority: int, tid: int | None = None) -> str:
    """Put thread `tid` (default: the calling one) under SCHED_FIFO at `priority` (1–99).

    A real-time thread runs as soon as it wakes, ahead of every normal thread on the machine,
    which nice alone does not give (the scheduler lets a running thread finish its slice first).
    It suits a thread that sleeps most of the time, as the control loop does; the kernel keeps
    5 % of each second for normal threads whatever real-time threads do. Returns how the thread
    is scheduled now ("SCHED_FIFO 20", or "normal (…why not…)"): never raises.
    """
    if priority <= 0:
        return "normal"
    tid = threading.get_native_id() if tid is None else tid
    try:
        # RESET_ON_FORK: threads it starts (and processes) are normal ones again.
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(tid, policy, os.sched_param(priority))
    except (AttributeError, OSError) as exc:  # not Linux, or no CAP_SYS_NICE / RT budget
        return (
            f"normal (real-time not allowed: {exc}; allow it with an rtprio limit "
            f"≥ {priority} for this user (/etc/security/limits.conf) or CAP_SYS_NICE, or pass "
            "--rt-priority 0; docs/architecture.md)"
        )
    return f"SCHED_FIFO {priority}"
