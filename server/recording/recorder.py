"""The recorder service: start/stop episodes (REST, socket, dashboard) and thread `recorder`.

The thread samples the newest robot state, command, hand frame and camera frames on a fixed
1/fps grid and streams them to disk. It only reads latest-value slots, so it can never slow the
control loop; when it falls behind, the grid slots it missed are filled with the next sample
and counted as dropped (so `timestamp = frame_index / fps` stays true to time).
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from robots.base import RobotInfo
from robots.libero.dataset import libero_sample
from robots.spec import RobotSpec
from server.cameras.base import Camera
from server.control import ReceivedFrame, SnapshotSource
from server.inputs import SOURCES, controller_section
from server.messages import MAX_TASK_BYTES
from server.recording.dataset import CommittedEpisode, Dataset, DatasetMismatch
from server.recording.episode import EpisodeWriter
from server.recording.features import (
    CONTROLLER_NAMES,
    ENVIRONMENT_KEY,
    TELEOP_STATES,
    VideoOptions,
    build_features,
    camera_image,
    camera_key,
    environment_state,
)
from server.session import SessionControls, SessionError
from server.slots import LatestSlot
from server.text import TextError, client_text, printable
from server.worker import OBSERVER_NICE, Worker

log = logging.getLogger(__name__)

SUCCESS_TAIL_NS = 500_000_000  # recorded after the task's success check first passes
# An episode's first sample waits (at most this long) for a fresh frame of every camera: a sim
# camera renders only when read (server/cameras/sim.py), so its first frame comes a render
# later, and a black or long-stale first image would open the episode. Fresh: captured at most
# FRESH_FRAME_NS before the start, as a live camera's newest frame is (no wait for those).
FIRST_FRAMES_TIMEOUT_S = 3.0
FRESH_FRAME_NS = 100_000_000


class RecordingError(SessionError):
    """A recording request that cannot be done (handled like every SessionError: JSON error)."""


def _wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


class Recorder:
    """One per server. Public methods are thread-safe; the sampling runs in thread `recorder`."""

    def __init__(
        self,
        *,
        root: Path,
        robot: RobotInfo,
        control: SnapshotSource,
        session: SessionControls,
        frames: LatestSlot[ReceivedFrame],
        cameras: dict[str, Camera],
        fps: int = 30,
        video: VideoOptions | None = None,
    ) -> None:
        self.root = root
        self.robot = robot
        self.spec: RobotSpec = robot.spec
        self.control = control
        self.session = session
        self.frames = frames
        self.cameras = cameras
        self.fps = fps
        self.video = video or VideoOptions()
        self.dataset: Dataset | None = None
        self.objects: tuple[str, ...] = ()  # the task's, in `observation.environment_state`
        self._lock = threading.Lock()  # start/stop transitions
        self._writer: EpisodeWriter | None = None
        self._worker: Worker | None = None  # thread `recorder`, one per episode
        self._started_ns = 0
        self.dropped = 0
        self.ended_on_success = 0  # episodes ended (kept) by their task's success
        self.error: str | None = None
        self.last_episode: CommittedEpisode | None = None
        # Measurements of the current/last episode's thread (benchmarks and logs read them).
        self.tick_cost_ns: list[int] = []  # work per tick [ns], bounded
        self.tick_late_ns: list[int] = []  # wake-up lateness per tick [ns], bounded
        self.thread_cpu_s = 0.0
        self.thread_wall_s = 0.0
        self.first_frames_ms = 0.0  # the start's wait for every camera's first frame [ms]

    # -- lifecycle ------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the dataset folder (if it exists) and recover any episode cut by a crash."""
        shapes = {name: (cam.height, cam.width) for name, cam in self.cameras.items()}
        self.objects = self._task_objects()
        features = build_features(self.spec, shapes, self.fps, self.video, objects=self.objects)
        self.dataset = Dataset(
            self.root, features=features, fps=self.fps, robot_type=self.spec.setup, video=self.video
        )
        if not self.root.exists():
            return
        try:
            lines = self.dataset.open()
        except Exception as exc:  # a file the checks did not foresee: never stop the server
            log.exception("opening the dataset %s failed", self.root)
            self.dataset.mismatch = (
                f"dataset {self.root} cannot be used ({type(exc).__name__}: {exc}): "
                f"`xrteach episodes check {self.root}` lists the problems, "
                "or record into another folder (--dataset DIR)"
            )
            lines = []
        for line in lines:
            log.warning("dataset %s: %s", self.root, printable(line))
        if self.dataset.mismatch:
            log.error("%s", printable(self.dataset.mismatch))

    def _task_objects(self) -> tuple[str, ...]:
        """The task's objects as the robot reports them (their order: the environment state's),
        read once the robot runs; none for a setup without a task."""
        if not self.spec.task_success:
            return ()
        task = self.control.snapshot().state.task
        return () if task is None else tuple(task.objects)

    def close(self) -> None:
        """Server shutdown: an episode being recorded is kept."""
        if self.active:
            try:
                self.stop(keep=True)
            except RecordingError as exc:
                log.error("could not commit the episode at shutdown: %s", exc.message)

    # -- the service ------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self._writer is not None

    def check_idle(self) -> None:
        """Raises `already_recording` while an episode is being recorded."""
        writer = self._writer
        if writer is not None:
            raise RecordingError(
                "already_recording",
                f"episode {writer.episode_index} is being recorded; stop it first",
            )

    def start(self, task: str, *, seed: int | None = None) -> dict[str, Any]:
        """Record an episode of `task`; `seed`: the start the scene was just reset to (else the
        episode's seed is the one the status reports now)."""
        try:  # the rule of every door (REST and the socket check it first, with these words)
            task = client_text(task, "task", max_bytes=MAX_TASK_BYTES).strip()
        except TextError as exc:
            raise RecordingError("bad_task", exc.message, 422) from None
        with self._lock:
            if self._writer is not None:
                raise RecordingError(
                    "already_recording",
                    f"episode {self._writer.episode_index} is being recorded; stop it first",
                )
            assert self.dataset is not None, "Recorder.open() was not called"
            if self.dataset.mismatch:
                raise RecordingError("dataset_mismatch", self.dataset.mismatch)
            if seed is None and self.spec.task_success:
                now = self.control.snapshot().state.task
                seed = None if now is None else now.seed
            try:
                self.root.mkdir(parents=True, exist_ok=True)
                writer = self.dataset.begin(task, seed=seed)
            except DatasetMismatch as exc:
                raise RecordingError("dataset_mismatch", str(exc)) from exc
            except OSError as exc:
                raise RecordingError(
                    "dataset_unwritable",
                    f"cannot write the dataset folder {self.root}: {exc.strerror or exc}; "
                    "choose a writable folder with --dataset",
                    507 if getattr(exc, "errno", None) == 28 else 409,
                ) from exc
            self.error = None
            self.dropped = 0
            self.tick_cost_ns = []
            self.tick_late_ns = []
            self.thread_cpu_s = 0.0
            self.first_frames_ms = 0.0
            self._writer = writer
            self._started_ns = time.monotonic_ns()
            self._worker = Worker(
                "recorder", functools.partial(self._run, writer), join_timeout_s=10.0
            )
            self._worker.start()
            log.info("recording episode %d: %s", writer.episode_index, printable(task))
            return self.summary()

    def stop(self, keep: bool = True) -> dict[str, Any]:
        with self._lock:
            writer = self._writer
            if writer is None:
                self._worker = None
                raise RecordingError(
                    "not_recording",
                    "nothing is being recorded"
                    + (f" (last error: {self.error})" if self.error else ""),
                )
            if self._worker is not None:
                self._worker.stop()
                self._worker = None
            self._writer = None
            frames = writer.frames
            if not writer.folder.exists():  # the thread hit an error and discarded it
                raise RecordingError("recording_failed", self.error or "the recording failed", 500)
            if not keep:
                writer.discard()
                log.info("episode %d discarded (%d frames)", writer.episode_index, frames)
                return {"kept": False, "episode": None, "frames": frames, "dropped": self.dropped}
            assert self.dataset is not None
            t0 = time.perf_counter()
            try:
                committed = self.dataset.commit(writer)
            except Exception as exc:
                log.exception("committing episode %d failed", writer.episode_index)
                raise RecordingError("commit_failed", self._set_aside(writer, exc), 500) from exc
            commit_s = time.perf_counter() - t0
            if committed is None:
                return {"kept": False, "episode": None, "frames": 0, "dropped": self.dropped}
            self.last_episode = committed
            log.info(
                "episode %d saved: %d frames (%.2f s), %d dropped, commit %.3f s; "
                "its cameras' first frames came %.0f ms after the start",
                committed.index,
                committed.length,
                committed.duration_s,
                self.dropped,
                commit_s,
                self.first_frames_ms,
            )
            return {
                "kept": True,
                "episode": committed.as_dict(),
                "frames": committed.length,
                "dropped": self.dropped,
                "commit_s": round(commit_s, 4),
            }

    def _set_aside(self, writer: EpisodeWriter, exc: Exception) -> str:
        """A commit failed (and was undone): keep what was recorded out of the dataset, in
        `.orphans/`; the error says where (docs/recording.md, "When a commit fails")."""
        assert self.dataset is not None
        what = f"could not save episode {writer.episode_index}: {exc}"
        try:
            aside = self.dataset.set_aside(writer.folder, what)
        except OSError as err:  # nowhere to put it: it goes, and the error says so
            log.error("could not set episode %d aside: %s", writer.episode_index, err)
            writer.discard()
            self.error = f"{what}; it could not be set aside ({err.strerror or err}): it is lost"
            return self.error
        where = aside.relative_to(self.root)
        self.error = (
            f"{what}; what was recorded is kept in {where} inside the dataset folder (not part "
            f"of the dataset: `xrteach episodes check {self.root}` lists it; see "
            "docs/recording.md)"
        )
        log.error("episode %d set aside in %s", writer.episode_index, aside)
        return self.error

    def summary(self) -> dict[str, Any]:
        """Cheap: safe to call from the event loop at any rate."""
        writer = self._writer
        out: dict[str, Any] = {
            "active": writer is not None,
            "episode_index": writer.episode_index if writer is not None else None,
            "frames": writer.frames if writer is not None else 0,
        }
        if writer is not None:
            out["task"] = writer.task
            out["duration_s"] = round(writer.frames / self.fps, 3)
        else:
            out["task"] = None
            out["duration_s"] = 0.0
        out["dropped"] = self.dropped
        out["error"] = self.error
        return out

    def detail(self) -> dict[str, Any]:
        out = self.summary()
        ds = self.dataset
        out.update(
            {
                "dataset": str(self.root),
                "fps": self.fps,
                "cameras": list(self.cameras),
                "episodes": ds.total_episodes if ds is not None else 0,
                "total_frames": ds.total_frames if ds is not None else 0,
                "dataset_error": ds.mismatch if ds is not None else None,
            }
        )
        return out

    def episodes(self) -> list[dict[str, Any]]:
        return [e.as_dict() for e in self.dataset.episodes()] if self.dataset else []

    def episode(self, index: int) -> dict[str, Any]:
        row = self.dataset.episode_row(index) if self.dataset else None
        if row is None:
            n = self.dataset.total_episodes if self.dataset else 0
            have = f"episodes 0..{n - 1}" if n else "no episodes yet"
            raise RecordingError("not_found", f"no episode {index}; the dataset has {have}", 404)
        assert self.dataset is not None
        ep = next(e for e in self.dataset.episodes() if e.index == index)
        out = ep.as_dict()
        out["dataset_from_index"] = int(row["dataset_from_index"])
        out["dataset_to_index"] = int(row["dataset_to_index"])
        out["files"] = {
            "data": f"data/chunk-{row['data/chunk_index']:03d}/file-{row['data/file_index']:03d}.parquet",
            **{
                key: f"videos/{key}/chunk-{row[f'videos/{key}/chunk_index']:03d}/"
                f"file-{row[f'videos/{key}/file_index']:03d}.mp4"
                for key in (camera_key(c, self.spec.dataset_layout) for c in ep.cameras)
            },
        }
        return out

    # -- thread `recorder` ----------------------------------------------------------------------
    def _sample(self, now_ns: int, to_unix: float) -> tuple[dict[str, Any], dict[str, Any]]:
        spec = self.spec
        snap = self.control.snapshot()
        state = snap.state
        grippers = [state.grippers.get(g, 0.0) for g in spec.gripper_names]
        obs_state = np.concatenate([state.q, grippers])
        cmd = snap.command
        if spec.dataset_layout == "libero":  # LeRobot's LIBERO layout (8-D state, OSC action)
            obs_state, action = libero_sample(state, cmd)
        elif cmd is None:
            action = obs_state  # never commanded: the robot holds where it is
        else:
            parts: list[Any] = []
            for arm in spec.arms:
                q = cmd.arm_q.get(arm.name)
                offset = spec.joint_names.index(arm.joint_names[0])
                parts.append(
                    q if q is not None else state.q[offset : offset + len(arm.joint_names)]
                )
            for hand in spec.hands:  # dexterous hands, after the arms
                offset = spec.joint_names.index(hand.joint_names[0])
                q = cmd.hand_q.get(hand.name)
                parts.append(
                    q if q is not None else state.q[offset : offset + len(hand.joint_names)]
                )
            parts.append(
                [cmd.grippers.get(g, state.grippers.get(g, 0.0)) for g in spec.gripper_names]
            )
            action = np.concatenate(parts)
        ee_pose = []
        ee_target = []
        targets = snap.targets
        for arm in spec.arms:
            ee = state.end_effectors[arm.name]
            pose = np.concatenate([ee.position, ee.wxyz])
            ee_pose.append(pose)
            target = targets.get(arm.name)
            if target is None:
                ee_target.append(pose)
            else:
                p, R = target
                ee_target.append(np.concatenate([p, _wxyz_from_matrix(R)]))
        received, _ = self.frames.get()
        values: dict[str, Any] = {
            "observation.state": obs_state,
            "action": action,
            "observation.ee_pose": np.concatenate(ee_pose),
            "observation.ee_target": np.concatenate(ee_target),
            "observation.teleop.state": TELEOP_STATES.index(self.session.state.value),
            "observation.teleop.scale": self.session.scale,
            "observation.capture_time": to_unix + state.t_ns / 1e9,
            "observation.robot_time": state.robot_time_s,
            "observation.velocity": (state.dq if len(state.dq) == spec.dof else np.zeros(spec.dof)),
            "observation.command_time": to_unix + cmd.t_ns / 1e9
            if cmd is not None and cmd.t_ns
            else 0.0,
        }
        if spec.task_success:
            values["next.success"] = state.task is not None and state.task.success
        if self.objects:
            values[ENVIRONMENT_KEY] = environment_state(state.task, self.objects)
        if spec.dataset_layout == "libero":
            values["observation.libero.init_state"] = state.task.init_state if state.task else -1
            values["observation.libero.step"] = state.task.step if state.task else -1
            applied = state.task.applied_action if state.task else None
            values["observation.libero.applied_action"] = (
                applied if applied is not None and len(applied) == 7 else np.zeros(7)
            )
        fresh = received is not None and now_ns - received.t_recv_ns <= self.session.stale_after_ns
        if received is not None and fresh:
            frame = received.frame
            values["observation.hand.left"] = frame.left_hand if frame.left_valid else 0.0
            values["observation.hand.right"] = frame.right_hand if frame.right_valid else 0.0
            values["observation.head"] = frame.head if frame.head_valid else 0.0
            values["observation.input_valid"] = (
                float(frame.left_valid),
                float(frame.right_valid),
                float(frame.head_valid),
            )
            values["observation.hand.capture_time"] = to_unix + received.t_recv_ns / 1e9
            for side in ("left", "right"):
                section = controller_section(frame, side)
                key = f"observation.controller.{side}"
                values[key] = section[: len(CONTROLLER_NAMES)] if section is not None else 0.0
            values["observation.controller_valid"] = (
                float(controller_section(frame, "left") is not None),
                float(controller_section(frame, "right") is not None),
            )
        else:
            values["observation.hand.left"] = 0.0
            values["observation.hand.right"] = 0.0
            values["observation.head"] = 0.0
            values["observation.input_valid"] = 0.0
            values["observation.hand.capture_time"] = 0.0
            values["observation.controller.left"] = 0.0
            values["observation.controller.right"] = 0.0
            values["observation.controller_valid"] = 0.0
        # Which input drove each side (0 none, 1 hand, 2 controller) and whether it was clutched.
        inputs = snap.inputs
        values["observation.input_source"] = [
            SOURCES.index(inputs[s].source or "none") if s in inputs else 0
            for s in ("left", "right")
        ]
        values["observation.input_clutch"] = [
            float(inputs[s].clutched) if s in inputs else 0.0 for s in ("left", "right")
        ]
        images = {}
        for name, cam in self.cameras.items():
            frame_c = cam.latest()
            if frame_c is None:
                images[camera_key(name, self.spec.dataset_layout)] = np.zeros(
                    (cam.height, cam.width, 3), np.uint8
                )
                values[f"observation.camera_time.{name}"] = 0.0
            else:
                images[camera_key(name, self.spec.dataset_layout)] = camera_image(
                    frame_c.rgb, self.spec.dataset_layout
                )
                values[f"observation.camera_time.{name}"] = to_unix + frame_c.t_capture_ns / 1e9
        return values, images

    def _await_first_frames(self, stop: threading.Event) -> None:
        """Until every camera has a fresh frame (reading each marks it wanted), or
        FIRST_FRAMES_TIMEOUT_S; a camera still without one is named in the log and
        records what it has (black before its first frame, `camera_time` 0). A camera that
        reports a failure is not waited for: a lost USB camera costs no second of the take."""
        since = self._started_ns - FRESH_FRAME_NS
        deadline = time.monotonic() + FIRST_FRAMES_TIMEOUT_S
        waiting = set(self.cameras)
        while waiting and not stop.is_set():
            for name in list(waiting):
                cam = self.cameras[name]
                frame = cam.latest()
                if (frame is not None and frame.t_capture_ns >= since) or cam.stats.error:
                    waiting.discard(name)  # a failed camera is not waited for (its status says)
            if not waiting or time.monotonic() > deadline:
                break
            stop.wait(0.01)
        self.first_frames_ms = (time.monotonic_ns() - self._started_ns) / 1e6
        if waiting:
            log.warning(
                "recording: no frame from camera(s) %s within %.0f s of the start; the episode "
                "begins without them (see the status's video.cameras for why)",
                ", ".join(sorted(waiting)),
                FIRST_FRAMES_TIMEOUT_S,
            )

    def _run(self, writer: EpisodeWriter, stop: threading.Event) -> None:
        """Thread `recorder`: sample on the grid and hand the samples to `recorder-writer`.

        Sampling only takes references to the newest values (< 1 ms), so GIL contention or a
        slow disk never moves a sample off its grid slot; encoding and disk writes happen
        behind a bounded queue (1 s of samples).
        """
        period_ns = 1_000_000_000 // self.fps
        to_unix = time.time() - time.monotonic_ns() / 1e9  # monotonic → Unix seconds
        samples: queue.Queue[tuple[int, dict[str, Any], dict[str, Any]] | None] = queue.Queue(
            maxsize=self.fps
        )
        failure: list[BaseException] = []
        # Ends on the None that ends `samples`, not on a stop event; joined however long it takes.
        writer_thread = Worker(
            "recorder-writer",
            lambda _stop: self._write(writer, samples, failure),
            join_timeout_s=None,
            nice=OBSERVER_NICE,  # encoding and disk: after the event loop and the sampler
        )
        cpu0 = time.thread_time()
        writer_thread.start()
        self._await_first_frames(stop)
        t0 = time.monotonic_ns()
        k = 0
        unsolved_seen = False  # success must happen during this episode to end it
        solved_ns = 0
        try:
            while not failure:
                target = t0 + k * period_ns
                delay = (target - time.monotonic_ns()) / 1e9
                if delay > 0 and stop.wait(delay):
                    break
                if stop.is_set():
                    break
                now = time.monotonic_ns()
                values, images = self._sample(now, to_unix)
                if "next.success" in values:
                    if not values["next.success"]:
                        unsolved_seen, solved_ns = True, 0
                    elif unsolved_seen and not solved_ns:
                        solved_ns = now
                    elif solved_ns and now - solved_ns >= SUCCESS_TAIL_NS:
                        self._end_on_success(writer, stop)
                due = (now - t0) // period_ns + 1  # grid slots up to now
                n = max(1, due - k)
                while not failure:
                    try:
                        samples.put((n, values, images), timeout=0.5)
                        break
                    except queue.Full:  # the writer is behind by a second: wait for it
                        continue
                k += n
                self.dropped += n - 1
                if len(self.tick_late_ns) < 100_000:
                    self.tick_late_ns.append(now - target)
        except Exception as exc:  # a bug in sampling must not leave the writer waiting
            failure.append(exc)
        finally:
            samples.put(None)
            writer_thread.join()
            self.thread_cpu_s += time.thread_time() - cpu0
            self.thread_wall_s = (time.monotonic_ns() - t0) / 1e9
        if failure:  # disk full, unwritable folder, encoder failure …
            cause = failure[0]
            self.error = f"recording stopped: {cause}"
            log.error(
                "recording of episode %d stopped by an error: %s",
                writer.episode_index,
                cause,
                exc_info=cause,
            )
            writer.discard()
            if self._writer is writer:  # no lock: stop() may hold it while joining this thread
                self._writer = None

    def _end_on_success(self, writer: EpisodeWriter, stop: threading.Event) -> None:
        """The task succeeded (and a short tail is recorded): keep the episode, from a helper
        thread, since `stop()` joins this one."""
        self.ended_on_success += 1
        log.info("episode %d: the task succeeded; ending it (kept)", writer.episode_index)

        def end() -> None:
            try:
                self.stop(keep=True)
            except RecordingError as exc:  # the operator stopped it in the same instant
                log.info("ending the succeeded episode: %s", exc.message)

        stop.set()
        Worker("recorder-success", lambda _stop: end()).start()

    def _write(
        self,
        writer: EpisodeWriter,
        samples: queue.Queue[tuple[int, dict[str, Any], dict[str, Any]] | None],
        failure: list[BaseException],
    ) -> None:
        """Thread `recorder-writer`: encode and stream samples to the staging folder."""
        cpu0 = time.thread_time()
        while True:
            item = samples.get()
            if item is None:
                break
            if failure:
                continue  # keep draining so the sampler never blocks
            n, values, images = item
            t = time.monotonic_ns()
            try:
                for _ in range(n):
                    writer.add(values, images)
            except Exception as exc:
                failure.append(exc)
                continue
            if len(self.tick_cost_ns) < 100_000:
                self.tick_cost_ns.append(time.monotonic_ns() - t)
        self.thread_cpu_s += time.thread_time() - cpu0
