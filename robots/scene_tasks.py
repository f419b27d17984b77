"""Named tasks with success checks for our own MuJoCo scenes (LIBERO's come from the benchmark).

A check reads the simulation's `data` (after `mj_step`, positions and velocities are current) and
says whether the task is done; `MujocoSim` runs it after every physics chunk and reports it in
`RobotState.task` (latched per episode: a reset starts a new one).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

Check = Callable[[mujoco.MjModel, mujoco.MjData], bool]


@dataclass(frozen=True)
class ObjectStart:
    """Where a free body may start: offsets from its place in the scene, drawn uniformly.

    `dx`, `dy` [m] in the world frame, `yaw` [deg] about world z; the height stays the scene's
    (the checks measure lifts and resting heights from it)."""

    body: str
    dx: tuple[float, float] = (0.0, 0.0)
    dy: tuple[float, float] = (0.0, 0.0)
    yaw: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class SceneTask:
    name: str  # "panda/cube_in_bowl"
    language: str  # the instruction, the dataset's task
    check: Check
    objects: tuple[str, ...] = ()  # bodies whose poses `RobotState.task.objects` reports
    # How a seeded reset places the objects (docs/robots.md lists them per task); ranges of
    # different bodies are disjoint by construction, so no draw makes two objects overlap.
    starts: tuple[ObjectStart, ...] = ()


def place_objects(model: mujoco.MjModel, data: mujoco.MjData, task: SceneTask, seed: int) -> None:
    """Put `task`'s objects where `seed` draws them (on `data`, after `mj_resetData`): same seed,
    same start. The draws are made in the order of `task.starts`, three per body."""
    rng = np.random.default_rng(seed)
    for start in task.starts:
        dx, dy = rng.uniform(*start.dx), rng.uniform(*start.dy)
        yaw = np.radians(rng.uniform(*start.yaw))
        adr = int(model.jnt_qposadr[model.body_jntadr[model.body(start.body).id]])
        data.qpos[adr : adr + 3] = model.qpos0[adr : adr + 3] + [dx, dy, 0.0]
        turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        q = np.empty(4)
        mujoco.mju_mulQuat(q, turn, model.qpos0[adr + 3 : adr + 7])
        data.qpos[adr + 3 : adr + 7] = q


def cube_in_bowl(
    cube: str = "cube", bowl: str = "bowl", radius: float = 0.06, max_height: float = 0.06
) -> Check:
    """The cube rests inside the bowl: centre within `radius` of the bowl's axis, at most
    `max_height` above its base, and (nearly) still — so a cube carried over it does not count."""

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        c, b = model.body(cube).id, model.body(bowl).id
        d = data.xpos[c] - data.xpos[b]
        if float(np.hypot(d[0], d[1])) > radius or not 0.0 < float(d[2]) < max_height:
            return False
        dof = int(model.jnt_dofadr[model.body_jntadr[c]])
        return float(np.linalg.norm(data.qvel[dof : dof + 3])) < 0.05

    return check


def _free_qpos0(model: mujoco.MjModel, body: str) -> np.ndarray:
    """Where a free body starts (its free joint's qpos0 position)."""
    adr = int(model.jnt_qposadr[model.body_jntadr[model.body(body).id]])
    return np.asarray(model.qpos0[adr : adr + 3], dtype=np.float64)


def _speed(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> float:
    dof = int(model.jnt_dofadr[model.body_jntadr[model.body(body).id]])
    return float(np.linalg.norm(data.qvel[dof : dof + 3]))


def _contacts(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> Iterator[tuple[int, int]]:
    """(the other body, its geom) of every contact `body` has now. Reads the contact arrays
    whole: `data.contact[i]` builds a struct view per contact, ~3 µs each."""
    n = data.ncon
    geoms1, geoms2 = data.contact.geom1[:n].tolist(), data.contact.geom2[:n].tolist()
    bodyid = model.geom_bodyid
    for g1, g2 in zip(geoms1, geoms2, strict=True):
        b1, b2 = int(bodyid[g1]), int(bodyid[g2])
        if b1 == body:
            yield b2, g2
        elif b2 == body:
            yield b1, g1


def touching_names(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> tuple[str, ...]:
    """What touches `body` now, sorted (the status's `task.touching`): body names, and for the
    world body's own geoms (a table, the floor) the geom's name, else "world"."""
    b = model.body(body).id
    return tuple(
        sorted(
            {
                model.body(other).name if other else (model.geom(g).name or "world")
                for other, g in _contacts(model, data, b)
                if other != b
            }
        )
    )


def _touching(model: mujoco.MjModel, data: mujoco.MjData, body: int, prefix: str) -> set[int]:
    """Bodies whose names start with `prefix` that touch `body` now."""
    return {
        other
        for other, _ in _contacts(model, data, body)
        if model.body(other).name.startswith(prefix)
    }


def cube_flipped(cube: str = "cube", min_tilt_deg: float = 60.0) -> Check:
    """The cube rests on another face: its face that was up at the start points at least
    `min_tilt_deg` away from world up, its centre back at its resting height (±1 cm, so a cube
    held up tilted does not count) and (nearly) still."""
    cos_max = float(np.cos(np.radians(min_tilt_deg)))

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        c = model.body(cube).id
        up = float(data.xmat[c][8])  # world z of the cube's own z axis (up at the start)
        rest_z = float(_free_qpos0(model, cube)[2])
        if up > cos_max or abs(float(data.xpos[c][2]) - rest_z) > 0.01:
            return False
        return _speed(model, data, cube) < 0.05

    return check


def held_up(obj: str, hand_prefix: str, lift: float = 0.05, min_contacts: int = 2) -> Check:
    """`obj` is held at least `lift` above where it started, touched by at least
    `min_contacts` bodies of the hand (a pinch: two fingers) and by nothing else."""

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        b = model.body(obj).id
        if float(data.xpos[b][2]) - float(_free_qpos0(model, obj)[2]) < lift:
            return False
        return len(_touching(model, data, b, hand_prefix)) >= min_contacts and not (
            _touching(model, data, b, "") - _touching(model, data, b, hand_prefix)
        )

    return check


def pinched_up(obj: str, *, thumb: str, fingers: tuple[str, ...], lift: float = 0.05) -> Check:
    """`obj` is held at least `lift` above where it started in a pinch: touched by the thumb
    (bodies named `thumb`…) and by exactly one of the `fingers` (each a body-name prefix), and
    by nothing else (not the palm, another finger, the table or another object)."""

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        b = model.body(obj).id
        if float(data.xpos[b][2]) - float(_free_qpos0(model, obj)[2]) < lift:
            return False
        names = [model.body(t).name for t in _touching(model, data, b, "")]
        if not any(n.startswith(thumb) for n in names):
            return False
        touching = {f for f in fingers for n in names if n.startswith(f)}
        return len(touching) == 1 and all(n.startswith((thumb, *fingers)) for n in names)

    return check


def handed_over(obj: str, giver: str, taker: str, lift: float = 0.05) -> Check:
    """`obj` was held up by the `giver` arm's gripper alone, then by the `taker`'s alone (in
    that order, within one episode). Stateful: a simulation time that went back (a reset)
    starts over."""
    giver_holds = held_up(obj, giver, lift, min_contacts=1)
    taker_holds = held_up(obj, taker, lift, min_contacts=1)
    # Per simulation (its MjData): [given, last sim time].
    seen: dict[int, list[float]] = {}

    def check(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        state = seen.setdefault(id(data), [0.0, -1.0])
        if float(data.time) < state[1]:
            state[0] = 0.0
        state[1] = float(data.time)
        if not state[0]:
            state[0] = float(giver_holds(model, data))
            return False
        return taker_holds(model, data)

    return check
