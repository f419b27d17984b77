"""Controllers end to end: a real server on a free port, a scripted operator holding controllers.

One server (with a dataset folder) serves every test here: grip-held motion through the socket,
bad trigger values rejected and counted, the HUD's per-side input in the status, and the
controller stream in a recorded LeRobot episode.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from server.recording.check import check_dataset
from tests.conftest import RunningServer, start_server
from tests.setup_helpers import FORWARD, wait_for
from tests.tools.client import HandStreamer

GRIP = np.array([0.2, 1.1, -0.3])


@pytest.fixture(scope="module")
def ctl_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[RunningServer, Path]]:
    tmp = Path(tmp_path_factory.mktemp("ctl"))
    dataset = tmp / "ds"
    srv = start_server(tmp, "--dataset", str(dataset), "--stale-after-ms", "400")
    yield srv, dataset
    srv.stop()


@pytest.fixture
def operator(ctl_server: tuple[RunningServer, Path]) -> Iterator[HandStreamer]:
    srv, _ = ctl_server
    srv.post("/api/estop/clear")
    srv.post("/api/sim/reset")
    streamer = HandStreamer(srv.ws_url)
    streamer.set_right(tracked=False)  # the right hand holds a controller instead
    streamer.set_controller("right", GRIP)
    streamer.start()
    assert wait_for(lambda: srv.status()["teleop"]["operator_connected"])
    yield streamer
    streamer.stop()
    srv.post("/api/teleop/pause")


def ee(server: RunningServer) -> np.ndarray:
    return np.array(server.status()["robot"]["end_effectors"]["right"]["position"])


def settled_ee(server: RunningServer) -> np.ndarray:
    time.sleep(0.8)
    return ee(server)


def test_grip_held_controller_moves_the_robot_and_release_holds(
    ctl_server: tuple[RunningServer, Path], operator: HandStreamer
) -> None:
    srv, _ = ctl_server
    assert wait_for(lambda: srv.status()["teleop"]["inputs"]["right"]["source"] == "controller")
    r = srv.post("/api/teleop/engage")  # the session engage: nothing moves until the grip
    assert r.status_code == 200, r.text
    p0 = settled_ee(srv)
    operator.move_controller("right", 0.1 * FORWARD, 0.8)  # grip not held
    assert np.linalg.norm(settled_ee(srv) - p0) < 0.002
    operator.set_controller("right", squeeze=1.0)
    assert wait_for(lambda: srv.status()["teleop"]["inputs"]["right"]["clutch"] is True)
    operator.move_controller("right", 0.1 * FORWARD, 1.0)
    moved = settled_ee(srv) - p0
    assert np.allclose(moved, [0.10, 0.0, 0.0], atol=0.012), moved
    operator.set_controller("right", squeeze=0.0, trigger=0.6)
    held = settled_ee(srv)
    operator.move_controller("right", -0.1 * FORWARD, 0.6)
    assert np.linalg.norm(settled_ee(srv) - held) < 0.002
    status = srv.status()
    assert status["teleop"]["state"] == "engaged"
    assert status["robot"]["grippers"]["right"] == pytest.approx(0.6, abs=0.1)


def test_out_of_range_trigger_is_rejected_counted_and_moves_nothing(
    ctl_server: tuple[RunningServer, Path], operator: HandStreamer
) -> None:
    srv, _ = ctl_server
    srv.post("/api/teleop/engage")
    operator.set_controller("right", squeeze=1.0)
    time.sleep(0.3)
    before = srv.status()["input"]
    p0 = settled_ee(srv)
    operator.set_controller("right", trigger=1.5)
    operator.move_controller("right", 0.1 * FORWARD, 0.4)
    time.sleep(0.3)
    status = srv.status()
    codes = status["input"]["rejected_by_code"]
    assert codes.get("out_of_range", 0) - before["rejected_by_code"].get("out_of_range", 0) > 20
    assert np.linalg.norm(ee(srv) - p0) < 0.002
    assert status["teleop"]["state"] == "paused"  # only rejected frames: input went stale
    errors = [m for m in operator.errors() if m.get("code") == "out_of_range"]
    assert errors and "trigger" in errors[-1]["message"], errors
    operator.set_controller("right", trigger=0.0)


def test_controller_stream_is_recorded_next_to_the_hands(
    ctl_server: tuple[RunningServer, Path], operator: HandStreamer
) -> None:
    srv, dataset = ctl_server
    srv.post("/api/teleop/engage")
    r = srv.post("/api/recording/start", {"task": "controller demo"})
    assert r.status_code == 200, r.text
    operator.set_controller("right", squeeze=1.0, trigger=0.25)
    operator.move_controller("right", 0.05 * FORWARD, 0.6)
    operator.set_controller("right", squeeze=0.0)
    time.sleep(0.3)
    r = srv.post("/api/recording/stop", {"keep": True})
    assert r.status_code == 200, r.text
    episode = r.json()["episode"]
    problems = check_dataset(dataset)
    assert not problems, problems
    files = sorted((dataset / "data").rglob("*.parquet"))
    table = pq.read_table(files[-1])
    rows = table.num_rows
    assert rows == episode["length"] and rows >= 20
    right = np.array(table.column("observation.controller.right").to_pylist())
    assert right.shape == (rows, 14)
    source = np.array(table.column("observation.input_source").to_pylist())
    clutch = np.array(table.column("observation.input_clutch").to_pylist())
    valid = np.array(table.column("observation.controller_valid").to_pylist())
    assert (source[:, 1] == 2).mean() > 0.9  # the right side was driven by the controller
    assert (source[:, 0] == 0).all()  # nothing on the left
    assert valid[:, 1].mean() > 0.9 and (valid[:, 0] == 0).all()
    gripping = clutch[:, 1] == 1.0
    assert 0.3 < gripping.mean() < 0.95, gripping.mean()  # held, then released
    np.testing.assert_allclose(right[gripping, 7], 0.25, atol=1e-6)  # trigger
    np.testing.assert_allclose(right[gripping, 8], 1.0, atol=1e-6)  # squeeze
    z = right[:, 2]
    assert z.max() - z.min() == pytest.approx(0.05, abs=0.01)  # the grip pose moved 5 cm
    hand = np.array(table.column("observation.hand.right").to_pylist())
    assert np.abs(hand).max() == 0.0  # the hand was not tracked
