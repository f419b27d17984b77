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
    "bench.bench_franka",
    "bench.bench_libero",
    "bench.bench_load",
    "bench.bench_status",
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
        # The machine is shared: how busy it was when the run started (1-minute average).
        "load_average": round(os.getloadavg()[0], 1),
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


def _pp(d: dict[str, Any] | None, a: str = "p50", b: str = "p99", unit: str = "ms") -> str:
    if not d or d.get(a) is None or d.get(b) is None:
        return "—"
    return f"{a} {d[a]:.2f} / {b} {d[b]:.2f} {unit}"


def _setups_rows(r: dict[str, Any]) -> list[str]:
    rows = [
        "| setup | rate | control step (retarget + IK + command) | its CPU time | IK failures |",
        "|---|---|---|---|---|",
    ]
    for name, p in r.get("pipeline", {}).items():
        rows.append(
            f"| `{name}` | {p['rate_hz']:.0f} Hz | {_pp(p['step_ms'])} "
            f"| {_pp(p.get('step_cpu_ms'))} | {p['ik_failures']} |"
        )
    dex = r.get("dexterous", {})
    if dex:
        ours = dex["fingertip_error_mm_mean"]["ours"]
        base = dex["fingertip_error_mm_mean"]["reference_baseline"]
        rows += [
            "",
            f"Allegro retargeting per frame: {_pp(dex['allegro_retarget_ms'])} (goal p99 ≤ 1 ms); "
            f"CPU time {_pp(dex.get('allegro_retarget_cpu_ms', {}))}; least CPU time of 5 "
            f"solves of each tick from the same state (the load only adds) "
            f"{_pp(dex.get('allegro_retarget_cpu_min_of_5_ms', {}))}.",
            "",
            "| fingertip error, mean [mm] | " + " | ".join(ours) + " |",
            "|---|" + "---|" * len(ours),
            "| ours (mink) | " + " | ".join(f"{v:.1f}" for v in ours.values()) + " |",
            "| reference baseline | " + " | ".join(f"{base[k]:.1f}" for k in ours) + " |",
            "",
            f"Ratio ours / baseline: {dex['error_ratio_ours_over_baseline']:.2f} (goal ≤ 0.5).",
        ]
    rows += _dex_goal_rows(r.get("dexterous_goals", {}))
    return rows


def _dex_goal_rows(goals: dict[str, Any]) -> list[str]:
    """Issue 15's goals per hand setup (bench/dex_goals.py)."""
    if not goals:
        return []
    rows = [
        "",
        "| setup | open: max flexion [rad] (≤ 0.15) | fist: least closure (≥ 0.6) | "
        "thumb–finger gap [mm] (0…3) | deepest penetration [mm] (≤ 1) | "
        "contact to scaled pinch [mm] (≤ 30) | contact beyond the reachable bound [mm] (≤ 10) | "
        "contact to the mapped pinch [mm] | held: max step [mrad] (< 2), chatter frames |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, g in goals.items():
        opp = g["opposition"].values()
        gaps = [o["gap_mm"] for o in opp]
        offs = [o["contact_offset_mm"] for o in opp]
        beyond = [o["contact_offset_mm"] - o.get("reachable_offset_mm", float("nan")) for o in opp]
        mapped = [o.get("mapped_offset_mm", float("nan")) for o in opp]
        rest = g["rest"].values()
        rows.append(
            f"| `{name}` | {g['open_max_flex_rad']:.3f} | {g['fist_min_closure']:.2f} | "
            f"{min(gaps):.1f} … {max(gaps):.1f} | "
            f"{max(o['penetration_mm'] for o in opp):.2f} | {min(offs):.0f} … {max(offs):.0f} | "
            f"{min(beyond):.0f} … {max(beyond):.0f} | {min(mapped):.0f} … {max(mapped):.0f} | "
            f"{max(r['max_step_rad'] for r in rest) * 1e3:.1f}, "
            f"{sum(r['chatter_frames'] for r in rest)} |"
        )
    family = {name: g for name, g in goals.items() if "family" in g}
    if family:
        rows += [
            "",
            "Over the pose family (issue 26; held-out seeds: hand scale 0.85–1.15, curl noise, "
            "wrist ±20°), and the fist on the simulated robot (measured joints):",
            "",
            "| setup | operators | held fist: max step [mrad] (≤ 2), chatter frames | "
            "fist: least closure (≥ 0.6) | thumb clear of the hand [mm] (≥ 0) | "
            "thumb–finger gap [mm] (−1…3) | deepest penetration [mm] (≤ 0.5) | "
            "simulated fist: max step [mrad] (≤ 2), ticks > 2 mrad |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, g in family.items():
            f, sim = g["family"], g.get("sim_fist", {})
            rows.append(
                f"| `{name}` | {len(f['seeds'])} | {f['fist_max_step_rad'] * 1e3:.2f}, "
                f"{f['fist_chatter_frames']} | {f['fist_min_closure']:.2f} | "
                f"{f['fist_thumb_clearance_mm']:.1f} | {f['gap_mm'][0]:.1f} … {f['gap_mm'][1]:.1f} | "
                f"{f['penetration_mm']:.2f} | "
                f"{sim.get('max_step_rad', float('nan')) * 1e3:.2f}, {sim.get('chatter_ticks')} |"
            )
    return rows


def _recording_rows(r: dict[str, Any]) -> list[str]:
    off, on = r.get("recording_off", {}), r.get("recording_on", {})
    return [
        f"{r.get('cameras')} cameras {r.get('camera_size')} at {r.get('fps')} fps, operator at "
        f"{r.get('operator_rate_hz')} Hz, {r.get('seconds_recorded')} s.",
        "",
        "| what | measured | goal |",
        "|---|---|---|",
        f"| dropped samples | {r.get('dropped_samples')} of {r.get('frames')} | 0 |",
        f"| control tick work p99, recording off → on | {off.get('control_tick_work_p99_ms')} → "
        f"{on.get('control_tick_work_p99_ms')} ms | no measurable change |",
        f"| pipeline p99, recording off → on | {off.get('pipeline_p99_ms')} → "
        f"{on.get('pipeline_p99_ms')} ms | |",
        f"| recorder CPU (its threads / whole process increase) | "
        f"{r.get('recorder_threads_cpu_percent')} % / {r.get('recorder_process_cpu_percent')} % of a core | |",
        f"| writer time per sample | p50 {r.get('writer_sample_p50_ms')} / p99 "
        f"{r.get('writer_sample_p99_ms')} ms | |",
        f"| episode commit | {r.get('episode_commit_s')} s | |",
        f"| dataset size | {r.get('dataset_mb_per_min')} MB/min | |",
    ]


def _dashboard_rows(r: dict[str, Any]) -> list[str]:
    rows = [
        "| dashboard | control period | pipeline | missed deadlines |",
        "|---|---|---|---|",
    ]
    for mode in ("off", "idle", "watched"):
        p = r.get(mode)
        if p:
            rows.append(
                f"| {mode} | {_pp(p['control_period_ms'])} | {_pp(p['pipeline_ms'])} | "
                f"{p['deadline_misses']} |"
            )
    return rows


def _video_rows(r: dict[str, Any]) -> list[str]:
    rows = ["| what | measured |", "|---|---|"]
    for size, v in r.get("render", {}).items():
        rows.append(f"| sim camera render {size} | {v['fps']:.1f} fps ({v['render_ms']:.1f} ms) |")
    for codec, v in r.get("encode_ms", {}).items():
        rows.append(
            f"| encode {codec} 640×480 | p50 {v['ms_p50']:.2f} / p95 {v['ms_p95']:.2f} ms, "
            f"{v['kib_per_frame']:.1f} KiB/frame |"
        )
    c = r.get("capture_to_decode_ms")
    if c:
        rows.append(
            f"| capture → decode, loopback | p50 {c['p50']:.0f} / p95 {c['p95']:.0f} ms at "
            f"{c['fps_received']:.0f} fps (goal p95 ≤ 80 ms) |"
        )
    for n in (0, 1, 2):
        p = r.get(f"viewers_{n}")
        if p:
            rows.append(
                f"| {n} viewer(s): control period, pipeline | {_pp(p['control_period_ms'])}; "
                f"{_pp(p['pipeline_ms'])}; {p['deadline_misses']} missed |"
            )
    st = r.get("stereo", {})
    if "render_pairs" in st:
        v = st["render_pairs"]
        rows.append(
            f"| sim stereo render 2 × 640×480 | {v['fps']:.1f} pairs/s ({v['render_ms']:.1f} ms) |"
        )
    for layout in ("mono", "stereo"):
        v = st.get(layout, {})
        if v.get("latency_p95_ms") is not None:
            rows.append(
                f"| {layout} 640×480/eye, 1 viewer, arm moving | {v['fps_received']:.0f} fps, "
                f"capture → decode p50 {v['latency_p50_ms']:.0f} / p95 {v['latency_p95_ms']:.0f} ms, "
                f"server {v['server_cpu_percent']:.0f} % CPU |"
            )
    if st.get("added_p95_ms") is not None:
        rows.append(
            f"| stereo − mono | p95 {st['added_p95_ms']:+.0f} ms, server CPU "
            f"{st['added_server_cpu_percent']:+.0f} % (goal ≥ 30 fps, p95 within 10 ms) |"
        )
    return rows


def _twin_rows(r: dict[str, Any]) -> list[str]:
    rows = [
        "| setup | bodies | triangles | GLB | build | pose stream | server CPU |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, t in r.get("setups", {}).items():
        rows.append(
            f"| `{name}` | {t['bodies']} | {t['triangles']} | {t['glb_mb']} MB | "
            f"{t['glb_build_s']} s | {t['bytes_per_s'] / 1000:.1f} kB/s at "
            f"{t['messages_per_s']:.0f} Hz | {t['cpu_percent_of_core']} % of a core |"
        )
    page = r.get("page_swiftshader_panda")
    if page:
        rows += [
            "",
            f"Headset page under SwiftShader (Panda): {page['without_twin']['frames_per_s']} "
            f"frames/s without the twin, {page['with_twin']['frames_per_s']} with it; the "
            f"page's own work per frame ≤ {page['with_twin']['frame_work_max_ms']} ms.",
        ]
    return rows


def _franka_rows(r: dict[str, Any]) -> list[str]:
    rows = [
        "| streaming mode (0.2 rad, 0.5 Hz sine on joint 1, 90 Hz) | measured amplitude | lag | "
        "max error |",
        "|---|---|---|---|",
    ]
    for mode, m in r.get("streaming_modes", {}).items():
        rows.append(
            f"| `{mode}` | {m['measured_amplitude_rad']} rad | {m['lag_ms']} ms | "
            f"{m['max_error_rad']} rad |"
        )
    lat = r.get("latency", {}).get("command_to_measured_motion_ms")
    ramp = r.get("ramp_10cm_0.2mps", {})
    s = r.get("session", {})
    rows += ["", "| what | measured | goal |", "|---|---|---|"]
    if lat:
        rows.append(f"| command → measured motion (0.05 rad step) | {_pp(lat, 'p50', 'p95')} | |")
    if ramp:
        rows.append(
            f"| 10 cm ramp at 0.2 m/s (franky's EE pose) | lag {ramp['lag_ms']} ms, max error "
            f"{ramp['max_error_during_ramp_mm']} mm during, {ramp['final_error_mm']} mm after "
            f"{ramp['settle_s_after_ramp']} s (within 3 mm {ramp['time_to_within_3mm_s']} s after "
            "the ramp) | final ≤ 3 mm |"
        )
    if s:
        rows += [
            f"| scripted session ({s['seconds']:.0f} s figure eight + gripper) | "
            f"{s['reflex_errors']} reflex errors, {s['faults']} faults, {s['ik_failures']} IK "
            "failures | 0 reflex errors |",
            f"| driver stream period at 90 Hz | {_pp(s['stream_period_ms'])}; "
            f"{s['stream_deadline_misses']} missed deadlines | 11.1 ms |",
            f"| command → handed to franky | {_pp(s['command_to_send_ms'])} | |",
            f"| franky-sim speed (robot clock / wall clock) | {s['franky_sim_realtime_factor']} | 1 |",
        ]
    return rows


def _libero_rows(r: dict[str, Any]) -> list[str]:
    tasks = r.get("tasks", r)  # (results of before the cameras' rows: the tasks only)
    rows = [
        f"Per task, {r.get('run_s', '?')} s at once as the server runs them: the control loop at "
        "20 Hz, the worker, both sim cameras read by a viewer, the twin's pose stream. Camera "
        "fps = distinct frames per 1 s window (p50, min); render = both cameras, 256², once "
        "with the scene's meshes as they are and once simplified (`--camera-mesh-faces`): the "
        "process's CPU time (whatever the load) and the wall time it took. Load average "
        f"{r.get('load_before', '?')} before, {r.get('load_after', '?')} after (2 cores).",
        "",
        "| task | launch | env.step | command → state | steps/s | control step "
        "| camera fps scene / wrist | render 2 cams full → simplified | twin |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, t in tasks.items():
        c = t.get("control_step_ms", {})
        fps = t.get("camera_fps", {})
        cost = t.get("render_cost", {})
        full, simple = cost.get("full", {}), cost.get("simplified", {})
        twin = t.get("twin", {})
        rows.append(
            f"| `{key}` {t['language']} | {t['launch_s']} s | p50 {t['step_ms_p50']} / p99 "
            f"{t['step_ms_p99']} ms | p50 {t['round_trip_ms_p50']} / p99 {t['round_trip_ms_p99']} ms "
            f"| {t['steps_per_s']} | {_pp(c)} "
            f"| {fps.get('scene', {}).get('p50')} (min {fps.get('scene', {}).get('min')}) / "
            f"{fps.get('wrist', {}).get('p50')} (min {fps.get('wrist', {}).get('min')}) "
            f"| {full.get('triangles')} → {simple.get('triangles')} triangles: CPU "
            f"{full.get('two_cameras_cpu_ms_p50')} → {simple.get('two_cameras_cpu_ms_p50')} ms, "
            f"wall {full.get('two_cameras_ms_p50')} → {simple.get('two_cameras_ms_p50')} ms "
            f"| {twin.get('messages_per_s')} msg/s, {twin.get('bytes_per_s')} B/s, GLB "
            f"{twin.get('glb_mb')} MB |"
        )
    sampled = r.get("sampled", {})
    if sampled:
        rows += [
            "",
            "One task of every other suite, the render cost alone (its first init state):",
            "",
            "| task | triangles full → simplified | render 2 cams p50 full → simplified: CPU; wall |",
            "|---|---|---|",
        ]
        for key, t in sampled.items():
            rows.append(
                f"| `{key}` {t['language']} | {t['full']['triangles']} → "
                f"{t['simplified']['triangles']} | {t['full'].get('two_cameras_cpu_ms_p50')} → "
                f"{t['simplified'].get('two_cameras_cpu_ms_p50')} ms; "
                f"{t['full']['two_cameras_ms_p50']} → {t['simplified']['two_cameras_ms_p50']} ms |"
            )
    webrtc = r.get("webrtc", {})
    if webrtc:
        rows += [
            "",
            "Over WebRTC (a real server, `--robot libero --cameras all`, an operator driving, one "
            "aiortc viewer; loopback-only namespace):",
            "",
            "| task | received fps scene / wrist | capture → decode p50 / p95 | control tick "
            "period (frame-driven) | missed deadlines |",
            "|---|---|---|---|---|",
        ]
        for key, w in webrtc.items():
            if "received" not in w:
                rows.append(f"| `{key}` | {w.get('skipped') or 'failed'} | | | |")
                continue
            got = w["received"]
            sc, wr = got.get("scene", {}), got.get("wrist", {})
            rows.append(
                f"| `{key}` | {sc.get('fps')} / {wr.get('fps')} | {sc.get('latency_p50_ms')} / "
                f"{sc.get('latency_p95_ms')} ms (scene) | {_pp(w.get('control_period_ms'))} "
                f"| {w.get('deadline_misses')} |"
            )
    return rows


def _operator_stalled(row: dict[str, Any]) -> str:
    n = row.get("stale_pauses_operator_stalled", 0)
    return f" (+{n} the operator stalled)" if n else ""


def _load_notes(row: dict[str, Any]) -> str:
    """What each load client received: proof the load was there (and how it fared)."""
    notes = []
    for name, c in row.get("clients", {}).items():
        if "error" in c:
            notes.append(f"{name.rstrip('0123456789')}: failed")
        elif "cameras" in c:
            fps = "/".join(f"{v['fps']:.0f}" for v in c["cameras"].values())
            notes.append(f"viewer {fps} fps")
        else:
            notes.append(
                f"{c['what']} {c['messages_per_s']:.0f} msg/s, {c['kbytes_per_s']:.0f} kB/s"
            )
    cams = row.get("video_cameras")
    if cams:
        notes.append(
            "server cameras " + "/".join(f"{c['fps']:.0f}" for c in cams.values()) + " fps"
        )
    rec = row.get("recording")
    if rec:
        notes.append(f"recorded {rec['frames']} samples, {rec['dropped']} dropped")
    return "; ".join(notes) or "—"


def _misses(row: dict[str, Any]) -> str:
    stalled = row.get("deadline_misses_machine_stalled", 0)
    n = row["deadline_misses"]
    text = f"{n - stalled} (+{stalled} in host stalls)" if stalled else str(n)
    ours = {k: v for k, v in row.get("missed_by", {}).items() if k != "host"}
    if ours:  # whose the rest are: the stage of ours that overran (bench/bench_load.py)
        text += ": " + ", ".join(f"{v} {k}" for k, v in sorted(ours.items()))
    return text


def _load_rows(r: dict[str, Any]) -> list[str]:
    """Issue 16's full-load rows (bench/bench_load.py): each load alone, then all together."""
    g = r.get("goals", {})
    rows = [
        f"{r.get('duration_s')} s per row at the setup's rate, an engaged operator (another "
        "process, at nice −5: it stands for a headset on another machine) streaming hand frames "
        "on a slow circle; every load client in its own process at "
        f"`nice 10`{'; inside a loopback-only network namespace' if r.get('in_netns') else ''}. "
        f"Machine: {r.get('machine')}; {r.get('date')}, commit {r.get('commit')}; load average "
        f"(1/5/15 min) {r.get('loadavg_start')} at the start, {r.get('loadavg_end')} at the end "
        "(a shared machine: other work runs beside it). A stale-input pause counts when the "
        "operator's own sends had no gap of the stale window (150 ms) before it; the others, in "
        "brackets, are this machine starving the operator. A missed deadline in brackets "
        "happened while the whole machine stalled: a real-time probe above every xrteach thread "
        "(SCHED_FIFO 50, sleeping 1 ms at a time) woke > 8 ms late over the same gap, i.e. the "
        "host took the CPUs (steal time); those are shown, not counted against the goal. The "
        "others are named by the stage of ours that overran (the core's `recent_misses`): "
        "`wake` the control thread woke late, `retarget`, `ik`, `command`, `step` or `publish` "
        "a part of the tick before it took the time. "
        "`make bench` runs 60 s rows; a short "
        "run: `python -m bench.bench_load --duration 15 --setups panda --loads none,all --write`.",
        "",
        f"| setup | load | pipeline p50 / p99 (goal p99 ≤ {g.get('pipeline_p99_ms')} ms) | "
        f"control period p50 / p99 (≤ {g.get('control_period_p99_ms')} ms) | missed deadlines "
        "(0) | stale-input pauses (0) | frames commanded / sent | load avg | goals | "
        "what the loads got |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for setup, s in r.get("setups", {}).items():
        for name, row in s.get("rows", {}).items():
            if "error" in row:
                last = row["error"].strip().splitlines()[-1]
                rows.append(f"| `{setup}` | {name} | failed: {last} | | | | | | | |")
                continue
            missed = [k.split("<=")[0].removeprefix("0_") for k, ok in row["goals_met"].items()]
            missed = [m for m, ok in zip(missed, row["goals_met"].values(), strict=True) if not ok]
            rows.append(
                f"| `{setup}` | {name} | {_pp(row['pipeline_ms'])} | "
                f"{_pp(row['control_period_ms'])} | {_misses(row)} | "
                f"{row['stale_pauses']}{_operator_stalled(row)} | "
                f"{row['frames_commanded']} / {row['frames_sent']} | "
                f"{row['loadavg_1min'][1]} | {'✓' if not missed else '✗ ' + ', '.join(missed)} | "
                f"{_load_notes(row)} |"
            )
    estops = {k: s["estop"] for k, s in r.get("setups", {}).items() if "estop" in s}
    if estops:
        rows += [
            "",
            "E-stop (POST /api/estop, then clear and engage; a random phase against the 10 Hz "
            "status), under the loads named:",
            "",
            "| setup | loads | cycles | REST round trip | first GET /api/status showing it | "
            "first status on the operator's socket | request → robot halted (server) |",
            "|---|---|---|---|---|---|---|",
        ]
        for setup, e in estops.items():
            if "error" in e:
                last = e["error"].strip().splitlines()[-1]
                rows.append(f"| `{setup}` | failed: {last} | | | | | |")
                continue
            rows.append(
                f"| `{setup}` | {', '.join(e['loads']) or 'none'} | {e['cycles']} | "
                f"{_pp(e['rest_round_trip_ms'])} | {_pp(e['status_shows_ms'])} | "
                f"{_pp(e['operator_socket_shows_ms'])} | {_pp(e.get('robot_halt_ms'))} |"
            )
    return rows


def _status_rows(r: dict[str, Any]) -> list[str]:
    rows = [
        "| idle sockets | GET /api/status p50 / p99 / max | over 100 ms | status builds |",
        "|---|---|---|---|",
    ]
    for row in r.values():
        s = row["status_ms"]
        rows.append(
            f"| {row['sockets']} | {s['p50']} / {s['p99']} / {s['max']} ms | "
            f"{row['over_100_ms']} of {row['requests']} | {row['builds_per_s']} /s |"
        )
    return rows


SECTIONS = {
    "setups": ("Robot setups and dexterous retargeting", _setups_rows),
    "recording": ("Recording (LeRobot v3)", _recording_rows),
    "dashboard": ("Dashboard (viser): control loop with it off, idle and watched", _dashboard_rows),
    "video": ("Camera feeds over WebRTC", _video_rows),
    "twin": ("Robot twin in the headset", _twin_rows),
    "franka": ("Franka FR3 through franky, against franky-sim", _franka_rows),
    "libero": ("LIBERO worker (the paper's three tasks, 20 Hz)", _libero_rows),
    "load": ("Full load: control deadlines while the server is watched (issue 16)", _load_rows),
    "status": ("Many watchers cost one status: /api/status with idle sockets", _status_rows),
}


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
        f"Python {m['python']}; commit {m['commit']}, {m['date']}"
        f"{', load average ' + str(m['load_average']) if 'load_average' in m else ''}.",
        "",
        "## Server core (sim Panda)",
        "",
        "| what | measured | goal |",
        "|---|---|---|",
        *_pipeline_rows(all_results["suites"].get("pipeline", {})),
        "",
        "Every number here comes from a run on the machine above; `bench/results.json` has the",
        "rest (per-stage percentiles, maxima, counts).",
        "",
    ]
    for name, result in all_results["suites"].items():
        if name == "pipeline":
            continue
        title, rows = SECTIONS.get(name, (name, None))
        lines += [f"## {title}", ""]
        if isinstance(result, dict) and "error" in result:
            lines += ["The suite failed:", "", "```", result["error"], "```", ""]
            continue
        try:
            lines += [*(rows(result) if rows else []), ""]
        except (KeyError, TypeError):
            rows = None
        if rows is None:
            lines += ["```json", json.dumps(result, indent=1), "```", ""]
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
