"""Seeded starts, the task objects' state in recordings and the scripted demonstrators
(server/demos, `xrteach demos`): one panda server for the module, one per Allegro task."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from robots.registry import get_setup
from robots.sim import MujocoSim
from server.demos.moves import rest_hands, start_operator, wait_for
from server.demos.run import record_episode
from server.demos.tasks import DEMONSTRATORS
from server.recording.check import check_dataset
from server.recording.features import ENVIRONMENT_KEY, environment_names
from server.recording.layout import EPISODES_PATH
from server.recording.replay import replay_episode
from tests.conftest import RunningServer, start_server, stop_server
from tests.setup_helpers import SCRIPTED

# A server's start-up at load 30 on the 2 cores took over 60 s (the launcher's default).
START_S = 180.0
TASKS = [
    (setup, t.name)
    for setup in ("panda", "allegro", "xarm7-bimanual")
    for t in get_setup(setup).tasks
]


def _start(setup: str, task: str, seed: int) -> dict[str, np.ndarray]:
    """The task objects' qpos (position and quaternion) of the sim built from `seed`."""
    return _qpos(get_setup(setup).sim_for(task, seed))


def _qpos(sim: MujocoSim) -> dict[str, np.ndarray]:
    m, d = sim.model, sim.data
    assert sim.task is not None
    return {
        name: d.qpos[int(m.jnt_qposadr[m.body(name).jntadr[0]]) :][:7].copy()
        for name in sim.task.objects
    }


@pytest.mark.parametrize(("setup", "task"), TASKS)
def test_a_seed_draws_one_start_and_other_seeds_draw_others(setup: str, task: str) -> None:
    """Same seed, same start (object poses equal to the bit, built with it or reset to it);
    ten seeds, ten starts; each object inside its documented range (offsets from the scene's
    place, yaw about z), at the scene's height; the robot at home. A reset without a seed takes
    the next one."""
    chosen = get_setup(setup).task(task)
    assert chosen is not None and chosen.starts, f"{task} has no seeded start"
    sim = get_setup(setup).sim_for(task, 11)
    built = _qpos(sim)
    m = sim.model
    starts = []
    for seed in range(10):
        sim.reset(seed)
        starts.append(_qpos(sim))
    sim.reset(11)
    assert all(np.array_equal(v, built[k]) for k, v in _qpos(sim).items())
    for obj in chosen.starts:
        adr = int(m.jnt_qposadr[m.body(obj.body).jntadr[0]])
        home = m.qpos0[adr : adr + 3]
        xy = np.array([s[obj.body][:2] - home[:2] for s in starts])
        assert len({tuple(np.round(p, 6)) for p in xy}) == 10
        assert (xy[:, 0] >= obj.dx[0] - 1e-9).all() and (xy[:, 0] <= obj.dx[1] + 1e-9).all()
        assert (xy[:, 1] >= obj.dy[0] - 1e-9).all() and (xy[:, 1] <= obj.dy[1] + 1e-9).all()
        assert np.allclose([s[obj.body][2] for s in starts], home[2])
        yaw = np.degrees([2 * np.arctan2(s[obj.body][6], s[obj.body][3]) for s in starts])
        assert (yaw >= obj.yaw[0] - 1e-6).all() and (yaw <= obj.yaw[1] + 1e-6).all(), yaw
        # Spread over the range, not stuck at one end: 10 draws cover most of it.
        assert np.ptp(xy[:, 0]) > 0.5 * (obj.dx[1] - obj.dx[0])
        assert np.ptp(xy[:, 1]) > 0.5 * (obj.dy[1] - obj.dy[0])
        if obj.yaw != (0.0, 0.0):
            assert np.ptp(yaw) > 0.5 * (obj.yaw[1] - obj.yaw[0])
    home_q = np.concatenate([arm.home_q for arm in get_setup(setup).spec.arms])
    assert np.allclose(sim.state().q[: len(home_q)], home_q, atol=1e-9)
    episode = sim.state().task.episode  # type: ignore[union-attr]
    sim.reset()
    task_state = sim.state().task
    assert task_state is not None and (task_state.seed, task_state.episode) == (12, episode + 1)
    sim.reset(12)
    again = _qpos(sim)
    sim.reset(11)
    sim.reset()
    assert all(np.array_equal(v, again[k]) for k, v in _qpos(sim).items())


# -- one panda server ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def panda(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(
        tmp_path_factory.mktemp("demos-panda"), "--seed", "7", *SCRIPTED, timeout_s=START_S
    )
    yield srv
    stop_server(srv)


def _objects(server: RunningServer) -> dict[str, np.ndarray]:
    return {k: np.array(v) for k, v in server.status()["robot"]["task"]["objects"].items()}


def test_the_server_resets_to_a_seed_and_refuses_any_other_value(panda: RunningServer) -> None:
    """`--seed 7` is the first start; `POST /api/sim/reset {"seed": 3}` puts the objects where
    seed 3 draws them (the sim's own draw, to 2 mm: they settle on the table); no seed: the
    next (4). A seed that is not an int in 0 … 2³¹−1 (a string, a float, a bool, out of range)
    is 422 and changes nothing."""
    task = panda.status()["robot"]["task"]
    assert task["seed"] == 7, task
    for seed in (3, None):
        r = panda.post("/api/sim/reset", None if seed is None else {"seed": seed})
        assert r.status_code == 200, r.text
        want = 3 if seed == 3 else 4
        assert panda.status()["robot"]["task"]["seed"] == want
        drawn = _start("panda", "", want)
        for name, p in _objects(panda).items():
            np.testing.assert_allclose(p, drawn[name][:3], atol=0.002, err_msg=name)
        wxyz = np.array(panda.status()["robot"]["task"]["object_wxyz"]["cube"])
        assert abs(abs(float(wxyz @ drawn["cube"][3:])) - 1.0) < 1e-3
    before = _objects(panda)
    for bad in (-1, 2**31, "5", 5.0, True, [5]):
        r = panda.post("/api/sim/reset", {"seed": bad})
        assert r.status_code == 422, (bad, r.text)
        r = panda.post("/api/recording/start", {"task": "put the cube in the bowl", "seed": bad})
        assert r.status_code == 422, (bad, r.text)
    assert panda.status()["robot"]["task"]["seed"] == 4
    assert not panda.status()["recording"]["active"]
    for name, p in _objects(panda).items():  # a reset would move them by centimetres; a
        np.testing.assert_allclose(p, before[name], atol=1e-3)  # resting cube settles ~0.2 mm


def test_the_panda_demonstrator_records_seeded_episodes_with_the_objects_state(
    panda: RunningServer,
) -> None:
    """Two seeds through the package's runner (the `xrteach demos` path) on the module's
    server: each is kept, labelled with its seed and with the server's success; at least one
    succeeds (ending itself), with the cube in the bowl on its last frame (the demonstrator's
    rate is measured over 20 seeds with `xrteach demos`, docs/policy.md: not every seed
    succeeds, so a test of two would fail now and then if it asked for both).
    `observation.environment_state` holds cube and bowl poses on every frame, at the start
    where the seed drew them. Replayed open loop, a successful episode succeeds from its own
    seed and fails from the other's (the cube is elsewhere)."""
    demo = DEMONSTRATORS["panda/cube_in_bowl"]
    streamer = start_operator(panda)
    try:
        results = [record_episode(panda, streamer, demo, seed) for seed in (21, 22)]
    finally:
        rest_hands(streamer)
        streamer.stop()
    assert all(r.episode is not None for r in results) and any(r.success for r in results)
    dataset = panda.log_path.parent / "dataset"
    assert wait_for(lambda: check_dataset(dataset) == [], timeout=5), check_dataset(dataset)
    episodes = pq.read_table(dataset / EPISODES_PATH).to_pylist()
    mine = [e for e in episodes if e["episode_index"] in {r.episode for r in results}]
    assert [(e["seed"], e["success"]) for e in mine] == [(r.seed, r.success) for r in results]
    info = pq.read_schema(next((dataset / "data").rglob("*.parquet")))
    assert ENVIRONMENT_KEY in info.names
    feature = json.loads((dataset / "meta" / "info.json").read_text())["features"][ENVIRONMENT_KEY]
    assert feature["names"] == environment_names(("cube", "bowl"))
    assert feature["dtype"] == "float32" and feature["shape"] == [14]
    for result in results:
        rows = pq.read_table(
            dataset / "data" / "chunk-000" / f"file-{result.episode:03d}.parquet"
        ).to_pylist()
        env = np.array([r[ENVIRONMENT_KEY] for r in rows], dtype=np.float64).reshape(
            len(rows), 2, 7
        )
        drawn = _start("panda", "", result.seed)
        np.testing.assert_allclose(env[0, 0, :3], drawn["cube"][:3], atol=0.003)
        np.testing.assert_allclose(env[0, 1, :3], drawn["bowl"][:3], atol=0.003)
        np.testing.assert_allclose(np.linalg.norm(env[:, :, 3:], axis=2), 1.0, atol=1e-4)
        assert not rows[0]["next.success"]
        if result.success:
            cube, bowl = env[-1, 0, :3], env[-1, 1, :3]
            assert np.hypot(*(cube[:2] - bowl[:2])) < 0.06 and rows[-1]["next.success"]
    done = next(r for r in results if r.success)
    elsewhere = 43 - done.seed  # the other of 21 and 22
    own = replay_episode(dataset, done.episode)  # type: ignore[arg-type]
    other = replay_episode(dataset, done.episode, seed=elsewhere)  # type: ignore[arg-type]
    assert (own.seed, own.success) == (done.seed, True)
    assert (other.seed, other.success) == (elsewhere, False)


# -- the Allegro demonstrator (cube_flipped; peg_lift's is not finished) ----------------------------------------------
@pytest.mark.parametrize("task", ["allegro/cube_flipped"])
def test_the_allegro_demonstrators_succeed_from_seeded_starts(tmp_path: Path, task: str) -> None:
    """Two seeds each, the runner's path: both kept with their seeds and the server's success,
    at least one successful (the rate over more seeds: docs/policy.md)."""
    server = start_server(
        tmp_path, "--robot", "allegro", "--task", task, *SCRIPTED, timeout_s=START_S
    )
    streamer = start_operator(server)
    try:
        results = [record_episode(server, streamer, DEMONSTRATORS[task], s) for s in (5, 6)]
    finally:
        streamer.stop()
        server.stop()
    assert any(r.success for r in results), results
    assert check_dataset(tmp_path / "dataset") == []
    episodes = pq.read_table(tmp_path / "dataset" / EPISODES_PATH).to_pylist()
    assert [(e["seed"], e["success"]) for e in episodes] == [(r.seed, r.success) for r in results]
