"""A headless Chromium tab on the dashboard (tests and benchmarks): a real viser client.

Uses Debian's /usr/bin/chromium (or $CHROMIUM_PATH) through the repository's playwright-core;
nothing is downloaded.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("headless_tab.mjs")


def missing() -> str | None:
    """Why a headless tab cannot start here, or None when it can."""
    why = []
    if not Path(chromium_path()).exists():
        why.append(f"Chromium at {chromium_path()}")
    if shutil.which("node") is None:
        why.append("node")
    if not (REPO / "node_modules" / "playwright-core").is_dir():
        why.append("node_modules/playwright-core (npm ci)")
    return ("needs " + " and ".join(why)) if why else None


def chromium_path() -> str:
    return os.environ.get("CHROMIUM_PATH", "/usr/bin/chromium")


class HeadlessTab:
    """`with HeadlessTab(url) as tab: tab.shot(path)`; the tab stays connected until exit."""

    def __init__(self, url: str, *, width: int = 1024, height: int = 700) -> None:
        self.url = url
        self.size = (width, height)
        self.proc: subprocess.Popen[str] | None = None

    def __enter__(self) -> HeadlessTab:
        self.proc = subprocess.Popen(
            ["node", str(SCRIPT), self.url, chromium_path(), *map(str, self.size)],
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self._expect("ready")
        return self

    def _expect(self, prefix: str) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith(prefix):
            self.proc.kill()
            raise RuntimeError(f"headless tab: expected {prefix!r}, got {line!r}")
        return line

    def _send(self, line: str) -> None:
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def shot(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._send(f"shot {path}")
        self._expect("shot")
        return path

    def console(self) -> list[str]:
        """Every console warning and error and uncaught page error so far ("error: …")."""
        self._send("console")
        logged: list[str] = json.loads(self._expect("console").split(" ", 1)[1])
        return logged

    def wait(self, ms: int) -> None:
        self._send(f"wait {ms}")
        self._expect("waited")

    def __exit__(self, *exc: object) -> None:
        if self.proc is None:
            return
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc = None
