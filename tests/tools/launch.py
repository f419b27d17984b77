"""Start `xrteach serve` as a child process on a free loopback port (tests, benchmarks, demos)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from server.auth import new_token
from tests.tools.client import HandStreamer

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def thread_names(pid: int) -> dict[int, str]:
    """Each thread of process `pid`: its name as the OS shows it (`ps -L`, `top -H`)."""
    names = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            names[int(task.name)] = (task / "comm").read_text().strip()
        except FileNotFoundError:  # the thread ended while we looked
            continue
    return names


def unnamed_native_pools() -> int:
    """How many threads a bare Python shows under its own name after importing numpy and scipy:
    their BLAS pools, started at import (before anything is named), the only ones xrteach's
    processes leave unnamed (docs/architecture.md "Threads")."""
    code = (
        "import os, numpy, scipy.linalg; me = open('/proc/self/comm').read(); "
        "print(sum(open(f'/proc/self/task/{t}/comm').read() == me "
        "for t in os.listdir('/proc/self/task')) - 1)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout)


@dataclass
class RunningServer:
    base_url: str
    ws_url: str
    process: subprocess.Popen[bytes]
    log_path: Path
    token: str = ""

    @property
    def auth(self) -> dict[str, str]:
        """The header every state-changing REST call needs."""
        return {"Authorization": f"Bearer {self.token}"}

    def get(self, path: str) -> httpx.Response:
        return httpx.get(self.base_url + path, timeout=5.0, verify=False)

    def post(self, path: str, json: object | None = None) -> httpx.Response:
        return httpx.post(
            self.base_url + path, json=json, headers=self.auth, timeout=5.0, verify=False
        )

    def status(self) -> dict[str, Any]:
        r = self.get("/api/status")
        r.raise_for_status()
        result: dict[str, Any] = r.json()
        return result

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def start_server(
    workdir: Path,
    *extra: str,
    https: bool = False,
    timeout_s: float = 60.0,
    dashboard: bool = False,
    cwd: Path = REPO,
    new_session: bool = False,
) -> RunningServer:
    """Launch on 127.0.0.1 with `--no-dashboard` (plus `extra`), wait until /api/status answers.

    `dashboard=True` starts the dashboard instead, on another free port (`status()["dashboard"]`).
    `new_session=True`: the server leads a process group of its own (`os.killpg` reaches it, its
    core and workers, as a terminal's Ctrl-C would).
    The certificate (for https) goes under `workdir/config`, so a user's own is never touched.
    `cwd`: where relative paths in `extra` (and the default `./data/<setup>`) are read.
    """
    port = free_port()
    token = new_token()
    log_path = workdir / f"server-{port}.log"
    args = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    args += ["--dashboard-port", str(free_port())] if dashboard else ["--no-dashboard"]
    args += list(extra)
    given = [a for a in extra if a.startswith("--token=")]
    if given:
        token = given[-1].split("=", 1)[1]
    else:
        args.append(f"--token={token}")  # `=`: a token is never mistaken for a flag
    if "--cameras" not in extra:  # rendering is the costliest thing here: only when asked for
        args += ["--cameras", "none"]
    if "--dataset" not in extra:  # recordings of a test or benchmark stay in its own folder
        args += ["--dataset", str(workdir / "dataset")]
    if not https:
        args.append("--http")
    env = dict(os.environ, XDG_CONFIG_HOME=str(workdir / "config"))
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            args,
            cwd=cwd,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=new_session,
        )
    scheme = "https" if https else "http"
    server = RunningServer(
        base_url=f"{scheme}://127.0.0.1:{port}",
        ws_url=f"{'wss' if https else 'ws'}://127.0.0.1:{port}/ws?token={token}",
        process=proc,
        log_path=log_path,
        token=token,
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}:\n{server.log()}")
        try:
            if server.get("/api/status").status_code == 200:
                return server
        except httpx.HTTPError:
            pass
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError(f"server did not answer within {timeout_s:.0f} s:\n{server.log()}")


def engaged_operator(server: RunningServer, rate_hz: float | None = 90.0) -> HandStreamer:
    """A scripted operator streaming to `server`, engaged (retries while the first frames land)."""
    streamer = HandStreamer(server.ws_url, rate_hz=rate_hz).start()
    deadline = time.monotonic() + 10
    while server.post("/api/teleop/engage").status_code != 200:
        if time.monotonic() > deadline:
            streamer.stop()
            raise RuntimeError("could not engage: " + server.log()[-2000:])
        time.sleep(0.05)
    return streamer
