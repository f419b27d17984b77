"""A real `xrteach serve` child process on a free loopback port, and its REST door.

`xrteach demos` records through one of these: the scripted operator's frames cross the same
socket, token check and control core as a headset's. Plain HTTP on 127.0.0.1 only (the child
binds loopback), a fresh token per server.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.auth import new_token

# A REST answer waits at most this long: on a loaded 2-core machine (load 25) a 10 s wait
# timed out once in 5 episodes.
REQUEST_TIMEOUT_S = 30.0


class ServerFailed(RuntimeError):
    """The server did not come up (it exited, or did not answer in time): the log's tail."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class Answer:
    """One REST answer: its status code and body text (`json()` parses it)."""

    status_code: int
    text: str

    def json(self) -> Any:
        return json.loads(self.text)


@dataclass
class LiveServer:
    base_url: str
    ws_url: str
    process: subprocess.Popen[bytes]
    log_path: Path
    token: str

    def _request(self, method: str, path: str, body: object | None) -> Answer:
        data = None if body is None else json.dumps(body).encode()
        headers = {"Authorization": f"Bearer {self.token}"}
        if data is not None:
            headers["Content-Type"] = "application/json"
        request = urllib.request.Request(
            self.base_url + path, data=data, headers=headers, method=method
        )
        try:
            with urllib.request.urlopen(request, timeout=REQUEST_TIMEOUT_S) as r:
                return Answer(r.status, r.read().decode())
        except urllib.error.HTTPError as exc:
            return Answer(exc.code, exc.read().decode(errors="replace"))

    def get(self, path: str) -> Answer:
        return self._request("GET", path, None)

    def post(self, path: str, json: object | None = None) -> Answer:
        return self._request("POST", path, json)

    def status(self) -> dict[str, Any]:
        answer = self.get("/api/status")
        if answer.status_code != 200:
            raise RuntimeError(f"GET /api/status answered {answer.status_code}: {answer.text}")
        out: dict[str, Any] = answer.json()
        return out

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def launch(args: list[str], *, log_path: Path, timeout_s: float = 300.0) -> LiveServer:
    """`xrteach serve ARGS` on 127.0.0.1 over HTTP with its own token, the dashboard off;
    returns once /api/status answers (raises RuntimeError with the log's tail if it exits)."""
    port = free_port()
    token = new_token()
    command = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1"]
    command += ["--port", str(port), "--http", "--no-dashboard", f"--token={token}", *args]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("wb") as log:
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
    server = LiveServer(
        base_url=f"http://127.0.0.1:{port}",
        ws_url=f"ws://127.0.0.1:{port}/ws?token={token}",
        process=proc,
        log_path=log_path,
        token=token,
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ServerFailed(f"the server exited with {proc.returncode}:\n{server.log()[-3000:]}")
        try:
            if server.get("/api/status").status_code == 200:
                return server
        except OSError:
            pass
        time.sleep(0.2)
    server.stop()
    raise ServerFailed(
        f"the server did not answer within {timeout_s:.0f} s:\n{server.log()[-3000:]}"
    )
