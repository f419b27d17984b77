"""Shared fixtures: Menagerie on offline machines, and a real server on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parent.parent
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
os.environ.setdefault("MUJOCO_GL", "egl")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class RunningServer:
    base_url: str
    ws_url: str
    process: subprocess.Popen[bytes]
    log_path: Path

    def get(self, path: str, **kw: object) -> httpx.Response:
        return httpx.get(self.base_url + path, timeout=5.0, **kw)  # type: ignore[arg-type]

    def post(self, path: str, json: object | None = None) -> httpx.Response:
        return httpx.post(self.base_url + path, json=json, timeout=5.0)

    def status(self) -> dict:
        r = self.get("/api/status")
        r.raise_for_status()
        return r.json()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


def start_server(tmp: Path, *extra: str, https: bool = False) -> RunningServer:
    port = free_port()
    log_path = tmp / f"server-{port}.log"
    args = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    args += ["--no-dashboard", *extra]
    if not https:
        args.append("--http")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "config"))
    with log_path.open("wb") as log:
        proc = subprocess.Popen(args, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env)
    scheme = "https" if https else "http"
    server = RunningServer(
        base_url=f"{scheme}://127.0.0.1:{port}",
        ws_url=f"{'wss' if https else 'ws'}://127.0.0.1:{port}/ws",
        process=proc,
        log_path=log_path,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}:\n{server.log()}")
        try:
            if (
                httpx.get(server.base_url + "/api/status", timeout=1.0, verify=False).status_code
                == 200
            ):
                return server
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError(f"server did not answer within 60 s:\n{server.log()}")


def stop_server(server: RunningServer) -> None:
    server.process.terminate()
    try:
        server.process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        server.process.kill()
        server.process.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(tmp_path_factory.mktemp("server"))
    yield srv
    stop_server(srv)
