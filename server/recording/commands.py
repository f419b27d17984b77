"""`xrteach episodes list|check DIR`, `xrteach episodes export SRC DST --as LAYOUT` and
`xrteach replay DIR --episode N [--robot SETUP]`."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.text import printable

_YES_NO = {True: "yes", False: "no", None: "-"}  # a success flag in a terminal line


def add_commands(
    sub: Any, needs_command: Callable[[argparse.ArgumentParser], Callable[..., int]]
) -> None:
    """Register the subcommands on the `xrteach` parser's subparsers; `needs_command` makes
    what `xrteach episodes` alone does (server/cli.py)."""
    p_eps = sub.add_parser("episodes", help="list, check or export the episodes of a dataset")
    p_eps.set_defaults(func=needs_command(p_eps))
    eps_sub = p_eps.add_subparsers(title="commands", metavar="COMMAND")
    p_list = eps_sub.add_parser("list", help="one line per episode: index, length, task")
    p_list.add_argument("dataset", type=Path, help="dataset folder (e.g. data/panda)")
    p_list.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p_list.set_defaults(func=episodes_list)
    p_check = eps_sub.add_parser(
        "check", help="self-check: schema, indices, ranges, video frame counts and pts"
    )
    p_check.add_argument("dataset", type=Path, help="dataset folder (e.g. data/panda)")
    p_check.set_defaults(func=episodes_check)
    p_export = eps_sub.add_parser(
        "export",
        help="write a new dataset laid out like a public one, so LeRobot merges the two",
        description=(
            "Write DST, a new LeRobot v3 dataset with a public dataset's schema, from the "
            "xrteach LIBERO dataset SRC (unchanged): the public features only, its fps label "
            "and robot_type, every recorded frame (docs/libero.md)."
        ),
    )
    p_export.add_argument("src", type=Path, metavar="SRC", help="xrteach LIBERO dataset folder")
    p_export.add_argument("dst", type=Path, metavar="DST", help="new folder (must not exist)")
    p_export.add_argument(
        "--as",
        dest="layout",
        required=True,
        metavar="LAYOUT",
        help="the public dataset to match: HuggingFaceVLA/libero",
    )
    p_export.add_argument("--json", action="store_true", help="print the report as JSON")
    p_export.set_defaults(func=episodes_export)
    p_replay = sub.add_parser(
        "replay",
        help="replay an episode in the sim and report the tracking error",
        description="Replay an episode's actions in the sim and report the tracking error.",
    )
    p_replay.add_argument("dataset", type=Path, help="dataset folder (e.g. data/panda)")
    p_replay.add_argument("--episode", type=int, required=True, help="episode index")
    p_replay.add_argument(
        "--robot", default=None, help="robot setup to replay on (default: the dataset's)"
    )
    p_replay.add_argument(
        "--libero-task",
        default=None,
        help="LIBERO episodes: the task (SUITE/INDEX) when the episode's task is not its language",
    )
    p_replay.add_argument(
        "--seed",
        type=int,
        default=None,
        help="our scenes: replay from this seed's start (default: the episode's own seed); "
        "another seed is the open-loop baseline",
    )
    p_replay.add_argument("--json", action="store_true", help="print the report as JSON")
    p_replay.set_defaults(func=replay)


def _missing(dataset: Path) -> bool:
    if (
        not (dataset / "meta" / "info.json").exists()
        and not (dataset / "meta" / "info.json").is_symlink()
    ):
        print(f"xrteach: {dataset} is not a dataset (no meta/info.json)", file=sys.stderr)
        return True
    return False


def _print(args: argparse.Namespace, report: Any, text: Callable[[], str]) -> None:
    """A command's report: JSON with `--json`, else the line(s) `text()` makes for a terminal."""
    print(json.dumps(report, indent=2) if args.json else text())


def episodes_list(args: argparse.Namespace) -> int:
    from server.recording.check import list_episodes
    from server.recording.files import DatasetError

    if _missing(args.dataset):
        return 2
    try:
        episodes = list_episodes(args.dataset)
    except DatasetError as exc:
        print(f"xrteach: {printable(exc)}", file=sys.stderr)
        return 2

    def table() -> str:
        lines = [f"{'index':>5}  {'frames':>6}  {'seconds':>7}  success  cameras  task"]
        for e in episodes:
            cams = ",".join(e["cameras"]) or "-"
            task = printable(e["task"])  # a crafted dataset's task cannot drive the terminal
            lines.append(
                f"{e['index']:>5}  {e['length']:>6}  {e['duration_s']:>7.2f}  "
                f"{_YES_NO[e['success']]:>7}  {printable(cams)}  {task}"
            )
        total = sum(e["length"] for e in episodes)
        lines.append(f"{len(episodes)} episode(s), {total} frames")
        return "\n".join(lines)

    _print(args, episodes, table)
    return 0


def episodes_check(args: argparse.Namespace) -> int:
    from server.recording.check import check_dataset

    problems = check_dataset(args.dataset, progress=True)
    if problems:
        for p in problems:
            print(f"FAIL {printable(p)}")
        print(f"{printable(args.dataset)}: {len(problems)} problem(s)")
        return 1
    print(f"{args.dataset}: OK")
    return 0


def episodes_export(args: argparse.Namespace) -> int:
    from server.recording.export import ExportError, export_dataset

    try:
        report = export_dataset(args.src, args.dst, layout=args.layout, progress=True)
    except ExportError as exc:
        print(f"xrteach: {printable(exc)}", file=sys.stderr)
        return 2
    d = report.as_dict()
    ok = ", ".join(_YES_NO[s] for s in d["success"])
    _print(
        args,
        d,
        lambda: (
            f"{printable(d['dst'])}: {d['episodes']} episode(s), {d['frames']} frames as "
            f"{d['as']} (every {d['fps_source']} Hz frame kept, labelled fps {d['fps_label']} "
            f"as theirs); success {ok}; {d['seconds']:.1f} s"
        ),
    )
    return 0


def replay(args: argparse.Namespace) -> int:
    from robots.registry import UnknownSetup
    from server.recording.check import load_info
    from server.recording.files import DatasetError
    from server.recording.replay import ReplayError, replay_episode, replay_libero_episode

    if _missing(args.dataset):
        return 2
    try:
        robot_type = args.robot or load_info(args.dataset).get("robot_type")
        if robot_type == "libero":  # in a LIBERO worker, from the episode's init state
            libero = replay_libero_episode(args.dataset, args.episode, task=args.libero_task)
            d = libero.as_dict()
            _print(
                args,
                d,
                lambda: (
                    f"episode {d['episode']} on libero {d['task']} (init state "
                    f"{d['init_state']}): {d['steps']} steps ({d['held_steps']} held before the "
                    f"recording); recorded success {d['recorded_success']} at step "
                    f"{d['recorded_success_step']}, replayed success {d['success']} at step "
                    f"{d['success_step']} ({d['seconds']:.1f} s)"
                ),
            )
            return 0 if d["success"] == d["recorded_success"] else 1
        report = replay_episode(
            args.dataset, args.episode, setup=args.robot, seed=args.seed, progress=True
        )
    except (ReplayError, UnknownSetup, DatasetError) as exc:
        print(f"xrteach: {printable(exc)}", file=sys.stderr)
        return 2
    d = report.as_dict()
    _print(
        args,
        d,
        lambda: (
            f"episode {d['episode']} on {d['setup']}: {d['frames']} frames; end effector error "
            f"max {d['ee_error_max_mm']:.2f} mm, mean {d['ee_error_mean_mm']:.2f} mm; joint error "
            f"max {d['joint_error_max_rad']:.4f} rad, rms {d['joint_error_rms_rad']:.4f} rad"
            + (
                ""
                if d["success"] is None
                else f"; from seed {d['seed']}: success {d['success']} "
                f"(recorded: {d['recorded_success']})"
            )
        ),
    )
    return 0
