"""The docs are tests: every fenced command in README.md and docs/*.md that talks to a running
server runs here, as written, against a real one (the rule for doc authors: docs/client.md,
"Commands in the docs are tests").

- A shell block (fence ``` , ```sh, ```bash, ```shell, ```console) with a `curl`/`wget`/`http`
  command, an `xrteach` command other than `serve`, or the address `localhost:8443` runs as one
  `bash -euo pipefail` script; a ```python block that uses an HTTP or WebSocket client runs in
  this venv's Python. A failing command (curl included: it runs with `--fail-with-body`) fails.
- The block's `xrteach serve …` line is its server: started with those flags (https, as
  documented) by `start_server` in a fresh folder that the block also runs in, one server per
  distinct line (a block without one shares the first), so a module costs one or two starts.
- The placeholders are the docs' own: the server is `https://localhost:8443` (rewritten to the
  test server's port) and `$TOKEN` is its token.
- A block that cannot run here (a headset, a real robot, a dataset from elsewhere) says so where a
  reader sees it, as a comment line of its own: `# not run in tests (needs a real FR3)`.
- A block in any other language that talks to a server fails the check below unless marked.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from server.config import Settings
from tests.tools.launch import REPO, RunningServer, start_server

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
SHELL = frozenset({"", "sh", "bash", "shell", "console"})
PYTHON = frozenset({"python", "py"})
DOC_ADDRESS = "localhost:8443"
NOT_RUN = re.compile(r"^#\s*not run in tests \((?P<why>.+)\)\s*$")
CLIENTS = frozenset({"curl", "wget", "http", "https", "websocat"})
PYTHON_CLIENT = re.compile(r"\b(httpx|requests|urllib\.request|websockets?|aiohttp)\b")
# Anything in a block of another language that looks like it reaches a server.
TALKS = re.compile(rf"\bcurl\s|\bfetch\(|new WebSocket\(|{re.escape(DOC_ADDRESS)}")
FENCE = re.compile(r"^(?P<fence>```|~~~)\s*(?P<lang>[\w+-]*)[^\n]*$")
BLOCK_TIMEOUT_S = 240.0  # a loaded 2-core machine: each `xrteach` start took up to 30 s


@dataclass(frozen=True)
class Block:
    """One fenced block of a doc: where it starts (the fence's line) and what it holds."""

    path: Path
    line: int
    lang: str
    text: str

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(REPO)}:{self.line}"

    @property
    def not_run(self) -> str | None:
        """Why the block is not run, from its `# not run in tests (…)` line; None when it is."""
        for line in self.text.splitlines():
            m = NOT_RUN.match(line.strip())
            if m:
                return m["why"]
        return None

    def commands(self) -> list[str]:
        """The block's shell commands: continuation lines joined, comment-only lines dropped."""
        out: list[str] = []
        pending = ""
        for raw in self.text.splitlines():
            line = raw.rstrip()
            if line.endswith("\\"):
                pending += line[:-1] + " "
                continue
            command = (pending + line).strip()
            pending = ""
            if command and not command.startswith("#"):
                out.append(command)
        return out

    def argv(self, command: str) -> list[str]:
        try:
            return shlex.split(command, comments=True)
        except ValueError:  # not shell (a diagram, a file list): no command at all
            return []

    def serve_lines(self) -> list[list[str]]:
        """Each `xrteach serve …` command's flags."""
        return [
            argv[2:] for argv in map(self.argv, self.commands()) if argv[:2] == ["xrteach", "serve"]
        ]

    def talks_to_server(self) -> bool:
        if self.lang in SHELL:
            for command in self.commands():
                argv = self.argv(command)
                if not argv:
                    continue
                if argv[0] in CLIENTS or DOC_ADDRESS in command:
                    return True
                if argv[0] == "xrteach" and argv[1:2] != ["serve"]:
                    return True  # works on what a server wrote (datasets) or asks it
            return False
        if self.lang in PYTHON:
            return bool(PYTHON_CLIENT.search(self.text))
        return bool(TALKS.search(self.text))

    @property
    def runnable(self) -> bool:
        return self.lang in SHELL or self.lang in PYTHON


def blocks_of(path: Path) -> list[Block]:
    found: list[Block] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i].strip())
        if m is None:
            i += 1
            continue
        start, fence, lang = i + 1, m["fence"], m["lang"].lower()
        body: list[str] = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        found.append(Block(path, start, lang, "\n".join(body)))
        i += 1
    return found


def doc_blocks() -> list[Block]:
    return [b for path in DOCS for b in blocks_of(path)]


def to_run() -> list[Block]:
    return [b for b in doc_blocks() if b.talks_to_server() and b.not_run is None and b.runnable]


# -- the extractor itself -----------------------------------------------------------------------------
def test_the_extractor_finds_runs_and_skips_what_the_rule_says(tmp_path: Path) -> None:
    doc = tmp_path / "doc.md"
    doc.write_text(
        "text\n\n```\nxrteach serve --dataset data/x   # a comment\ncurl -k \\\n"
        "  https://localhost:8443/api/status\n```\n\n"
        "```bash\n# not run in tests (needs a real FR3)\ncurl -k https://10.0.0.2:8443/api/estop\n```\n"
        '```json\n{"url": "https://localhost:8443"}\n```\n'
        "```python\nimport httpx\nhttpx.get('https://localhost:8443/api/status', verify=False)\n```\n"
        "```js\nfetch('/api/estop', {method: 'POST'})\n```\n"
        "```\nmake run\nxrteach serve --robot fr3\n```\n"
    )
    run, marked, data, py, js, serve_only = blocks_of(doc)
    assert run.line == 3 and run.talks_to_server() and run.not_run is None and run.runnable
    assert run.commands()[1] == "curl -k    https://localhost:8443/api/status"
    assert run.serve_lines() == [["--dataset", "data/x"]]
    assert marked.talks_to_server() and marked.not_run == "needs a real FR3"
    assert data.lang == "json" and data.talks_to_server() and not data.runnable  # caught below
    assert py.talks_to_server() and py.runnable
    assert js.talks_to_server() and not js.runnable
    assert not serve_only.talks_to_server() and serve_only.serve_lines() == [["--robot", "fr3"]]


def test_the_docs_hold_commands_that_run() -> None:
    """Guards against a rule that silently finds nothing: REST and recording show commands."""
    where = {b.path.name for b in to_run()}
    assert {"rest.md", "recording.md"} <= where, where


def test_no_unmarked_block_talks_to_a_server_in_a_language_the_test_cannot_run() -> None:
    stray = [
        f"{b.where} ({b.lang})"
        for b in doc_blocks()
        if b.talks_to_server() and not b.runnable and b.not_run is None
    ]
    assert stray == [], (
        "these blocks talk to a server but are neither shell nor python: rewrite them as one, "
        "or mark them '# not run in tests (why)' (docs/client.md)"
    )


def test_every_serve_line_in_the_docs_uses_real_flags() -> None:
    """Every documented `xrteach serve` flag is a setting (server/config.py), run or not."""
    unknown = [
        f"{b.where}: {flag}"
        for b in doc_blocks()
        for args in b.serve_lines()
        for flag in args
        if flag.startswith("--")
        and flag.split("=", 1)[0][2:].replace("-", "_") not in Settings.model_fields
    ]
    assert unknown == []


# -- running them -----------------------------------------------------------------------------------
class DocServers:
    """The servers the blocks ask for, one per distinct `xrteach serve` line, in one folder."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.running: dict[tuple[str, ...], RunningServer] = {}

    def for_block(self, block: Block) -> RunningServer:
        lines = block.serve_lines()
        assert len(lines) <= 1, f"{block.where}: one `xrteach serve` line per block"
        if not lines and self.running:
            return next(iter(self.running.values()))
        key = tuple(lines[0]) if lines else ()
        if key not in self.running:
            self.running[key] = start_server(self.workdir, *key, https=True, cwd=self.workdir)
        return self.running[key]

    def stop(self) -> None:
        for server in self.running.values():
            server.stop()


@pytest.fixture(scope="module")
def doc_servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DocServers]:
    servers = DocServers(Path(tmp_path_factory.mktemp("docs")))
    yield servers
    servers.stop()


def _script(block: Block, port: int) -> list[str]:
    """The command to run for `block`, its placeholders pointing at the test server."""
    text = block.text.replace(DOC_ADDRESS, f"localhost:{port}")
    if block.lang in PYTHON:
        return [sys.executable, "-c", text]
    kept = [
        c.replace(DOC_ADDRESS, f"localhost:{port}")
        for c in block.commands()
        if block.argv(c)[:2] != ["xrteach", "serve"]  # the server: already started
    ]
    # curl exits 0 on an HTTP error unless told: a 401 or 422 must fail the block.
    prelude = 'curl() { command curl --fail-with-body --show-error "$@"; }'
    return ["bash", "-euo", "pipefail", "-c", "\n".join([prelude, *kept])]


@pytest.mark.parametrize("block", to_run(), ids=lambda b: b.where)
def test_the_docs_commands_run_as_written(block: Block, doc_servers: DocServers) -> None:
    server = doc_servers.for_block(block)
    port = int(server.base_url.rsplit(":", 1)[1])
    bin_dir = str(Path(sys.executable).parent)  # `xrteach` is this venv's
    env = dict(os.environ, TOKEN=server.token, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    env["XDG_CONFIG_HOME"] = str(doc_servers.workdir / "config")
    try:
        done = subprocess.run(
            _script(block, port),
            cwd=doc_servers.workdir,
            env=env,
            capture_output=True,
            text=True,
            timeout=BLOCK_TIMEOUT_S,
        )
    finally:
        server.post("/api/estop/clear")  # the next block starts from a session that can move
    assert done.returncode == 0, (
        f"{block.where} failed (exit {done.returncode}):\n{block.text}\n"
        f"-- stdout --\n{done.stdout[-3000:]}\n-- stderr --\n{done.stderr[-3000:]}\n"
        f"-- server log --\n{server.log()[-2000:]}"
    )
