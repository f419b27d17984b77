"""`xrteach demos`: record one scripted, success-labelled episode per seed through a real server.

The server is an ordinary `xrteach serve` child on loopback (server/demos/live.py); per seed the
recording starts with that seed (the scene resets to its start), the task's demonstrator
(server/demos/tasks.py) drives the robot with synthetic hands over /ws, and the episode ends
kept: by itself shortly after the task's success, or stopped when the demonstrator is done or
stuck without one (then labelled unsuccessful).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from server.demos.live import LiveServer, ServerFailed, launch
from server.demos.moves import (
    DemoFailed,
    Server,
    call,
    rest_hands,
    start_operator,
    wait_for,
)
from server.demos.operator import HandStreamer
from server.demos.tasks import DEMONSTRATORS, Demonstrator

# The scripted operator's stream can stall on a loaded machine; the stale-input pause then
# measures the machine, not the demonstration (tests/setup_helpers.py SCRIPTED).
STALE_AFTER_MS = 3000
COMMIT_TIMEOUT_S = 20.0


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    success: bool
    seconds: float
    episode: int | None  # its index in the dataset (None: nothing was kept)
    note: str = ""  # why it failed, when the demonstrator said


class UnknownDemonstrator(ValueError):
    def __str__(self) -> str:
        return (
            f"no scripted demonstrator for {self.args[0]!r}; there is one for: "
            f"{', '.join(DEMONSTRATORS)}"
        )


def demonstrator_for(task_name: str) -> Demonstrator:
    try:
        return DEMONSTRATORS[task_name]
    except KeyError:
        raise UnknownDemonstrator(task_name) from None


@contextmanager
def demo_server(
    robot: str, task: str, out: Path, *, seed: int, cameras: str | None = None
) -> Iterator[LiveServer]:
    """An `xrteach serve` recording into `out`, its log beside it (`out`.server.log)."""
    args = ["--robot", robot, "--task", task, "--dataset", str(out), "--seed", str(seed)]
    args += ["--stale-after-ms", str(STALE_AFTER_MS)]
    if cameras is not None:
        args += ["--cameras", cameras]
    server = launch(args, log_path=out.with_name(out.name + ".server.log"))
    try:
        yield server
    finally:
        server.stop()


def record_episode(
    server: Server, streamer: HandStreamer, demo: Demonstrator, seed: int
) -> EpisodeResult:
    """One episode from `seed`'s start: recorded, the demonstrator run, kept and labelled."""
    t0 = time.monotonic()
    call(server, "/api/teleop/pause")
    rest_hands(streamer)
    time.sleep(0.2)  # the resting hands arrive while paused: nothing moves
    language = server.status()["robot"]["task"]["language"]
    before = len(server.get("/api/episodes").json()["episodes"])
    call(server, "/api/recording/start", {"task": language, "seed": seed})
    note = ""
    try:
        demo.run(server, streamer)
        wait_for(lambda: bool(server.status()["robot"]["task"]["success"]), demo.settle_s)
    except DemoFailed as exc:
        note = str(exc).splitlines()[0][:200]
    if server.status()["recording"]["active"]:  # no success ended it: keep it, unsuccessful
        wait_for(lambda: not server.status()["recording"]["active"], 1.0)  # ending by itself?
        if server.status()["recording"]["active"]:
            server.post("/api/recording/stop", {"keep": True})
    call(server, "/api/teleop/pause")
    committed = wait_for(
        lambda: len(server.get("/api/episodes").json()["episodes"]) > before, COMMIT_TIMEOUT_S
    )
    episodes = server.get("/api/episodes").json()["episodes"]
    if not committed:
        return EpisodeResult(seed, False, time.monotonic() - t0, None, note or "nothing kept")
    last = episodes[-1]
    return EpisodeResult(
        seed, bool(last["success"]), time.monotonic() - t0, int(last["index"]), note
    )


class Bar:
    """A progress bar on stderr's last line (a terminal only), redrawn under each printed line."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.ok = total, 0, 0
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()

    def draw(self) -> None:
        if self.enabled:
            filled = int(30 * self.done / max(1, self.total))
            self.stream.write(
                f"\r[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} episodes, "
                f"{self.ok} succeeded"
            )
            self.stream.flush()

    def clear(self) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * 72 + "\r")
            self.stream.flush()


def run_demos(
    robot: str,
    task: str,
    *,
    episodes: int,
    seed: int,
    out: Path,
    cameras: str | None = None,
    stream: TextIO | None = None,
) -> list[EpisodeResult]:
    """Record `episodes` scripted episodes from seeds `seed` … `seed + episodes − 1` into `out`,
    printing one line per episode (seed, success, seconds) and a summary."""
    print_to = stream or sys.stdout
    with demo_server(robot, task, out, seed=seed, cameras=cameras) as server:
        task_name = server.status()["robot"]["task"]["name"]
        demo = demonstrator_for(task_name)
        streamer = start_operator(server, left=demo.left_hand)
        bar = Bar(episodes)
        results: list[EpisodeResult] = []
        try:
            print(f"{task_name}: {episodes} episodes from seed {seed} into {out}", file=print_to)
            bar.draw()
            for s in range(seed, seed + episodes):
                try:
                    result = record_episode(server, streamer, demo, s)
                except OSError as exc:  # a call that timed out: this episode is lost, go on
                    if server.process.poll() is not None:
                        raise ServerFailed(f"the server exited:\n{server.log()[-3000:]}") from exc
                    server.post("/api/recording/stop", {"keep": False})
                    result = EpisodeResult(s, False, 0.0, None, f"server call failed: {exc}")
                results.append(result)
                bar.clear()
                line = (
                    f"seed {result.seed:6d}  {'success' if result.success else 'FAILED '}  "
                    f"{result.seconds:6.1f} s"
                )
                if result.episode is not None:
                    line += f"  episode {result.episode}"
                if result.note:
                    line += f"  ({result.note})"
                print(line, file=print_to, flush=True)
                bar.done += 1
                bar.ok += result.success
                bar.draw()
        finally:
            bar.clear()
            streamer.stop()
    ok = sum(r.success for r in results)
    print(
        f"{ok}/{len(results)} succeeded ({100.0 * ok / max(1, len(results)):.0f} %); "
        f"dataset {out} (`xrteach episodes check {out}`)",
        file=print_to,
    )
    return results
