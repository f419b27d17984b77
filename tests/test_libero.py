"""LIBERO: the worker protocol, the OSC mapping, a scripted operator solving a task over /ws,
and a killed worker being a fault (docs/libero.md). Needs `.venv-libero` (`make install`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import av
import httpx
import numpy as np
import pyarrow.parquet as pq
import pytest

from robots import libero
from robots.libero import dataset, osc, wire
from robots.libero.driver import LiberoRobot, default_python
from robots.libero.tasks import PAPER_TASKS, UnknownTask, catalog, resolve_task
from robots.spec import EndEffectorPose, RobotCommand
from server.config import Settings
from server.recording.check import check_dataset
from server.recording.layout import EPISODES_PATH
from server.recording.replay import libero_step_actions
from tests.conftest import REPO, RunningServer, start_server
from tests.setup_helpers import (
    FORWARD,
    LEFT,
    LOADED_MACHINE,
    UP,
    loopback_netns_or_skip,
    start_operator,
    wait_for,
)

if not default_python().exists():  # pragma: no cover - `make install` creates it
    pytest.fail(f"{default_python()} is missing: run `make install` (it creates .venv-libero)")

DRAWER_TASK = "libero_90/0"  # "close the top drawer of the cabinet" (one of the paper's)
DRAWER = "wooden_cabinet_1_cabinet_top"


# -- no worker needed -------------------------------------------------------------------------
def test_wire_round_trip_and_rejections() -> None:
    q = np.arange(7, dtype=np.float64)
    msg = wire.encode({"type": "state", "step": 3}, {"q": q, "img": np.zeros((2, 3, 3), np.uint8)})
    header, arrays = wire.decode(msg[4:])
    assert header == {"v": 1, "type": "state", "step": 3}
    np.testing.assert_array_equal(arrays["q"], q)
    assert arrays["img"].shape == (2, 3, 3) and arrays["img"].dtype == np.uint8
    with pytest.raises(wire.WireError, match="version"):
        wire.decode(wire.encode({"v": 2})[4:])
    with pytest.raises(wire.WireError, match="trailing"):
        wire.decode(msg[4:] + b"x")
    with pytest.raises(wire.WireError, match="runs past"):
        wire.decode(msg[4:-8])


def test_osc_delta_points_at_the_target_and_stays_in_limits() -> None:
    R = np.eye(3)
    a = osc.delta_action(np.zeros(3), R, np.array([0.01, 0.0, -0.02]), R, 1.0)
    np.testing.assert_allclose(a[:3], [0.2, 0.0, -0.4], atol=1e-12)  # error / 0.05 m
    assert a[6] == 1.0  # closed
    far = osc.delta_action(np.zeros(3), R, np.array([1.0, 0.5, 0.0]), R, 0.0)
    np.testing.assert_allclose(far[:3], [1.0, 0.5, 0.0], atol=1e-12)  # shortened, same direction
    assert far[6] == -1.0  # open
    R_z = osc.quat_wxyz_to_mat(np.array([np.cos(0.1), 0.0, 0.0, np.sin(0.1)]))  # 0.2 rad about z
    rot = osc.delta_action(np.zeros(3), R, np.zeros(3), R_z, 0.0)
    np.testing.assert_allclose(rot[3:6], [0.0, 0.0, 0.4], atol=1e-9)  # 0.2 rad / 0.5 rad


def test_lerobot_libero_state_matches_robosuites_axis_angle() -> None:
    # robosuite's eef quaternion with the gripper pointing down: w ≈ 0, x ≈ 1 (angle just over π).
    wxyz = np.array([-0.0044, 0.99996, 0.0049, -0.006])
    state = dataset.libero_state([0.1, 0.2, 1.1], wxyz, [0.02, -0.02])
    assert state.shape == (8,)
    angle = 2 * np.arccos(-0.0044)
    np.testing.assert_allclose(
        state[3:6], np.array([0.99996, 0.0049, -0.006]) * angle / np.sqrt(1 - 0.0044**2), rtol=1e-9
    )
    assert state[3] > 3.1  # no flip to −π near π, as robosuite's quat2axisangle
    np.testing.assert_allclose(dataset.libero_state([0, 0, 0], [1, 0, 0, 0], [0, 0])[3:6], 0.0)
    f = dataset.features()
    assert f["observation.state"]["shape"] == [8] and f["action"]["shape"] == [7]
    assert "observation.images.image" in f and "observation.images.image2" in f


def test_recorded_frames_become_one_action_per_worker_step() -> None:
    """Frame k saw step steps[k]: steps after it, up to the next frame's, get its action; a
    repeated step (two samples of one state) keeps the newest; steps before the first are holds."""
    steps = np.array([3, 4, 4, 6])
    actions = np.zeros((4, 7))
    actions[:, 0] = [0.1, 0.2, 0.3, 0.4]
    actions[:, 6] = [1.0, 1.0, -1.0, -1.0]
    out, held = libero_step_actions(steps, actions)
    assert held == 3 and out.shape == (6, 7)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.0, 0.0, 0.1, 0.3, 0.3])
    np.testing.assert_allclose(out[:, 6], [1.0, 1.0, 1.0, 1.0, -1.0, -1.0])


def test_task_flag_and_its_older_spelling_pick_the_task() -> None:
    """`--task` (shared with our scenes' tasks) and `--libero-task` (older) both pick it; `--task`
    wins; neither: the default; an unknown one names `--task`."""
    chosen = lambda **o: libero.chosen_task(Settings(robot="libero", **o).model_dump()).key  # noqa: E731
    assert chosen(task="libero_90/0") == "libero_90/0"
    assert chosen(libero_task="libero_90/46") == "libero_90/46"
    assert chosen(task="libero_90/0", libero_task="libero_90/46") == "libero_90/0"
    assert chosen() == "libero_90/20"
    assert chosen(task="turn on the stove") == "libero_90/20"
    with pytest.raises(UnknownTask, match="--task: libero_90 has tasks 0…89"):
        chosen(task="libero_90/90")


def test_catalog_has_the_suites_and_the_papers_tasks() -> None:
    tasks = catalog()
    assert {k: len(v) for k, v in tasks.items()} == {
        "libero_spatial": 10, "libero_object": 10, "libero_goal": 10, "libero_90": 90,
        "libero_10": 10,
    }  # fmt: skip
    languages = [resolve_task(k).language for k in PAPER_TASKS]
    assert languages == [
        "close the top drawer of the cabinet",
        "turn on the stove",
        "pick up the alphabet soup and put it in the basket",
    ]
    assert resolve_task("Turn on the  stove").key == "libero_90/20"  # the paper's, of three
    with pytest.raises(UnknownTask, match="tasks 0…9"):
        resolve_task("libero_goal/10")
    with pytest.raises(UnknownTask, match="SUITE/INDEX"):
        resolve_task("make coffee")


# -- the worker ---------------------------------------------------------------------------------
def _drive(robot: LiberoRobot, goal: np.ndarray, wxyz: np.ndarray, speed: float = 0.12) -> None:
    """A driver-level scripted controller: 20 Hz pose targets along a straight line."""
    start = robot.state().end_effectors["right"].position.copy()
    n = max(1, int(np.linalg.norm(goal - start) / speed * 20))
    for k in range(1, n + 1):
        target = EndEffectorPose(start + (goal - start) * k / n, wxyz)
        robot.command(RobotCommand({}, {"right": 1.0}, ee_targets={"right": target}))
        time.sleep(0.05)
    time.sleep(0.4)


def test_worker_servos_and_a_killed_worker_is_a_fault() -> None:
    """The driver on its own: it starts, servos to a target, a killed worker is a fault that
    recover() mends, and stop() leaves nothing running. (Solving the task and replaying it are
    the server's tests below: the scripted operator over /ws and `xrteach replay`.)"""
    robot = LiberoRobot(libero.SPEC, resolve_task(DRAWER_TASK))
    try:
        robot.start()
        assert wait_for(lambda: robot.state().task is not None, timeout=5)
        state = robot.state()
        assert (
            state.task is not None and state.task.language == "close the top drawer of the cabinet"
        )
        assert robot.health().ok and len(state.q) == 7 and not state.task.success
        p0, wxyz = state.end_effectors["right"].position.copy(), state.end_effectors["right"].wxyz
        drawer = state.task.objects[DRAWER].position
        goal = np.array([drawer[0], drawer[1] + 0.19, p0[2]])
        _drive(robot, goal, wxyz)
        # The worker keeps servoing to the newest target: it gets within 1 cm (time: machine load).
        assert wait_for(
            lambda: np.linalg.norm(robot.state().end_effectors["right"].position - goal) < 0.01,
            timeout=5,
        ), robot.state().end_effectors["right"].position
        init_index, actions = robot.episode_actions()  # what it applied, in [-1, 1]
        assert init_index >= 0 and actions.shape[1] == 7 and np.abs(actions).max() <= 1.0
        # A killed worker is a fault (commands ignored), and recover() starts a new one.
        pid = int(robot.ready["pid"])
        os.kill(pid, signal.SIGKILL)
        assert wait_for(lambda: robot.health().fault, timeout=5)
        health = robot.health()
        assert health.fault_code == "worker_exited" and "recover" in (health.fault_text or "")
        robot.command(
            RobotCommand({}, {"right": 1.0}, ee_targets={"right": EndEffectorPose(p0, wxyz)})
        )
        robot.recover()
        assert robot.health().ok and int(robot.ready["pid"]) != pid
        assert wait_for(lambda: robot.state().task is not None and robot.health().ok, timeout=5)
    finally:
        robot.stop()
    assert robot._proc is None  # joined, nothing left running


# -- end to end over /ws --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(tmp_path_factory.mktemp("libero"))


@pytest.fixture(scope="module")
def server(workdir: Path) -> Iterator[RunningServer]:
    srv = start_server(
        workdir,
        "--robot", "libero", "--libero-task", DRAWER_TASK, *LOADED_MACHINE,
        "--cameras", "all",  # both recorded, at libero's default size
        timeout_s=180,
        new_session=True,  # its own process group: the last test stops it as Ctrl-C would
    )  # fmt: skip
    yield srv
    srv.stop()


def _xr(delta_base: np.ndarray) -> np.ndarray:
    """A robot-base displacement as the operator's wrist motion (scale 1, head yaw 0)."""
    return delta_base[0] * FORWARD + delta_base[1] * LEFT + delta_base[2] * UP


def _ee(server: RunningServer) -> np.ndarray:
    return np.array(server.status()["robot"]["end_effectors"]["right"]["position"])


def _block_mean(rgb: np.ndarray, size: int = 32) -> np.ndarray:
    h, w, _ = rgb.shape
    return rgb.reshape(size, h // size, size, w // size, 3).mean(axis=(1, 3))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


@pytest.fixture(scope="module")
def drawer_episode(server: RunningServer, workdir: Path) -> dict[str, Any]:
    """The scripted operator closes the top drawer over /ws while recording (one episode that
    the tests below check, and replay through the CLI)."""
    status = server.status()
    robot = status["robot"]
    drawer = np.array(robot["task"]["objects"][DRAWER])
    streamer = start_operator(server)
    r = server.post("/api/recording/start", {"task": robot["task"]["language"]})
    assert r.status_code == 200, r.text
    try:
        streamer.set_right(pinch=1.0)  # a closed gripper pushes
        r = server.post("/api/teleop/engage")
        assert r.status_code == 200, r.text
        time.sleep(0.4)
        ee = np.array(server.status()["robot"]["end_effectors"]["right"]["position"])
        waypoints = [  # in front of the open drawer, down to its face height, push it home
            np.array([drawer[0], drawer[1] + 0.19, ee[2]]),
            np.array([drawer[0], drawer[1] + 0.19, drawer[2] + 0.18]),
            np.array([drawer[0], drawer[1] - 0.06, drawer[2] + 0.18]),
        ]
        at = ee
        for i, goal in enumerate(waypoints):
            streamer.move_right(_xr(goal - at), duration_s=float(np.linalg.norm(goal - at)) / 0.12)
            at = goal
            if i < len(waypoints) - 1:  # (the last one pushes the drawer until it stops)
                assert wait_for(
                    lambda g=goal: np.linalg.norm(_ee(server) - g) < 0.015, timeout=5
                ), f"waypoint {i}: at {_ee(server)}, wanted {goal}; {server.status()['teleop']}"
        assert wait_for(lambda: server.status()["robot"]["task"]["success"], timeout=5), (
            server.status()["robot"]
        )
        task = server.status()["robot"]["task"]
        # Success ends the episode (kept, after a 0.5 s tail), with `next.success` per frame.
        assert wait_for(lambda: not server.status()["recording"]["active"], timeout=5)
    finally:
        streamer.stop()
    dataset = workdir / "dataset"
    assert wait_for(lambda: check_dataset(dataset) == [], timeout=5), check_dataset(dataset)
    return {"dataset": dataset, "start": robot, "task": task}


def test_scripted_operator_closes_the_drawer(drawer_episode: dict[str, Any]) -> None:
    robot, task = drawer_episode["start"], drawer_episode["task"]
    assert robot["backend"] == "libero" and robot["task"]["name"] == DRAWER_TASK
    assert robot["task"]["success"] is False
    assert task["success"] is True and task["success_step"] > 0
    dataset = drawer_episode["dataset"]
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1
    assert info["features"]["next.success"]["dtype"] == "bool"
    # LeRobot's LIBERO layout: 8-D end-effector state, 7-D OSC delta action in [-1, 1].
    assert info["features"]["observation.state"]["shape"] == [8]
    assert info["features"]["action"]["shape"] == [7]
    # --robot libero's defaults: the control rate, both cameras under LeRobot's LIBERO keys, 256².
    assert info["fps"] == 20
    for key in ("observation.images.image", "observation.images.image2"):
        assert info["features"][key]["shape"] == [256, 256, 3], info["features"][key]
    assert not any(k.startswith("observation.images.scene") for k in info["features"])
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    for key in ("observation.images.image", "observation.images.image2"):
        assert np.max(stats[key]["std"]) > 0.02, stats[key]  # rendered scenes, not blank frames
    table = pq.read_table(next((dataset / "data").rglob("*.parquet")))
    state = np.array(table["observation.state"].to_pylist())
    action = np.array(table["action"].to_pylist())
    ee_path = np.array(table["observation.ee_pose"].to_pylist())[:, :3]
    np.testing.assert_allclose(state[:, :3], ee_path, atol=1e-6)
    assert np.abs(action).max() <= 1.0 + 1e-6
    assert (action[len(action) // 2 :, 6] > 0.9).all()  # the closed gripper while pushing
    assert np.abs(action[:, :3]).max() > 0.2  # it moved
    success = table["next.success"].to_pylist()
    assert success[0] is False and success[-1] is True
    tail = len(success) - success.index(True)
    assert 0.3 * 20 <= tail <= 1.0 * 20, tail  # ended ~0.5 s after success (20 fps)
    episodes = pq.read_table(dataset / EPISODES_PATH)
    assert episodes["success"].to_pylist() == [True]  # stored with the episode
    init = table["observation.libero.init_state"].to_pylist()
    steps = np.array(table["observation.libero.step"].to_pylist())
    assert len(set(init)) == 1 and init[0] >= 0 and (np.diff(steps) >= 0).all()
    applied = np.array(table["observation.libero.applied_action"].to_pylist())
    assert applied.shape == (len(table), 7) and np.abs(applied[:, :3]).max() > 0.2
    # The scene's objects on every frame (the status's, in its order), and the episode's seed.
    objects = list(task["objects"])
    feature = info["features"]["observation.environment_state"]
    assert feature["info"]["objects"] == objects and feature["shape"] == [7 * len(objects)]
    env = np.array(table["observation.environment_state"].to_pylist()).reshape(len(table), -1, 7)
    np.testing.assert_allclose(np.linalg.norm(env[:, :, 3:], axis=2), 1.0, atol=1e-4)
    start = np.array(robot["task"]["objects"][DRAWER])
    assert np.linalg.norm(env[0, objects.index(DRAWER), :3] - start) < 0.05, (env[0], start)
    assert episodes["seed"].to_pylist() == [task["seed"]] and init[0] == task["seed"] % 50


def test_recorded_images_have_the_public_datasets_orientation(
    drawer_episode: dict[str, Any],
) -> None:
    """The public LIBERO datasets store robosuite's raw render rotated by 180° (docs/libero.md);
    the recorded agentview of the episode's init state matches robosuite's own render of it, so
    turned, and
    none of the other three layouts (tests/data/make_libero_reference.py wrote the reference)."""
    table = pq.read_table(next((drawer_episode["dataset"] / "data").rglob("*.parquet")))
    init = int(table["observation.libero.init_state"][0].as_py())
    refs = np.load(Path(__file__).parent / "data" / "libero_90_0_agentview_raw.npy")
    assert init < len(refs), f"init state {init}: add it to tests/data/make_libero_reference.py"
    raw = refs[init].astype(float)
    public = raw[::-1, ::-1]
    video = next((drawer_episode["dataset"] / "videos" / "observation.images.image").rglob("*.mp4"))
    with av.open(str(video)) as container:  # the first frame (before the arm moved)
        first = next(container.decode(video=0)).to_ndarray(format="rgb24")
    # The episode opens on a rendered frame of every camera, not black: the recording waited
    # for them (server/recording/recorder.py, FIRST_FRAMES_TIMEOUT_S).
    assert first.std() > 10, float(first.std())
    camera_times = [c for c in table.column_names if c.startswith("observation.camera_time.")]
    assert len(camera_times) == 2 and all(table[c][0].as_py() > 0 for c in camera_times), [
        table[c][0].as_py() for c in camera_times
    ]
    ours = _block_mean(first.astype(float))
    layouts = {
        "public (raw turned 180°)": public,
        "raw robosuite (upside down)": raw,
        "true view (our renderer)": raw[::-1],
        "true view, 180°": raw[:, ::-1],
    }
    corr = {name: round(_corr(ours, ref), 3) for name, ref in layouts.items()}
    best, *others = corr.values()
    assert best > 0.8 and best - max(others) > 0.2, corr
    # What that means on the image: the Panda (far side of the table from the agentview camera)
    # is in the top rows, the cabinet (left of the true view) on the right half.


def test_xrteach_replay_cli_reproduces_the_recorded_success(
    drawer_episode: dict[str, Any],
) -> None:
    """`xrteach replay DIR --episode 0 --json` as a user runs it: the recorded actions, stepped
    open-loop in a new worker from the episode's init state, close the drawer too (exit 0)."""
    dataset = drawer_episode["dataset"]
    done = subprocess.run(
        [sys.executable, "-m", "server.cli", "replay", str(dataset), "--episode", "0", "--json"],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=Path(__file__).resolve().parent.parent,
        env={**os.environ, "XDG_CONFIG_HOME": str(dataset.parent / "config")},
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout)
    table = pq.read_table(next((dataset / "data").rglob("*.parquet")))
    steps = np.array(table["observation.libero.step"].to_pylist())
    # Every step the recording caught is replayed with the action the worker applied.
    assert report["exact_steps"] == len(set(steps.tolist()) - {0}), report
    assert report["recorded_success"] and report["success"], report
    # (the driver-level test checked this on its own replay until the server tests took it over)
    assert abs(report["success_step"] - report["recorded_success_step"]) <= 2, report
    init = table["observation.libero.init_state"].to_pylist()
    assert report["task"] == DRAWER_TASK and report["init_state"] == init[0]
    assert report["steps"] == steps[-1] and report["held_steps"] == steps[0]
    assert report["frames"] == len(table)
    assert abs(report["success_step"] - report["recorded_success_step"]) <= 10, report


def test_the_recorded_episode_exports_as_huggingfacevla_libero(
    drawer_episode: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`xrteach episodes export SRC DST --as HuggingFaceVLA/libero` on the operator's episode:
    the public dataset's schema (tests/data, from its card), every 20 Hz frame kept under its
    fps label of 10, the same states and actions, and our video frames as its PNG images."""
    from server.cli import main
    from server.recording.export import decode_png

    src = drawer_episode["dataset"]
    dst = tmp_path / "public"
    argv = ["episodes", "export", str(src), str(dst), "--as", "HuggingFaceVLA/libero", "--json"]
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    report = json.loads(out.out)
    public = json.loads((REPO / "tests" / "data" / "huggingfacevla_libero_info.json").read_text())
    info = json.loads((dst / "meta" / "info.json").read_text())
    assert info["features"] == public["info"]["features"]
    assert (info["fps"], info["robot_type"]) == (10, "panda") and public["info"]["fps"] == 10
    assert check_dataset(dst) == []
    ours = pq.read_table(next((src / "data").rglob("*.parquet")))
    theirs = pq.read_table(next((dst / "data").rglob("*.parquet")))
    n = len(ours)
    assert report["frames"] == len(theirs) == n and report["success"] == [True]
    for key in ("observation.state", "action"):
        np.testing.assert_array_equal(
            np.array(theirs[key].to_pylist()), np.array(ours[key].to_pylist())
        )
    np.testing.assert_allclose(theirs["timestamp"].to_numpy(), np.arange(n) / 10, atol=1e-6)
    assert pq.read_table(dst / EPISODES_PATH)["success"].to_pylist() == [True]
    for key in ("observation.images.image", "observation.images.image2"):
        video = next((src / "videos" / key).rglob("*.mp4"))
        with av.open(str(video)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        pngs = theirs[key].to_pylist()
        assert len(frames) == len(pngs) == n
        for k in (0, n // 2, n - 1):
            np.testing.assert_array_equal(decode_png(pngs[k]["bytes"]), frames[k])
        assert frames[n // 2].std() > 10  # a rendered scene, not a blank frame


def _worker_pids(server: RunningServer) -> list[int]:
    """The LIBERO worker(s) this test's server started (its child processes running worker.py)."""
    found: list[int] = []
    todo = [server.process.pid]
    while todo:  # the server's descendants: the worker is a child of the control core
        pid = todo.pop()
        for task in Path(f"/proc/{pid}/task").iterdir():
            children = [int(c) for c in (task / "children").read_text().split()]
            todo += children
            found += children
    return [c for c in found if b"worker.py" in Path(f"/proc/{c}/cmdline").read_bytes()]


def test_a_killed_worker_is_a_fault_not_a_crash(server: RunningServer) -> None:
    (pid,) = _worker_pids(server)
    os.kill(pid, signal.SIGKILL)
    assert wait_for(lambda: server.status()["robot"]["health"]["fault"], timeout=5)
    status = server.status()  # the server still answers
    assert status["robot"]["health"]["fault_code"] == "worker_exited"
    assert status["teleop"]["state"] != "engaged"
    assert server.post("/api/teleop/engage").status_code == 409  # blocked until recovered
    # Recover starts a new worker (env build, seconds): a longer timeout than other calls.
    r = httpx.post(
        server.base_url + "/api/robot/recover",
        json={"confirm": True},
        headers=server.auth,
        timeout=120,
    )
    assert r.status_code == 200, r.text
    assert wait_for(lambda: server.status()["robot"]["health"]["ok"], timeout=10)
    assert _worker_pids(server) != [pid]


def test_estop_holds_the_pose_the_worker_measures(server: RunningServer) -> None:
    streamer = start_operator(server)
    try:
        assert wait_for(lambda: server.post("/api/teleop/engage").status_code == 200, timeout=5)
        time.sleep(0.3)
        start = _ee(server)
        streamer.move_right(_xr(np.array([0.0, 0.0, 0.08])), duration_s=0.4)  # up 8 cm, fast
        r = server.post("/api/estop", {"reason": "test"})
        assert r.status_code == 200, r.text
        time.sleep(0.2)
        at_stop = _ee(server)
        time.sleep(0.8)
        held = _ee(server)
        assert np.linalg.norm(held - at_stop) < 0.01, (at_stop, held)  # holds, no drift
        assert held[2] - start[2] < 0.07  # stopped short of the target, not carried on
    finally:
        server.post("/api/estop/clear")
        streamer.stop()


def test_both_libero_cameras_stream_over_webrtc_while_an_operator_drives() -> None:
    """A real server on `--robot libero` (its defaults: both cameras at 256×256, 20 fps) streams
    agentview and wrist to an aiortc viewer while an engaged operator drives at 20 Hz
    (tests/tools/video_probe.py, loopback-only namespace). The benchmark has the numbers on a
    quiet machine (20 fps each); here a floor that a loaded machine still clears."""
    prefix = loopback_netns_or_skip()
    cmd = [*prefix, sys.executable, "-m", "tests.tools.video_probe", "--seconds", "5"]
    cmd += ["--drive", "--telemetry", "--robot", "libero", "--task", DRAWER_TASK]
    cmd += ["--cameras", "all"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-4000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    cameras = result["viewers"][0]["cameras"]
    detail = json.dumps({k: v for k, v in result.items() if k not in ("status", "log_tail")})
    assert sorted(cameras) == ["scene", "wrist"], detail
    for name, cam in cameras.items():
        assert cam["size"] == [256, 256], (name, detail)
        # Frames keep flowing; the rate is the benchmark's (bench/bench_libero.py: 20 fps each
        # on a quiet machine, docs/libero.md). The floor is what a loaded machine still clears:
        # 8 failed once on the 2-core AMD EPYC host (scene 4.8 fps with the control loop
        # missing ticks meanwhile, i.e. the whole machine short of CPU).
        assert cam["fps"] >= 3.0, (name, detail)
        assert cam["unstamped"] == 0, (name, detail)  # our rendered frames, end to end
        assert cam["pixel_std"] > 10.0, (name, detail)  # a scene, not a blank feed
    status = result["status"]
    assert status["teleop"]["state"] == "engaged", status["teleop"]
    assert status["video"]["cameras"]["scene"]["viewers"] == 1
    control = result["telemetry"]["control"]
    assert control["ticks"] > 0 and control["frames_commanded"] > 0


def test_ctrl_c_to_the_group_stops_server_core_and_worker(server: RunningServer) -> None:
    """The last of the module's server: SIGINT to its whole process group, as a terminal's
    Ctrl-C sends it, reaches the core and the LIBERO worker too; they ignore it and the server
    stops them in order (tests/test_stop.py: every signal, both ways, a recording kept)."""
    core_pid = int(server.status()["control"]["core"]["pid"])
    (worker_pid,) = _worker_pids(server)
    deadline = time.monotonic() + 180  # serving as a user sees it: the cameras' frames flow
    while time.monotonic() < deadline:
        cameras = server.status()["video"]["cameras"]
        if all(cam["state"] != "starting" for cam in cameras.values()):
            break
        time.sleep(0.5)
    t0 = time.monotonic()
    os.killpg(server.process.pid, signal.SIGINT)
    code = server.process.wait(timeout=60)
    took = time.monotonic() - t0
    # What the stop printed: the module's earlier tests kill the worker on purpose (an ERROR).
    log = server.log().split("SIGINT: stopping", 1)[-1]
    assert code == 0 and "Traceback" not in log and " ERROR " not in log, log[-3000:]
    assert took <= 3.0, f"stopped in {took:.2f} s\n{log[-3000:]}"
    for pid in (core_pid, worker_pid):
        status = Path(f"/proc/{pid}/status")
        assert not status.exists() or "zombie" in status.read_text(), f"{pid} outlived the server"
