"""LIBERO: worker start-up, env.step, command → state round trip and scene rendering, for the
paper's three tasks (docs/libero.md). Run alone: `python -m bench.bench_libero`."""

from __future__ import annotations

import json
import time
from typing import Any

import mujoco
import numpy as np

from robots import libero
from robots.libero.driver import LiberoRobot
from robots.libero.tasks import PAPER_TASKS, resolve_task
from robots.spec import EndEffectorPose, RobotCommand


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


def _task(key: str, duration_s: float, render_size: tuple[int, int]) -> dict[str, Any]:
    t0 = time.monotonic()
    robot = LiberoRobot(libero.SPEC, resolve_task(key))
    launch_s = time.monotonic() - t0
    try:
        robot.start()
        time.sleep(0.3)
        state = robot.state()
        p0, wxyz = state.end_effectors["right"].position.copy(), state.end_effectors["right"].wxyz
        steps: list[float] = []
        last_step = -1
        first_step = robot.libero().step
        robot.round_trip_ms.clear()
        t_end = time.monotonic() + duration_s
        k = 0
        while time.monotonic() < t_end:  # a slow 3 cm circle, commanded at 20 Hz
            k += 1
            goal = p0 + 0.03 * np.array([np.cos(k / 20), np.sin(k / 20), 0.0])
            robot.command(
                RobotCommand({}, {"right": 0.0}, ee_targets={"right": EndEffectorPose(goal, wxyz)})
            )
            status = robot.libero()
            if status.step != last_step:
                steps.append(status.step_ms)
                last_step = status.step
            time.sleep(0.05)
        steps_per_s = (robot.libero().step - first_step) / (time.monotonic() - t_end + duration_s)
        rtt = list(robot.round_trip_ms)
        assert robot.sim is not None
        model = robot.sim.model
        data = mujoco.MjData(model)
        width, height = render_size
        model.vis.quality.offsamples = 0  # the sim cameras' "fast" quality (server/cameras/sim.py)
        model.vis.quality.shadowsize = 0
        renderer = mujoco.Renderer(model, height=height, width=width)
        times = []
        fast = (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        )
        for _ in range(20):
            t = time.perf_counter()
            data.qpos[:] = robot.sim.qpos_snapshot()
            mujoco.mj_kinematics(model, data)
            for cam in ("scene", "wrist"):
                renderer.update_scene(data, camera=cam)
                for f in fast:
                    renderer.scene.flags[f] = 0
                renderer.render()
            times.append((time.perf_counter() - t) * 1e3)
        renderer.close()
        return {
            "language": robot.task.language,
            "launch_s": round(launch_s, 2),
            "env_create_s": robot.ready.get("create_s"),
            "step_ms_p50": _pct(steps, 50),
            "step_ms_p99": _pct(steps, 99),
            "round_trip_ms_p50": _pct(rtt, 50),
            "round_trip_ms_p99": _pct(rtt, 99),
            "steps_per_s": round(steps_per_s, 1),
            "render_size": f"{width}x{height}",
            "render_two_cameras_ms_p50": _pct(times, 50),
            "render_two_cameras_ms_p99": _pct(times, 99),
            # One render thread drawing both cameras in turn: the fps each camera can get.
            "camera_fps_each": round(1e3 / _pct(times, 50), 1) if times else float("nan"),
        }
    finally:
        robot.stop()


def run(duration_s: float = 6.0) -> dict[str, Any]:
    from bench.bench_setups import pipeline

    out = {}
    for key in PAPER_TASKS:
        out[key] = _task(key, duration_s, (256, 256))  # --robot libero's default camera size
        # ControlLoop.step at 20 Hz: clutched mapping → pose targets → command (no IK).
        control = pipeline("libero", duration_s=4.0, libero_task=key)
        out[key]["control_step_ms"] = control["step_ms"]
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
