"""Stopping `xrteach serve`: SIGINT and SIGTERM, to the server alone or to its whole process group
(a terminal's Ctrl-C, `timeout`, systemd), stop it in order within what a user waits for; a
second one stops it at once. Start-up errors are one line with the fix.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, RunningServer, start_server
from tests.tools.launch import engaged_operator, free_port

STOP_WITHIN_S = 3.0  # longer, and a user at the terminal wonders whether it heard them
# The operator stays engaged on a loaded machine (its frames late, not stopped: at load 32 on
# two cores they came over 1 s apart).
SERVER_ARGS = ("--stale-after-ms", "3000")


def _gone(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status")
    try:
        return "zombie" in status.read_text()  # exited; its parent has not reaped it yet
    except FileNotFoundError:
        return True


def _wait_gone(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return _gone(pid)


@contextlib.contextmanager
def _recording(srv: RunningServer) -> Iterator[None]:
    """An operator engaged and streaming, an episode being recorded with frames in it."""
    operator = engaged_operator(srv)
    try:
        r = srv.post("/api/recording/start", json={"task": "stop test"})
        assert r.status_code == 200, r.text
        deadline = time.monotonic() + 10
        while srv.status()["recording"]["frames"] < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert srv.status()["teleop"]["state"] == "engaged"
        yield
    finally:
        operator.stop()
        if srv.process.poll() is None:
            srv.process.kill()


@pytest.mark.parametrize("to", ["process", "group"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_server_in_order(tmp_path: Path, sig: signal.Signals, to: str) -> None:
    srv = start_server(tmp_path, *SERVER_ARGS, new_session=True)
    core = srv.status()["control"]["core"]
    assert core["mode"] == "process" and core["alive"]
    with _recording(srv):
        t0 = time.monotonic()
        if to == "group":  # what a terminal's Ctrl-C, `timeout` and systemd do
            os.killpg(srv.process.pid, sig)
        else:
            os.kill(srv.process.pid, sig)
        code = srv.process.wait(timeout=30)
        took = time.monotonic() - t0
    log = srv.log()
    assert code == 0, log[-3000:]
    assert took <= STOP_WITHIN_S, f"stopped in {took:.2f} s\n{log[-3000:]}"
    assert "Traceback" not in log and " ERROR " not in log, log[-3000:]
    assert _wait_gone(core["pid"], 2.0), "the control core outlived its server"
    # In order: teleop paused (the robot held), then the episode kept, then the core told to stop.
    stopping = log.index("stopping: teleop paused, the robot held")
    saved = log.index("episode 0 saved")
    assert stopping < saved < log.index("control core stopping: stopped")
    info = json.loads((tmp_path / "dataset" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and info["total_frames"] >= 10, info


def test_a_second_ctrl_c_stops_at_once_and_the_core_halts_itself(tmp_path: Path) -> None:
    srv = start_server(tmp_path, *SERVER_ARGS, new_session=True)
    core_pid = srv.status()["control"]["core"]["pid"]
    with _recording(srv):
        os.killpg(srv.process.pid, signal.SIGINT)
        deadline = time.monotonic() + 5
        while "SIGINT: stopping" not in srv.log() and time.monotonic() < deadline:
            time.sleep(0.01)  # the first one seen: two pending signals would merge into one
        t0 = time.monotonic()
        os.killpg(srv.process.pid, signal.SIGINT)
        code = srv.process.wait(timeout=30)
        took = time.monotonic() - t0
    log = srv.log()
    assert "SIGINT again: exiting at once" in log, log[-3000:]
    # At once: no commit, no core stop waited for (the handler runs when the main thread is
    # between two Python instructions: at load 32, 2 s into a commit's C code).
    assert code == 128 + signal.SIGINT and took < STOP_WITHIN_S, (code, took, log[-3000:])
    assert "Traceback" not in log, log[-3000:]
    # Its pipes closed: the core halts the robot and exits by itself.
    assert _wait_gone(core_pid, 10.0), "the control core outlived its server"


def _core_child(pid: int) -> int | None:
    """The control core among `pid`'s children (multiprocessing's spawn, not its tracker)."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"spawn_main" in cmdline:
                return int(child)
    return None


def test_ctrl_c_while_the_core_boots_stops_both_without_a_traceback(tmp_path: Path) -> None:
    """The core ignores SIGINT from its first instruction on, and is started with it blocked
    until then: a Ctrl-C while it imports and builds the robot reaches only the server."""
    log_path = tmp_path / "server.log"
    args = [sys.executable, "-m", "server.cli", "serve", "--http", "--no-dashboard"]
    args += ["--port", str(free_port()), "--cameras", "none", "--dataset", str(tmp_path / "ds")]
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            args, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, "XDG_CONFIG_HOME": str(tmp_path)},
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        core = None
        while core is None and time.monotonic() < deadline and proc.poll() is None:
            core = _core_child(proc.pid)
            time.sleep(0.02)
        assert core is not None, log_path.read_text()
        time.sleep(0.3)  # inside its imports
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    out = log_path.read_text()
    assert code == 128 + signal.SIGINT and "xrteach: interrupted while starting" in out, out
    assert "Traceback" not in out, out
    assert took <= STOP_WITHIN_S, f"stopped in {took:.2f} s\n{out}"
    assert _wait_gone(core, 2.0), "the control core outlived its server"


# -- start-up errors ---------------------------------------------------------------------------
def _serve(
    tmp: Path, *args: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--http", "--no-dashboard", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "XDG_CONFIG_HOME": str(tmp), **(env or {})},
    )


def _free_port() -> str:
    return str(free_port())


# A closed port on loopback (nothing of the tests' listens on 127.0.0.66): the drivers' connect
# is refused at once.
CLOSED_HOST = "127.0.0.66"


@pytest.mark.parametrize(
    ("args", "env", "named"),
    [
        (("--cameras", "bogus"), {}, "--cameras"),
        (("--camera-devices", "front"), {}, "--camera-devices"),
        (("--robot", "r2d2"), {}, "--robot"),
        (("--robot", "panda", "--backend", "xarm"), {}, "--backend"),
        (("--robot", "allegro", "--task", "juggle"), {}, "--task"),
        (("--robot", "fr3", "--backend", "franka", "--robot-host", CLOSED_HOST), {}, "--robot-host"),
        (("--robot", "xarm7", "--backend", "xarm", "--robot-host", CLOSED_HOST), {}, "--robot-host"),
        ((), {"MENAGERIE_ROOT": "/nonexistent/menagerie"}, "MENAGERIE_ROOT"),
    ],
    ids=["cameras", "camera-devices", "robot", "backend", "task", "franka-host", "xarm-host", "menagerie"],
)  # fmt: skip
def test_a_start_up_error_is_one_line_with_the_fix(
    tmp_path: Path, args: tuple[str, ...], env: dict[str, str], named: str
) -> None:
    if named == "--robot-host":
        pytest.importorskip("franky" if "franka" in args else "xarm")
    r = _serve(tmp_path, "--port", _free_port(), *args, env=env)
    out = r.stdout + r.stderr
    assert r.returncode == 2, out
    assert "Traceback" not in out, out
    ours = [line for line in out.splitlines() if line.startswith("xrteach:")]
    assert len(ours) == 1 and named in ours[0], out
    # Nothing after it claims a server that stays up or a core that died on its own.
    assert "stays up" not in out and "exited (code" not in out and " ERROR " not in out, out


def test_a_start_up_error_shows_its_traceback_at_debug_level(tmp_path: Path) -> None:
    pytest.importorskip("xarm")
    r = _serve(
        tmp_path, "--port", _free_port(), "--robot", "xarm7", "--backend", "xarm",
        "--robot-host", CLOSED_HOST, "--log-level", "debug",
    )  # fmt: skip
    out = r.stdout + r.stderr
    assert r.returncode == 2 and "Traceback" in out and "RobotUnavailable" in out, out
