"""Shared fixtures: Menagerie on offline machines, and a real server on a free loopback port."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.tools.launch import REPO, RunningServer, free_port, start_server

__all__ = ["REPO", "RunningServer", "free_port", "start_server", "stop_server"]

_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
os.environ.setdefault("MUJOCO_GL", "egl")


def stop_server(server: RunningServer) -> None:
    server.stop()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(Path(tmp_path_factory.mktemp("server")))
    yield srv
    srv.stop()
