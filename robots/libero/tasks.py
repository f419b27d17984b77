"""The LIBERO task catalog: the five standard suites, read from tasks.json (no LIBERO import).

tasks.json is written by the worker (`python robots/libero/worker.py --list PATH` in
`.venv-libero`); tests/test_libero.py checks it against the installed benchmark.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

CATALOG_PATH = Path(__file__).with_name("tasks.json")
# The paper's three LIBERO tasks (Open Teach ran libero_90), in the paper's order.
PAPER_TASKS = ("libero_90/0", "libero_90/20", "libero_90/46")
DEFAULT_TASK = "libero_90/20"  # "turn on the stove"


@dataclass(frozen=True)
class LiberoTask:
    suite: str
    index: int
    name: str  # the BDDL problem's name
    language: str  # the instruction, the dataset's `task`

    @property
    def key(self) -> str:
        return f"{self.suite}/{self.index}"

    @property
    def paper(self) -> bool:
        return self.key in PAPER_TASKS


class UnknownTask(ValueError):
    pass


@cache
def catalog() -> dict[str, tuple[LiberoTask, ...]]:
    raw = json.loads(CATALOG_PATH.read_text(encoding="utf-8"))
    return {
        suite: tuple(LiberoTask(suite, i, t["name"], t["language"]) for i, t in enumerate(tasks))
        for suite, tasks in raw.items()
    }


def resolve_task(text: str) -> LiberoTask:
    """`SUITE/INDEX` (libero_90/20) or a task's language ("turn on the stove").

    A language shared by several tasks picks the paper's task if it is one of them, else the
    first in suite order (spatial, object, goal, 90, 10).
    """
    tasks = catalog()
    text = text.strip()
    suite, sep, index = text.partition("/")
    if sep:
        if suite not in tasks:
            raise UnknownTask(
                f"--task: no suite {suite!r}; suites: {', '.join(tasks)} (see `xrteach robots`)"
            )
        if not index.isdigit() or int(index) >= len(tasks[suite]):
            raise UnknownTask(f"--task: {suite} has tasks 0…{len(tasks[suite]) - 1}, not {index!r}")
        return tasks[suite][int(index)]
    wanted = " ".join(text.lower().split())
    matches = [t for ts in tasks.values() for t in ts if t.language.lower() == wanted]
    if not matches:
        raise UnknownTask(
            f"--task: no task says {text!r}; give SUITE/INDEX or a task's language "
            "exactly as `xrteach robots` lists it"
        )
    paper = [t for t in matches if t.paper]
    return (paper or matches)[0]


def listing() -> list[str]:
    """Lines for `xrteach robots`: every suite and task, the paper's marked with *."""
    lines = []
    for suite, tasks in catalog().items():
        lines.append(f"  {suite} ({len(tasks)} tasks)")
        for t in tasks:
            mark = "*" if t.paper else " "
            lines.append(f"   {mark} {t.key:16s} {t.language}")
    lines.append("  * the paper's tasks; serve one with --task SUITE/INDEX (or its language)")
    return lines
