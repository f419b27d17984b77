"""E-stop from the server's terminal: Enter stops the robot, `clear` + Enter clears the stop."""

from __future__ import annotations

import sys
import threading
from typing import TextIO

from server.session import SessionControls
from server.worker import Worker

HELP = "Terminal: press Enter for an E-STOP; type 'clear' and Enter to clear it."


def handle_line(line: str, session: SessionControls) -> str:
    """Act on one typed line; returns what to print."""
    word = line.strip().lower()
    if word in ("clear", "c"):
        state = session.clear_estop()
        return f"e-stop cleared: teleop {state.value} (engage again to move)"
    session.estop("e-stop from the server terminal")
    return "E-STOP: the robot holds. Type 'clear' and Enter to clear it."


def watch_terminal(session: SessionControls, stream: TextIO | None = None) -> Worker | None:
    """Start thread `terminal-estop` when the server runs in an interactive terminal.

    It blocks reading the terminal, so it ends with the process (a daemon), not on a stop.
    """
    source = stream or sys.stdin
    if not source.isatty():
        return None

    def run(_stop: threading.Event) -> None:
        for line in source:
            print(handle_line(line, session), flush=True)

    worker = Worker("terminal-estop", run)
    worker.start()
    return worker
