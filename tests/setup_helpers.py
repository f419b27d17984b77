"""Shared helpers for the per-setup end-to-end tests (one server per setup module)."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from server.demos.moves import (
    FORWARD,
    LEFT,
    UP,
    control_state,
    ee,
    engage,
    mover,
    ramp,
    start_operator,
    tips,
    wait_for,
    wait_still,
    xr,
)
from server.recording.check import check_dataset, list_episodes
from server.recording.layout import EPISODES_PATH
from tests.conftest import RunningServer
from tests.tools.video_probe import in_loopback_netns

IN_CI = os.environ.get("CI") == "true"

# These servers run three to five physics/IK threads on a shared 2-core box next to other test
# suites; a 150 ms stale-input pause there measures the machine, not the setup.
LOADED_MACHINE = ("--stale-after-ms", "600")
# The scripted operators test tasks, not the stale-input pause: at load 14–16 on the 2 cores
# their hand stream had 600 ms gaps (LOADED_MACHINE) and the session paused mid-task
# (5 times in ~28 runs; the statuses printed said "input stale: no tracked hand or controller
# for 600 ms").
SCRIPTED = ("--stale-after-ms", "3000")

# The scripted operator's moves live in the package (`xrteach demos` uses them too).
__all__ = [
    "FORWARD",
    "LEFT",
    "UP",
    "control_state",
    "ee",
    "engage",
    "mover",
    "ramp",
    "start_operator",
    "tips",
    "wait_for",
    "wait_still",
    "xr",
]


def q(server: RunningServer) -> dict[str, float]:
    robot = server.status()["robot"]
    return dict(zip(robot["joint_names"], robot["q"], strict=True))


def loopback_netns_or_skip() -> list[str]:
    """The command prefix that runs a WebRTC test in a loopback-only network namespace; outside
    CI a machine that cannot make one skips the test, in CI it fails."""
    prefix = in_loopback_netns()
    if prefix is None:
        why = "needs a loopback-only network namespace (unshare -n as root, and `ip`)"
        if IN_CI:
            pytest.fail(f"{why}; CI=true, so this is a failure")
        pytest.skip(why)
    return prefix


def start_recording(server: RunningServer, task: str) -> None:
    r = server.post("/api/recording/start", {"task": task})
    assert r.status_code == 200, r.text


def wait_success_and_commit(server: RunningServer) -> None:
    """The server reports success; the recording ends itself and its episode is kept."""
    assert wait_for(lambda: server.status()["robot"]["task"]["success"], timeout=5), (
        server.status()["robot"]["task"],
        server.status()["robot"]["grippers"],
    )
    assert wait_for(lambda: not server.status()["recording"]["active"], timeout=5)
    # (the commit runs after the recording stopped)
    assert wait_for(lambda: server.get("/api/episodes").json()["episodes"], timeout=5)
    episodes = server.get("/api/episodes").json()["episodes"]
    assert [e["success"] for e in episodes] == [True], episodes


def check_success_episode(dataset: Path) -> None:
    """One valid episode, `next.success` false at its start and true at its end; its success
    is stored with it in meta/episodes (and listed)."""
    assert wait_for(lambda: check_dataset(dataset) == [], timeout=5), check_dataset(dataset)
    success = pq.read_table(next((dataset / "data").rglob("*.parquet")))["next.success"].to_pylist()
    assert success[0] is False and success[-1] is True
    assert pq.read_table(dataset / EPISODES_PATH)["success"].to_pylist() == [True]
    assert [e["success"] for e in list_episodes(dataset)] == [True]
