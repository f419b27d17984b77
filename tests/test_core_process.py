"""`--core process`: the control core in its own process (server/core/, docs/architecture.md).

Unit level: the shared slot never hands out a torn value, the snapshot codec round-trips a real
sim's snapshot and refuses unknown types. Server level (a real server, the default core): the
core ticks on while the whole server process is frozen (what a hung observer does at worst),
the watchdog pauses during the freeze, the e-stop latency is measured, a killed core is a fault
the server reports without dying, and a killed server takes its core with it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from server.config import Settings
from server.core import wire
from server.core.local import LocalCore
from server.core.shm import SeqSlot, SharedBlock
from server.telemetry import MISS_STAGES
from server.worker import make_realtime
from tests.conftest import RunningServer, start_server
from tests.tools.client import HandStreamer
from tests.tools.launch import engaged_operator


def test_shared_slot_never_hands_out_a_torn_value(tmp_path: Path) -> None:
    block = SharedBlock.create("test", SeqSlot.bytes_needed(1 << 16))
    try:
        slot = SeqSlot(block.buf, 0, 1 << 16)
        reader_view = SharedBlock(block.path, block.size, create=False)  # a second mapping
        reader = SeqSlot(reader_view.buf, 0, 1 << 16)
        stop = threading.Event()

        def write() -> None:
            k = 0
            while not stop.is_set():
                k += 1
                slot.write(bytes([k % 251]) * (1000 + k % 60000))  # one byte value, varying size

        writer = threading.Thread(target=write)
        writer.start()
        # Reads until 200 values came through (a fraction of a second here; a slow machine
        # only takes longer): every one whole, each newer than the last.
        seen, version = 0, -1
        deadline = time.monotonic() + 30.0
        while seen < 200 and time.monotonic() < deadline:
            data, v = reader.read(version)
            if data is None:
                continue
            assert v > version
            assert len(set(data)) == 1, "a read mixed two writes"
            seen, version = seen + 1, v
        stop.set()
        writer.join()
        assert seen == 200
        assert reader.read(version)[0] is None or reader.version() > version
    finally:
        block.unlink()


def test_a_slot_stuck_mid_write_reads_as_nothing_new_without_raising() -> None:
    block = SharedBlock.create("test", SeqSlot.bytes_needed(64))
    try:
        slot = SeqSlot(block.buf, 0, 64)
        slot.write(b"first")
        data, version = slot.read()
        assert data == b"first"
        header = np.ndarray((2,), np.int64, block.buf, 0)
        header[0] += 1  # a writer preempted between its two counter updates
        t = time.monotonic()
        assert slot.read(version - 1) == (None, version - 1)  # "nothing newer", no exception
        assert time.monotonic() - t < 0.05
        header[0] += 1  # the writer resumes and finishes
        assert slot.read(version)[1] == version + 1
    finally:
        block.unlink()


def test_snapshot_codec_round_trips_a_sim_snapshot_and_refuses_unknown_types() -> None:
    core = LocalCore(Settings(robot="panda", core="thread"))
    snap = core.control.publish(time.monotonic_ns())
    back = wire.loads(wire.dumps(snap))
    assert type(back) is type(snap) and back.tick == snap.tick
    np.testing.assert_array_equal(back.state.q, snap.state.q)
    assert back.state.q.dtype == snap.state.q.dtype
    ee, ee_back = snap.state.end_effectors["right"], back.state.end_effectors["right"]
    np.testing.assert_array_equal(ee_back.position, ee.position)
    assert back.health == snap.health
    with pytest.raises(wire.WireError):
        wire.from_wire({"@t": "Popen", "args": ["sh"]})
    with pytest.raises(wire.WireError):
        wire.to_wire(object())


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(Path(tmp_path_factory.mktemp("server")))
    try:
        yield srv
    finally:
        srv.stop()


def core_pid(server: RunningServer) -> int:
    core = server.status()["control"]["core"]
    assert core["mode"] == "process" and core["alive"]
    return int(core["pid"])


def ticks(server: RunningServer) -> int:
    return int(server.get("/api/telemetry").json()["control"]["ticks"])


def test_the_core_is_its_own_process(server: RunningServer) -> None:
    pid = core_pid(server)
    assert pid != server.process.pid
    stat = Path(f"/proc/{pid}/stat").read_text()
    ppid = int(stat.rsplit(")", 1)[1].split()[1])
    assert ppid == server.process.pid  # the server's child


def _policies(pid: int) -> dict[int, tuple[int, int]]:
    """Each thread of `pid`: (scheduling policy, real-time priority)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
        out[tid] = (policy, os.sched_getparam(tid).sched_priority)
    return out


def _thread_names(pid: int) -> dict[int, str]:
    """Each thread of `pid`: its name as the OS shows it (`ps -L`, `top -H`)."""
    return {
        int(task.name): (task / "comm").read_text().strip()
        for task in Path(f"/proc/{pid}/task").iterdir()
    }


def test_the_cores_threads_carry_their_names_in_the_os(server: RunningServer) -> None:
    names = set(_thread_names(core_pid(server)).values())
    assert {"xrteach-core", "control-loop", "core-fast", "sim-physics"} <= names, names


def test_core_and_server_freeze_their_start_up_heaps_for_the_garbage_collector(
    server: RunningServer,
) -> None:
    """A full collection holds the GIL: the control thread (core) or the event loop (server)
    waits for it. Each process measures one before and after freezing what its start-up made
    (logged); after, it must be far shorter."""
    found = {
        ("core" if "[core]" in line else "server"): re.search(
            r"(\d+) objects frozen; a full collection takes ([\d.]+) ms \(was ([\d.]+)", line
        )
        for line in server.log().splitlines()
        if "garbage collector:" in line
    }
    assert set(found) == {"core", "server"}, server.log()[-2000:]
    for process, match in found.items():
        assert match, process
        frozen, after_ms, before_ms = int(match[1]), float(match[2]), float(match[3])
        assert frozen > 10_000, (process, match[0])  # the models, mink, numpy, pydantic…
        assert after_ms < before_ms / 3, (process, match[0])


def _real_time_allowed_here() -> bool:
    """Whether this machine lets us take SCHED_FIFO 20 (root, CAP_SYS_NICE or an rtprio limit)."""
    allowed: list[bool] = []

    def probe() -> None:  # a throwaway thread: pytest's own threads stay as they are
        allowed.append(make_realtime(20).startswith("SCHED_FIFO"))

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    return allowed[0]


def test_the_control_and_estop_threads_run_real_time(server: RunningServer) -> None:
    pid = core_pid(server)
    scheduling = server.status()["control"]["core"]["scheduling"]
    fifo = {t: p for t, p in _policies(pid).items() if p[0] == os.SCHED_FIFO}
    if os.getpriority(os.PRIO_PROCESS, 0) > 0:  # `nice make test`: a background job stays one
        assert scheduling == "normal" and not fifo, (scheduling, fifo)
        assert server.status()["server"]["event_loop"] == "normal"
    elif _real_time_allowed_here():  # then the server must have taken it
        assert scheduling == "SCHED_FIFO 20"
        assert sorted(fifo.values()) == [(os.SCHED_FIFO, 20)] * 2, fifo
        names = _thread_names(pid)
        assert sorted(names[tid] for tid in fifo) == ["control-loop", "core-fast"], names
        # The server: its event loop (the main thread) at half that, every other thread normal
        # (RESET_ON_FORK: the threads the loop starts do not inherit it).
        server_threads = _policies(server.process.pid)
        assert server_threads.pop(server.process.pid) == (os.SCHED_FIFO, 10)
        assert all(p[0] == os.SCHED_OTHER for p in server_threads.values()), server_threads
        assert server.status()["server"]["event_loop"] == "SCHED_FIFO 10"
    else:
        assert scheduling.startswith("normal (real-time not allowed"), scheduling
        assert "--rt-priority 0" in scheduling  # the message says what to do
        assert not fifo


def test_a_background_server_stays_in_the_background() -> None:
    from server.worker import lower_priority, real_time_allowed

    assert real_time_allowed(20, inherited_nice=0) == 20
    assert real_time_allowed(20, inherited_nice=-5) == 20
    assert real_time_allowed(20, inherited_nice=19) == 0  # `nice -n 19 xrteach serve`: no RT
    seen: list[int] = []

    def observer() -> None:  # a thread already nicer than OBSERVER_NICE stays where it is
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, 15)
        lower_priority(5)
        seen.append(os.getpriority(os.PRIO_PROCESS, tid))
        lower_priority(18)
        seen.append(os.getpriority(os.PRIO_PROCESS, tid))

    thread = threading.Thread(target=observer)
    thread.start()
    thread.join()
    assert seen == [15, 18]


def test_the_core_ticks_and_its_watchdog_pauses_while_the_server_is_frozen(
    server: RunningServer,
) -> None:
    server.post("/api/estop/clear")
    operator = engaged_operator(server)
    try:
        time.sleep(0.3)
        t0, n0 = time.monotonic(), ticks(server)
        os.kill(server.process.pid, signal.SIGSTOP)  # every observer, the sockets, REST: frozen
        time.sleep(0.6)
        os.kill(server.process.pid, signal.SIGCONT)
        n1, t1 = ticks(server), time.monotonic()
        rate = server.status()["control"]["rate_hz"]
        # A thread core would have ticked for (t1 - t0 - 0.6) s only.
        assert n1 - n0 >= 0.8 * rate * (t1 - t0), (n1 - n0, t1 - t0)
        teleop = server.status()["teleop"]
        assert teleop["state"] == "paused" and "stale" in teleop["reason"]
    finally:
        operator.stop()


def _freeze(server: RunningServer, seconds: float) -> None:
    """The whole server process (its event loop, sockets, REST) stopped for `seconds`."""
    os.kill(server.process.pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(server.process.pid, signal.SIGCONT)


def _wait_paused(server: RunningServer, timeout_s: float = 2.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        teleop = server.status()["teleop"]
        if teleop["state"] == "paused":
            return str(teleop["reason"])
        time.sleep(0.01)
    raise AssertionError(f"not paused within {timeout_s} s: {server.status()['teleop']}")


class _TimedStreamer(HandStreamer):
    """The scripted operator, noting when it built each frame (it sends it at once)."""

    def __init__(self, url: str) -> None:
        super().__init__(url, rate_hz=90.0)
        self.sent_at: list[float] = []

    def frame(self) -> bytes:
        self.sent_at.append(time.monotonic())
        return super().frame()

    def start(self) -> _TimedStreamer:
        super().start()
        # It stands for a headset on another machine: real time where allowed (root), so this
        # machine's load does not starve it (a starved one is retried below, not counted).
        assert self._thread is not None and self._thread.native_id is not None
        make_realtime(30, self._thread.native_id)
        return self

    def longest_gap_since(self, t0: float) -> float:
        times = [t for t in list(self.sent_at) if t >= t0]
        return max(np.diff(times), default=float("inf"))


def test_a_stalled_server_does_not_pause_a_steady_operator_and_a_real_silence_does(
    server: RunningServer,
) -> None:
    """Staleness is judged on what the server could hear (server/hearing.py): frames that wait
    in the socket buffer while the event loop is stopped are not a silence, however long the
    stop (under the 500 ms deaf limit); a silence while it listens pauses within one tick."""
    from server.hearing import HEARTBEAT_S

    server.post("/api/estop/clear")
    operator = _TimedStreamer(server.ws_url).start()
    try:
        rate = float(server.status()["control"]["rate_hz"])
        for stop_s in (0.1, 0.1, 0.3):  # the last: twice the stale window
            for _attempt in range(5):  # this machine may starve the operator itself
                while server.post("/api/teleop/engage").status_code != 200:
                    time.sleep(0.02)
                t_engaged = time.monotonic()
                time.sleep(0.3)
                _freeze(server, stop_s)
                time.sleep(0.3)
                teleop = server.status()["teleop"]
                if operator.longest_gap_since(t_engaged) <= 0.06:
                    break  # a steady operator (send gaps ≤ 60 ms): this one counts
            else:
                raise AssertionError(
                    "the scripted operator never streamed steadily (a machine short of CPU): "
                    f"longest send gap {operator.longest_gap_since(t_engaged) * 1e3:.0f} ms"
                )
            assert teleop["state"] == "engaged", (stop_s, teleop["reason"])
            assert teleop["operator_connected"]  # nor did the lease expire

        operator.sending = False  # a real silence, the server listening
        reason = _wait_paused(server)
        found = re.search(r"no tracked hand or controller for (\d+) ms", reason)
        assert found, reason
        # Measured by the core at the tick that paused: within one tick of the window, plus how
        # far `heard` moves at a beat (one beat; two and 5 ms when the loop runs late, as at a
        # load average of 33 here, where one tick + one beat was exceeded by 3 ms).
        silence_ms = int(found.group(1))
        assert 150 < silence_ms <= 150 + 1000 / rate + 2000 * HEARTBEAT_S + 5, reason

        # Silent while the server is stopped, and sending again before it runs: the batch it
        # reads late shows the operator's own 250 ms gap, and that pauses.
        operator.sending = True
        while server.post("/api/teleop/engage").status_code != 200:
            time.sleep(0.02)
        time.sleep(0.2)
        os.kill(server.process.pid, signal.SIGSTOP)
        try:
            time.sleep(0.06)
            operator.sending = False
            time.sleep(0.25)
            operator.sending = True
            time.sleep(0.06)
        finally:
            os.kill(server.process.pid, signal.SIGCONT)
        reason = _wait_paused(server)
        assert "by their own timestamps" in reason, reason
    finally:
        operator.stop()


def test_a_stopped_core_misses_its_deadline_and_names_its_own_wake_up(
    server: RunningServer,
) -> None:
    """The core process stopped for 80 ms (as a host that takes the CPU away does): the late
    tick is a missed deadline put down to the part the stop fell in, with about the stop's
    length — `wake` when it caught the control thread asleep (most of its period), else the
    stage of the tick it caught."""
    server.post("/api/teleop/pause")
    pid = core_pid(server)
    time.sleep(0.2)
    t0 = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(0.08)
    finally:
        os.kill(pid, signal.SIGCONT)
    t1 = time.monotonic()
    time.sleep(0.2)
    misses = server.get("/api/telemetry").json()["control"]["recent_misses"]
    ours = [m for m in misses if t0 * 1e3 < m["t_ms"] < t1 * 1e3 + 50 and m["gap_ms"] >= 75]
    assert len(ours) == 1, misses
    assert ours[0]["stage"] in MISS_STAGES and 60 <= ours[0]["stage_ms"] <= ours[0]["gap_ms"], ours


def test_estop_latency_is_measured(server: RunningServer) -> None:
    operator = engaged_operator(server)
    try:
        for _ in range(5):
            assert server.post("/api/estop").status_code == 200
            assert server.status()["teleop"]["state"] == "estopped"  # at once, no tick awaited
            server.post("/api/estop/clear")
            while server.post("/api/teleop/engage").status_code != 200:
                time.sleep(0.02)
    finally:
        operator.stop()
    estop = server.get("/api/telemetry").json()["control"]["estop_ms"]
    assert estop["n"] >= 5 and 0 < estop["p50"] < 50, estop


def test_a_killed_core_is_a_fault_the_server_reports(tmp_path: Path) -> None:
    srv = start_server(tmp_path)
    try:
        pid = core_pid(srv)
        os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 5
        while srv.status()["control"]["core"]["alive"] and time.monotonic() < deadline:
            time.sleep(0.05)
        st = srv.status()
        assert not st["control"]["core"]["alive"]
        health = st["robot"]["health"]
        assert health["fault"] and health["fault_code"] == "core_exited"
        assert "restart" in health["fault_text"]
        assert st["teleop"]["state"] == "paused"
        r = srv.post("/api/teleop/engage")
        assert r.status_code in (409, 503) and "core" in r.text
        assert "control core process exited" in srv.log()
    finally:
        srv.stop()


def test_a_killed_server_takes_its_core_with_it(tmp_path: Path) -> None:
    srv = start_server(tmp_path)
    pid = core_pid(srv)
    srv.process.kill()
    srv.process.wait(5)
    deadline = time.monotonic() + 10
    while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
        status = Path(f"/proc/{pid}/status")
        if status.exists() and "zombie" in status.read_text(errors="replace"):
            break
        time.sleep(0.05)
    gone = not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
    assert gone, "the core process outlived its server"


def test_errors_keep_the_type_their_callers_catch_across_the_pipe() -> None:
    from robots.base import RecoverFailed, RobotUnavailable
    from robots.menagerie import ModelUnavailable
    from robots.registry import UnknownBackend
    from server.core.process import error_reply, raise_reply
    from server.session import SessionError

    # cli.py prints ModelUnavailable and RobotUnavailable as one line with the fix
    for exc, kind in (
        (ModelUnavailable("set MENAGERIE_ROOT"), ModelUnavailable),
        (RobotUnavailable("check the cable"), RobotUnavailable),
        (RecoverFailed("release the user stop"), RecoverFailed),
        (UnknownBackend("panda", "xarm", ("sim",)), ValueError),
        (OSError("disk"), RuntimeError),
    ):
        with pytest.raises(kind) as raised:
            raise_reply(json.loads(json.dumps(error_reply(exc))))
        assert type(raised.value) is kind and str(raised.value) == str(exc)
    with pytest.raises(SessionError) as err:
        raise_reply(error_reply(SessionError("estopped", "clear it first", 409)))
    assert (err.value.code, err.value.message, err.value.status) == (
        "estopped",
        "clear it first",
        409,
    )
