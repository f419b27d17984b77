"""Recording benchmark: what the recorder costs while a scripted operator teleoperates at 90 Hz.

In-process (the real Runtime: sim Panda, control loop, recorder, two synthetic 640×480 cameras);
the operator's frames go through the wire encoder and decoder, as from the socket.
`run()` returns the numbers; `python bench/bench_recording.py` prints them.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
os.environ.setdefault("MUJOCO_GL", "egl")


def _operator(runtime: Any, stop: threading.Event, rate_hz: float = 90.0) -> None:
    from retarget.synthetic_hand import head_pose, synthetic_hand
    from server.control import ReceivedFrame
    from server.protocol import decode_frame, encode_frame
    from server.worker import Pacer

    seq = 0
    t_start = time.monotonic()
    pacer = Pacer(rate_hz)
    head = head_pose()
    while not stop.is_set():
        t = time.monotonic() - t_start
        wrist = np.array([0.2 + 0.05 * np.sin(t), 1.2 + 0.05 * np.sin(0.7 * t), -0.35])
        seq += 1
        data = encode_frame(
            seq=seq, t_ms=time.time() * 1e3, head=head, right_hand=synthetic_hand(wrist)
        )
        t_recv = time.monotonic_ns()
        frame = decode_frame(data)
        runtime.submit_frame(ReceivedFrame(frame, t_recv, time.monotonic_ns()))
        pacer.wait()


def _pct(values: np.ndarray, q: float) -> float:
    return round(float(np.percentile(values, q)), 3) if len(values) else 0.0


def _cpu_percent(cpu0: float, wall0: float) -> float:
    return round(100.0 * (time.process_time() - cpu0) / (time.monotonic() - wall0), 1)


def _control_window(runtime: Any, since_ticks: int, since_frames: int) -> dict[str, float]:
    tel = runtime.telemetry
    ticks = tel.control_ticks - since_ticks
    frames = tel.frames_commanded - since_frames
    work = tel.tick_work_ms.last(min(ticks, len(tel.tick_work_ms)))
    pipeline = tel.pipeline_ms.last(min(frames, len(tel.pipeline_ms)))
    return {
        "control_tick_work_p50_ms": _pct(work, 50),
        "control_tick_work_p99_ms": _pct(work, 99),
        "pipeline_p50_ms": _pct(pipeline, 50),
        "pipeline_p99_ms": _pct(pipeline, 99),
        "control_ticks": ticks,
    }


def run(
    seconds: float = 8.0,
    cameras: int = 2,
    camera_size: str = "640x480",
    fps: int = 30,
) -> dict[str, Any]:
    """Teleoperate `seconds` without recording, then `seconds` recording; returns the numbers."""
    from server.config import Settings
    from server.runtime import Runtime

    with tempfile.TemporaryDirectory(prefix="xrteach-bench-rec-") as tmp:
        settings = Settings(
            robot="panda",
            http=True,
            no_dashboard=True,
            dataset=Path(tmp) / "ds",
            fps=fps,
            synthetic_cameras=cameras,
            cameras="none",  # only the synthetic ones: this measures the recorder, not rendering
            synthetic_camera_size=camera_size,
        )
        runtime = Runtime(settings)
        runtime.start()
        stop = threading.Event()
        op = threading.Thread(target=_operator, args=(runtime, stop), daemon=True)
        try:
            runtime.claim_operator(1)
            op.start()
            time.sleep(0.5)
            runtime.session.engage()
            time.sleep(1.0)  # warm up
            tel = runtime.telemetry
            t0, f0 = tel.control_ticks, tel.frames_commanded
            c0, w0 = time.process_time(), time.monotonic()
            time.sleep(seconds)
            off = _control_window(runtime, t0, f0)
            off["process_cpu_percent"] = _cpu_percent(c0, w0)

            recorder = runtime.recorder
            t0, f0 = tel.control_ticks, tel.frames_commanded
            c0, w0 = time.process_time(), time.monotonic()
            recorder.start("benchmark: wave the right hand")
            time.sleep(seconds)
            on = _control_window(runtime, t0, f0)
            on["process_cpu_percent"] = _cpu_percent(c0, w0)
            t_commit = time.perf_counter()
            result = recorder.stop(keep=True)
            commit_s = time.perf_counter() - t_commit
            cost = np.asarray(recorder.tick_cost_ns) / 1e6
            late = np.asarray(recorder.tick_late_ns) / 1e6
            frames = int(result["frames"])
            ds_bytes = sum(p.stat().st_size for p in (Path(tmp) / "ds").rglob("*") if p.is_file())
        finally:
            stop.set()
            op.join(timeout=2)
            runtime.stop()
    return {
        "fps": fps,
        "cameras": cameras,
        "camera_size": camera_size,
        "operator_rate_hz": 90.0,
        "seconds_recorded": seconds,
        "frames": frames,
        "dropped_samples": int(result["dropped"]),
        # Python threads `recorder` + `recorder-writer` (encoder worker threads not included) …
        "recorder_threads_cpu_percent": round(
            100.0 * recorder.thread_cpu_s / max(recorder.thread_wall_s, 1e-9), 1
        ),
        # … and the whole process, recording on minus off (includes x264's threads).
        "recorder_process_cpu_percent": round(
            on["process_cpu_percent"] - off["process_cpu_percent"], 1
        ),
        "writer_sample_p50_ms": _pct(cost, 50),
        "writer_sample_p99_ms": _pct(cost, 99),
        "recorder_wake_late_p99_ms": _pct(late, 99),
        "recorder_wake_late_max_ms": round(float(late.max()), 3) if len(late) else 0.0,
        "episode_commit_s": round(commit_s, 3),
        "dataset_mb_per_min": round(ds_bytes / 1e6 * 60.0 / seconds, 1),
        "recording_off": off,
        "recording_on": on,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
