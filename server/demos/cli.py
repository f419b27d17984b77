"""`xrteach demos`: the command line of the scripted demonstrators (server/demos/run.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from server.messages import SEED_MAX


def add_command(sub: Any) -> None:
    """Register `xrteach demos` on the CLI's subcommands."""
    p = sub.add_parser(
        "demos",
        help="record scripted, success-labelled demonstrations, one episode per seed",
        description="Start a server for --robot/--task, and per seed S … S+N−1 reset the scene "
        "to that seed's start and record one episode in which a scripted operator does the task "
        "with synthetic hands over the server's socket (the headset's path).",
    )
    p.add_argument("--robot", required=True, help="setup (`xrteach robots` lists them)")
    p.add_argument("--task", default="", help="the setup's task (default: its first)")
    p.add_argument(
        "--episodes", type=int, default=10, help="how many episodes, one per seed (default: 10)"
    )
    p.add_argument("--seed", type=int, default=0, help="the first seed (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="the dataset folder to record into")
    p.add_argument(
        "--cameras",
        default=None,
        help="sim cameras to record: 'all', 'none' or names (default: as `xrteach serve`)",
    )
    p.set_defaults(func=demos_cmd)


def demos_cmd(args: argparse.Namespace) -> int:
    from server.demos.live import ServerFailed
    from server.demos.run import UnknownDemonstrator, run_demos

    if args.episodes < 1:
        print("xrteach demos: --episodes must be at least 1", file=sys.stderr)
        return 2
    if not 0 <= args.seed <= SEED_MAX - args.episodes + 1:
        print(f"xrteach demos: --seed: seeds run from 0 to {SEED_MAX}", file=sys.stderr)
        return 2
    try:
        results = run_demos(
            args.robot,
            args.task,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            cameras=args.cameras,
        )
    except (UnknownDemonstrator, ServerFailed) as exc:
        print(f"xrteach demos: {exc}", file=sys.stderr)
        return 2
    return 0 if results else 1
