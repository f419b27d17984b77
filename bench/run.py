"""`make bench`: run every benchmark, write bench/results.json and docs/benchmarks.md.

Each suite is a module with `run() -> dict`; a suite that fails is reported, not hidden.
"""

from __future__ import annotations

import datetime as dt
import importlib
import json
import os
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)

SUITES = [
    "bench.bench_pipeline",
    "bench.bench_setups",
    "bench.bench_recording",
    "bench.bench_dashboard",
    "bench.bench_video",
    "bench.bench_twin",
]
RESULTS = REPO / "bench" / "results.json"
DOC = REPO / "docs" / "benchmarks.md"


def machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": round(mem_gib, 1),
        "os": platform.platform(),
        "python": platform.python_version(),
        "commit": commit,
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def run_suites(names: list[str]) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for name in names:
        short = name.rsplit(".", 1)[-1].removeprefix("bench_")
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # that suite does not exist yet
            raise
        print(f"bench: {short} …", flush=True)
        t0 = time.monotonic()
        try:
            results[short] = module.run()
        except Exception:
            results[short] = {"error": traceback.format_exc(limit=3)}
            print(results[short]["error"], file=sys.stderr)
        print(f"bench: {short} done in {time.monotonic() - t0:.0f} s", flush=True)
    return results


def _pipeline_rows(r: dict[str, Any]) -> list[str]:
    rows = []
    p = r.get("pipeline_90hz", {})
    if "pipeline_ms" in p:
        pm = p["pipeline_ms"]
        rows.append(
            f"| pipeline latency at 90 Hz ({pm['n']} frames), socket read → robot command | "
            f"p50 {pm['p50']:.3f} ms, p99 {pm['p99']:.3f} ms, max {pm['max']:.3f} ms | p99 ≤ 2 ms |"
        )
        for stage, s in p["stages_ms"].items():
            rows.append(f"| — stage `{stage}` | p50 {s['p50']:.3f} ms, p99 {s['p99']:.3f} ms | |")
        cp = p["control_period_ms"]
        rows.append(
            f"| control period while streaming at 90 Hz | p50 {cp['p50']:.2f} ms, p99 "
            f"{cp['p99']:.2f} ms; {p['deadline_misses']} missed deadlines | 11.1 ms |"
        )
    ik = r.get("ik_solve", {})
    if "p50_ms" in ik:
        rows.append(
            f"| IK solve (mink + daqp, Panda, ≤ 3 iterations) | p50 {ik['p50_ms']:.3f} ms, "
            f"p99 {ik['p99_ms']:.3f} ms, max {ik['max_ms']:.3f} ms | |"
        )
    f = r.get("flood", {})
    if "accepted_fps" in f:
        rows.append(
            f"| frames accepted when a client sends as fast as it can | {f['accepted_fps']:.0f} "
            f"frames/s; {f['deadline_misses']} missed control deadlines; control period p99 "
            f"{f['control_period_ms']['p99']:.2f} ms | ≥ 500 frames/s, 0 misses |"
        )
        sr = f["status_response_ms"]
        rows.append(
            f"| `GET /api/status` during the flood | p50 {sr['p50']:.1f} ms, max {sr['max']:.1f} ms | |"
        )
    return rows


def write_doc(all_results: dict[str, Any]) -> None:
    m = all_results["machine"]
    lines = [
        "# Benchmarks",
        "",
        "Made by `make bench` (bench/run.py); raw numbers in `bench/results.json`. Latencies are the",
        "server's own `time.monotonic_ns()` stamps; percentiles over every frame of the run. The",
        "machine is shared and noisy: read medians and p99 together, and compare runs on one machine.",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_gib']} GiB, {m['os']}, "
        f"Python {m['python']}; commit {m['commit']}, {m['date']}.",
        "",
        "## Server core (sim Panda)",
        "",
        "| what | measured | goal |",
        "|---|---|---|",
        *_pipeline_rows(all_results["suites"].get("pipeline", {})),
        "",
    ]
    for name, result in all_results["suites"].items():
        if name == "pipeline":
            continue
        lines += [f"## {name}", "", "```json", json.dumps(result, indent=1), "```", ""]
    DOC.write_text("\n".join(lines))


def main() -> int:
    names = sys.argv[1:] or SUITES
    names = [n if n.startswith("bench.") else f"bench.bench_{n}" for n in names]
    results = {"machine": machine(), "suites": run_suites(names)}
    if RESULTS.exists() and len(names) < len(SUITES):  # a partial run keeps the other suites
        old = json.loads(RESULTS.read_text()).get("suites", {})
        results["suites"] = {**old, **results["suites"]}
    RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    write_doc(results)
    print(f"bench: wrote {RESULTS.relative_to(REPO)} and {DOC.relative_to(REPO)}")
    failed = [k for k, v in results["suites"].items() if isinstance(v, dict) and "error" in v]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
