"""`xrteach replay DIR --episode N`: play an episode's recorded actions in the simulation.

The sim starts at the episode's first recorded joint positions; between two samples the command
is interpolated linearly (the live control loop commanded at its own, higher rate). At every
sample the replayed joints and end-effector are compared with the recorded observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from robots.registry import UnknownTask, get_setup
from robots.scene_tasks import SceneTask
from robots.spec import RobotCommand, RobotSpec
from server.recording.check import Progress, data_file, load_episodes, load_info
from server.recording.dataset import column_numpy
from server.recording.features import state_names
from server.recording.files import DatasetError, regular_file
from server.recording.layout import INFO_PATH

SUBSTEPS = 4  # command updates per sample period


class ReplayError(ValueError):
    pass


def _episode_rows(root: Path, info: dict[str, Any], row: dict[str, Any], episode: int) -> pa.Table:
    """One episode's rows of its data file (read inside the dataset root only)."""
    path = data_file(root, info, row)
    table = pq.read_table(regular_file(root, path.relative_to(root), limit=1 << 40))
    return table.filter(table["episode_index"].to_numpy() == episode)


def _open_episode(
    root: Path, episode: int, required: tuple[str, ...], not_ours: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The dataset's info and the episode's row, with the `required` features, else ReplayError
    (`not_ours`: what a missing feature means for this kind of replay)."""
    try:
        info = load_info(root)
        episodes = load_episodes(root, info)
    except DatasetError as exc:
        raise ReplayError(str(exc)) from exc
    if not 0 <= episode < len(episodes):
        raise ReplayError(f"no episode {episode}; {root} has {len(episodes)} episodes")
    for key in required:
        if key not in info["features"]:
            raise ReplayError(f"{root / INFO_PATH}: feature {key!r} is missing: {not_ours}")
    return info, episodes[episode]


def _unreadable(root: Path, episode: int, exc: Exception) -> ReplayError:
    """The error for an episode whose data cannot be read (a dataset error says its own fix)."""
    if isinstance(exc, DatasetError):
        return ReplayError(str(exc))
    return ReplayError(
        f"episode {episode}'s data file cannot be replayed ({type(exc).__name__}: {exc}): "
        f"`xrteach episodes check {root}` lists the problems"
    )


@dataclass(frozen=True)
class ReplayReport:
    episode: int
    setup: str
    frames: int
    joint_error_max_rad: float
    joint_error_rms_rad: float
    ee_error_max_m: float
    ee_error_mean_m: float
    ee_path_replayed: np.ndarray  # (frames, arms, 3)
    ee_path_recorded: np.ndarray
    seed: int | None = None  # the start replayed from (the episode's own unless asked)
    success: bool | None = None  # the task's success check passed in the replay (None: no task)
    recorded_success: bool | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "setup": self.setup,
            "frames": self.frames,
            "joint_error_max_rad": round(self.joint_error_max_rad, 6),
            "joint_error_rms_rad": round(self.joint_error_rms_rad, 6),
            "ee_error_max_mm": round(self.ee_error_max_m * 1e3, 3),
            "ee_error_mean_mm": round(self.ee_error_mean_m * 1e3, 3),
            "seed": self.seed,
            "success": self.success,
            "recorded_success": self.recorded_success,
        }


def _command(spec: RobotSpec, action: np.ndarray) -> RobotCommand:
    arm_q, hand_q, offset = {}, {}, 0
    for arm in spec.arms:
        n = len(arm.joint_names)
        arm_q[arm.name] = action[offset : offset + n].astype(np.float64)
        offset += n
    for hand in spec.hands:
        n = len(hand.joint_names)
        hand_q[hand.name] = action[offset : offset + n].astype(np.float64)
        offset += n
    grippers = {g: float(action[offset + i]) for i, g in enumerate(spec.gripper_names)}
    if hand_q:
        return RobotCommand(arm_q=arm_q, grippers=grippers, hand_q=hand_q)
    return RobotCommand(arm_q=arm_q, grippers=grippers)


def _scene_task(setup: str, text: str) -> SceneTask | None:
    """The scene task an episode's task text names; free text (the operator's own words):
    the setup's default task. None: the setup has no tasks."""
    tasks = get_setup(setup).tasks
    if not tasks:
        return None
    try:
        return get_setup(setup).task(text)
    except UnknownTask:
        return tasks[0]


def replay_episode(
    root: Path,
    episode: int,
    *,
    setup: str | None = None,
    seed: int | None = None,
    progress: bool = False,
) -> ReplayReport:
    """Replay open loop on the episode's task from `seed`'s start (None: the episode's own
    seed, so the scene starts as it was recorded); the report says whether the task's success
    check passed. Another seed's start gives the open-loop baseline: the same actions, objects
    elsewhere."""
    info, row = _open_episode(
        root,
        episode,
        ("action", "observation.state", "observation.ee_pose"),
        "this is not an xrteach recording (or info.json was edited)",
    )
    setup_name = setup or str(info.get("robot_type"))
    spec = get_setup(setup_name).spec
    features = info["features"]
    if features["action"].get("names") != state_names(spec):
        raise ReplayError(
            f"the episode's actions are for {features['action'].get('names')}, setup "
            f"{setup_name!r} has {state_names(spec)}: replay with --robot {info.get('robot_type')}"
        )
    try:
        table = _episode_rows(root, info, row, episode)
        dim = features["action"]["shape"][0]
        actions = column_numpy(table, "action", (dim,)).astype(np.float64)
        states = column_numpy(table, "observation.state", (dim,)).astype(np.float64)
        ee_dim = features["observation.ee_pose"]["shape"][0]
        ee_rec = column_numpy(table, "observation.ee_pose", (ee_dim,)).reshape(len(table), -1, 7)
    except (DatasetError, KeyError, ValueError, TypeError, pa.ArrowException) as exc:
        raise _unreadable(root, episode, exc) from exc
    if len(table) == 0 or not (np.isfinite(actions).all() and np.isfinite(states).all()):
        raise ReplayError(
            f"episode {episode} has no rows or non-finite actions: "
            f"`xrteach episodes check {root}` lists the problems"
        )
    fps = int(info["fps"])

    make_sim = get_setup(setup_name).make_sim
    if make_sim is None:
        raise ReplayError(f"setup {setup_name!r} has no MuJoCo scene of ours to replay in")
    chosen = _scene_task(setup_name, str(row["tasks"][0]) if row.get("tasks") else "")
    recorded_seed = row.get("seed")
    if seed is None and isinstance(recorded_seed, int) and recorded_seed >= 0:
        seed = recorded_seed
    sim: Any = make_sim() if chosen is None else make_sim(task=chosen, seed=seed)
    model, data = sim.model, sim.data
    n_joints = len(spec.joint_names)
    for name, q in zip(spec.joint_names, states[0, :n_joints], strict=True):
        data.qpos[model.joint(name).qposadr[0]] = q
    mujoco.mj_forward(model, data)
    sim.command(_command(spec, actions[0]))
    dt = float(model.opt.timestep)
    sim.step(1)

    # Sample k was measured at its real capture time (on the 1/fps grid up to scheduling
    # jitter, and off it where a late tick was filled): replay on that clock.
    n = len(table)
    t_rec = np.arange(n) / fps
    if "observation.capture_time" in table.column_names:
        cap = table["observation.capture_time"].to_numpy().astype(np.float64)
        if np.all(cap > 0) and np.all(np.diff(cap) >= 0):
            t_rec = cap - cap[0]
    max_chunk = max(1, round(1.0 / fps / SUBSTEPS / dt))  # command updates ≥ SUBSTEPS per period
    t_sim = 0.0
    q_rep = np.zeros((n, n_joints))
    ee_rep = np.zeros((n, len(spec.arms), 3))
    bar = Progress(n, f"replaying episode {episode}") if progress else None
    for k in range(n):
        while t_sim + dt / 2 < t_rec[k]:
            chunk = min(max_chunk, max(1, round((t_rec[k] - t_sim) / dt)))
            action = np.array([np.interp(t_sim, t_rec, actions[:, j]) for j in range(dim)])
            sim.command(_command(spec, action))
            sim.step(chunk)
            t_sim += chunk * dt
        state = sim.state()
        q_rep[k] = state.q
        for i, arm in enumerate(spec.arms):
            ee_rep[k, i] = state.end_effectors[arm.name].position
        if bar:
            bar.step()
    if bar:
        bar.close()
    final = sim.state().task
    recorded = row.get("success")
    joint_err = np.abs(q_rep - states[:, :n_joints])
    ee_err = np.linalg.norm(ee_rep - ee_rec[:, :, :3], axis=-1)
    return ReplayReport(
        episode=episode,
        setup=setup_name,
        frames=n,
        joint_error_max_rad=float(joint_err.max()),
        joint_error_rms_rad=float(np.sqrt(np.mean(joint_err**2))),
        ee_error_max_m=float(ee_err.max()),
        ee_error_mean_m=float(ee_err.mean()),
        ee_path_replayed=ee_rep,
        ee_path_recorded=ee_rec[:, :, :3],
        seed=seed if chosen is not None else None,
        success=None if final is None else bool(final.success),
        recorded_success=None if recorded is None else bool(recorded),
    )


# -- LIBERO ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LiberoReplayReport:
    episode: int
    task: str  # "libero_90/0"
    init_state: int
    frames: int
    steps: int  # worker steps replayed (the recording's last step)
    held_steps: int  # steps before the first recorded frame, replayed as holds
    recorded_success: bool
    recorded_success_step: int  # the worker step of the first frame with next.success, -1
    success: bool  # the replay's
    success_step: int
    seconds: float
    exact_steps: int = 0  # steps replayed with the action the worker applied (not an estimate)

    def as_dict(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "setup": "libero",
            "task": self.task,
            "init_state": self.init_state,
            "frames": self.frames,
            "steps": self.steps,
            "held_steps": self.held_steps,
            "recorded_success": self.recorded_success,
            "recorded_success_step": self.recorded_success_step,
            "success": self.success,
            "success_step": self.success_step,
            "seconds": self.seconds,
            "exact_steps": self.exact_steps,
        }


def libero_step_actions(steps: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, int]:
    """The recorded per-frame actions as one action per worker step 1..steps[-1].

    Frame k saw the state after worker step steps[k] and recorded the action the worker's next
    step applies from it: step s gets the action of the newest frame with steps[k] < s. Steps
    before the first frame (the episode ran before the recording started) hold the pose with the
    first frame's gripper command. Returns (actions, held steps).
    """
    last = int(steps[-1])
    out = np.zeros((max(last, 0), 7))
    held = int(min(max(int(steps[0]), 0), last))
    out[:held, 6] = actions[0, 6]
    # For step s (1-based), the newest frame k with steps[k] <= s - 1.
    s = np.arange(1, last + 1)
    k = np.searchsorted(steps, s - 1, side="right") - 1
    valid = k >= 0
    out[valid] = actions[k[valid]]
    return out, held


def replay_libero_episode(
    root: Path, episode: int, *, task: str | None = None, timeout_s: float = 300.0
) -> LiberoReplayReport:
    """Step a recorded LIBERO episode's actions open-loop in a LIBERO worker, from the init
    state it started from, and report the replay's success next to the recorded one."""
    from robots import libero
    from robots.base import RobotUnavailable
    from robots.libero.driver import LiberoRobot
    from robots.libero.tasks import UnknownTask, resolve_task

    info, row = _open_episode(
        root,
        episode,
        ("action", "observation.libero.init_state", "observation.libero.step"),
        "not a LIBERO recording of this xrteach version (record again on --robot libero)",
    )
    try:
        table = _episode_rows(root, info, row, episode)
        actions = column_numpy(table, "action", (7,)).astype(np.float64)
        init = column_numpy(table, "observation.libero.init_state", (1,)).astype(np.int64)
        steps = column_numpy(table, "observation.libero.step", (1,)).astype(np.int64)
        applied = (
            column_numpy(table, "observation.libero.applied_action", (7,)).astype(np.float64)
            if "observation.libero.applied_action" in table.column_names
            else None
        )
        success = (
            column_numpy(table, "next.success", (1,)).astype(bool)
            if "next.success" in table.column_names
            else np.zeros(len(table), dtype=bool)
        )
    except (DatasetError, KeyError, ValueError, TypeError, pa.ArrowException) as exc:
        raise _unreadable(root, episode, exc) from exc
    if len(table) == 0 or not np.isfinite(actions).all():
        raise ReplayError(
            f"episode {episode} has no rows or non-finite actions: "
            f"`xrteach episodes check {root}` lists the problems"
        )
    if np.any(init != init[0]) or init[0] < 0 or np.any(np.diff(steps) < 0):
        raise ReplayError(
            f"episode {episode} spans several LIBERO episodes (a reset while recording) or has "
            "no init state: it cannot be replayed from one init state"
        )
    language = str(row["tasks"][0])
    try:
        libero_task = resolve_task(task or language)
    except UnknownTask as exc:
        raise ReplayError(
            f"the episode's task {language!r} is not a LIBERO task: pass --libero-task SUITE/INDEX"
            f" ({exc})"
        ) from exc
    step_actions, held = libero_step_actions(steps, actions)
    exact = 0
    if applied is not None and np.isfinite(applied).all():
        # A frame that saw step s recorded the action applied at s: where the recording caught
        # a step, replay exactly what the worker did (the sampled estimate fills the others).
        steps_flat = steps.reshape(-1)
        for k, s in enumerate(steps_flat):
            if 1 <= s <= len(step_actions) and (k == 0 or steps_flat[k - 1] != s):
                step_actions[s - 1] = applied[k]
                exact += 1
    rec_step = int(steps[int(np.argmax(success))]) if success.any() else -1
    robot: LiberoRobot | None = None
    try:
        robot = LiberoRobot(libero.SPEC, libero_task)  # launches the worker
        robot.start()
        result = robot.replay(int(init[0]), step_actions, timeout_s=timeout_s)
    except (RobotUnavailable, RuntimeError) as exc:
        raise ReplayError(f"the LIBERO worker failed: {exc}") from exc
    finally:
        if robot is not None:
            robot.stop()
    return LiberoReplayReport(
        episode=episode,
        task=libero_task.key,
        init_state=int(init[0]),
        frames=len(table),
        steps=len(step_actions),
        held_steps=held,
        recorded_success=bool(success.any()),
        recorded_success_step=rec_step,
        success=bool(result["success"]),
        success_step=int(result["success_step"]),
        seconds=float(result["seconds"]),
        exact_steps=exact,
    )
