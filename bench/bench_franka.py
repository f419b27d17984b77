"""The Franka driver against franky-sim (a MuJoCo FR3 speaking libfranka's protocol, loopback).

- streaming modes: a 0.2 rad, 0.5 Hz sine on joint 1 streamed at 90 Hz through franky as
  re-sent `JointMotion`s, a `JointImpedanceTrackingMotion`, and the driver's joint-velocity stream;
- command → measured motion: a 0.05 rad step, time until the driver's measured state moves;
- a 10 cm end-effector ramp at 0.2 m/s through the IK: lag and final error (franky's pose);
- a scripted session (figure eight + gripper every 4 s): faults, reflex errors, stream timing.

`run() -> dict` (wired into bench/run.py). Standalone: `python -m bench.bench_franka`.
`XRTEACH_FRANKA_SESSION_S` sets the session length (default 120 s).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from retarget.ik import ArmIK, IKFailed  # noqa: E402
from robots import fr3  # noqa: E402
from robots.drivers.franka import FrankaDriver, FrankaOptions  # noqa: E402
from robots.drivers.franky_sim_process import FrankySimProcess  # noqa: E402
from robots.spec import RobotCommand  # noqa: E402

ARM = "right"
RATE = fr3.SPEC.control_rate_hz
SINE_A, SINE_F, SINE_S = 0.2, 0.5, 4.0


def _pct(xs: list[float] | np.ndarray, scale: float = 1.0) -> dict[str, float]:
    a = np.asarray(xs, dtype=float) * scale
    return {
        "p50": round(float(np.percentile(a, 50)), 2),
        "p95": round(float(np.percentile(a, 95)), 2),
        "p99": round(float(np.percentile(a, 99)), 2),
        "max": round(float(a.max()), 2),
        "n": len(a),
    }


def _paced(duration: float, body: Callable[[float], None]) -> None:
    t0 = time.monotonic()
    k = 0
    while (t := time.monotonic() - t0) < duration:
        body(t)
        k += 1
        time.sleep(max(0.0, t0 + k / RATE - time.monotonic()))


def _sine_stats(log: list[tuple[float, float, float]], q0: float) -> dict[str, float]:
    L = np.array(log)
    half = L[len(L) // 2 :]
    amp = float(np.max(np.abs(half[:, 2] - q0)))
    shifts = range(0, min(60, len(L) // 2))
    lag = min(shifts, key=lambda s: float(np.mean((L[s:, 2] - L[: len(L) - s, 1]) ** 2)))
    err = np.abs(L[len(L) // 4 :, 2] - L[len(L) // 4 :, 1])
    return {
        "measured_amplitude_rad": round(amp, 3),
        "commanded_amplitude_rad": SINE_A,
        "lag_ms": round(lag * 1000 / RATE),
        "max_error_rad": round(float(err.max()), 4),
    }


def _sine(t: float, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = q0.copy()
    dq = np.zeros(7)
    q[0] += SINE_A * np.sin(2 * np.pi * SINE_F * t)
    dq[0] = SINE_A * 2 * np.pi * SINE_F * np.cos(2 * np.pi * SINE_F * t)
    return q, dq


def _move_to(robot: Any, q: np.ndarray) -> None:
    import franky

    robot.move(franky.JointMotion(q, relative_dynamics_factor=0.2), asynchronous=True)
    if not robot.join_motion(15.0):
        raise TimeoutError("franky-sim did not finish a JointMotion home in 15 s")


def streaming_modes(robot: Any) -> dict[str, Any]:
    """Raw franky (one connection: franky-sim serves one client), two ways that do not track."""
    import franky

    out: dict[str, Any] = {}
    home = np.array(fr3.HOME_Q)
    for mode in ("joint_motion_resent", "joint_impedance_tracking_k600"):
        _move_to(robot, home)
        q0 = np.array(robot.current_joint_positions)
        motion = None
        if mode.startswith("joint_impedance"):
            motion = franky.JointImpedanceTrackingMotion(
                stiffness=np.array([600.0, 600, 600, 600, 250, 150, 50])
            )
            motion.set_reference(franky.JointReference(q=q0))
            robot.move(motion, asynchronous=True)
        log: list[tuple[float, float, float]] = []

        def body(t: float, motion: Any = motion, q0: Any = q0, log: Any = log) -> None:
            q, dq = _sine(t, q0)
            if motion is None:
                robot.move(franky.JointMotion(q, return_when_finished=False), asynchronous=True)
            else:
                motion.set_reference(franky.JointReference(q=q, dq=dq))
            log.append((t, q[0], float(robot.current_joint_positions[0])))

        _paced(SINE_S, body)
        try:
            robot.stop()
            robot.join_motion(1.0)
        except Exception:
            pass  # "Move command preempted!" from the stop itself
        out[mode] = _sine_stats(log, q0[0])
        robot.recover_from_errors()
    return out  # the driver streams the arm home from wherever this left it


def driver_sine(driver: FrankaDriver) -> dict[str, Any]:
    q0 = np.array(fr3.HOME_Q)
    log: list[tuple[float, float, float]] = []

    def body(t: float) -> None:
        q, _ = _sine(t, q0)
        driver.command(RobotCommand(arm_q={ARM: q}, grippers={}, t_ns=time.monotonic_ns()))
        log.append((t, q[0], float(driver.state().q[0])))

    _paced(SINE_S, body)
    return _sine_stats(log, q0[0])


def hold(driver: FrankaDriver, q: np.ndarray, duration: float, closure: float = 0.0) -> None:
    _paced(
        duration,
        lambda t: driver.command(
            RobotCommand(arm_q={ARM: q}, grippers={ARM: closure}, t_ns=time.monotonic_ns())
        ),
    )


def step_latency(driver: FrankaDriver, n: int = 15) -> dict[str, Any]:
    """Command a 0.05 rad step on joint 1, poll the driver's state until it moved 0.5 mrad."""
    home = np.array(fr3.HOME_Q)
    lat = []
    for i in range(n):
        base = home.copy()
        base[0] += 0.05 * (i % 2)
        hold(driver, base, 0.6)
        target = base.copy()
        target[0] += 0.05 if i % 2 == 0 else -0.05
        q_start = driver.state().q[0]
        t0 = time.monotonic()
        t_cmd = time.monotonic_ns()
        driver.command(RobotCommand(arm_q={ARM: target}, grippers={}, t_ns=t_cmd))
        moved = None
        while time.monotonic() - t0 < 0.5:
            s = driver.state()
            if abs(s.q[0] - q_start) > 5e-4:
                moved = (s.t_ns - t_cmd) / 1e6
                break
            time.sleep(0.0005)
            driver.command(RobotCommand(arm_q={ARM: target}, grippers={}, t_ns=time.monotonic_ns()))
        if moved is not None:
            lat.append(moved)
    hold(driver, home, 0.8)
    return {"command_to_measured_motion_ms": _pct(lat), "steps": n, "detected": len(lat)}


def ramp(driver: FrankaDriver) -> dict[str, Any]:
    """10 cm along +x at 0.2 m/s through the IK, robot-reported EE vs target."""
    home = np.array(fr3.HOME_Q)
    hold(driver, home, 1.0)
    ik = ArmIK(fr3.kinematic_model(), fr3.SPEC.arms, dt=1.0 / RATE)
    ik.sync({ARM: driver.state().q})
    p0, R0 = ik.ee_pose(ARM)
    start, _ = driver.franka_pose()
    duration = 0.1 / 0.2
    log: list[tuple[float, float, float]] = []

    def body(t: float) -> None:
        x = 0.1 * min(t / duration, 1.0)
        q = ik.solve({ARM: (p0 + np.array([x, 0.0, 0.0]), R0)})[ARM]
        driver.command(RobotCommand(arm_q={ARM: q}, grippers={}, t_ns=time.monotonic_ns()))
        log.append((t, x, float(driver.franka_pose()[0][0] - start[0])))

    _paced(duration + 1.5, body)
    L = np.array(log)

    def crossing(col: int, level: float) -> float:
        i = int(np.argmax(L[:, col] >= level))
        return float(L[i, 0])

    lags = [crossing(2, lv) - crossing(1, lv) for lv in (0.025, 0.05, 0.075)]
    during = L[L[:, 0] <= duration]
    final, _ = driver.franka_pose()
    hold(driver, home, 1.5)
    return {
        "lag_ms": round(1000 * float(np.mean(lags)), 1),
        "max_error_during_ramp_mm": round(
            1000 * float(np.max(np.abs(during[:, 2] - during[:, 1]))), 1
        ),
        "final_error_mm": round(1000 * float(np.linalg.norm(final - start - [0.1, 0, 0])), 2),
        "settle_s_after_ramp": 1.5,
        "time_to_within_3mm_s": round(
            float(L[int(np.argmax(np.abs(L[:, 2] - 0.1) < 0.003)), 0]) - duration, 2
        ),
    }


def session(driver: FrankaDriver, seconds: float) -> dict[str, Any]:
    """A figure eight (±8 cm, 0.25 Hz) with the gripper closing and opening every 4 s."""
    home = np.array(fr3.HOME_Q)
    hold(driver, home, 1.0)
    ik = ArmIK(fr3.kinematic_model(), fr3.SPEC.arms, dt=1.0 / RATE)
    ik.sync({ARM: driver.state().q})
    p0, R0 = ik.ee_pose(ARM)
    faults0 = driver.health().faults
    misses0 = driver.deadline_misses
    driver.tick_periods_s.clear()
    ik_failures = 0
    latencies: list[float] = []
    codes: list[str] = []

    def body(t: float) -> None:
        nonlocal ik_failures
        w = 2 * np.pi * 0.25 * t
        p = p0 + np.array([0.08 * np.sin(w), 0.08 * np.sin(2 * w) / 2, 0.04 * np.sin(w)])
        try:
            q = ik.solve({ARM: (p, R0)})[ARM]
        except IKFailed:
            ik_failures += 1
            return
        closure = 1.0 if int(t / 4.0) % 2 else 0.0
        driver.command(
            RobotCommand(arm_q={ARM: q}, grippers={ARM: closure}, t_ns=time.monotonic_ns())
        )
        h = driver.health()
        if h.command_latency_ms is not None:
            latencies.append(h.command_latency_ms)
        if h.fault and (not codes or codes[-1] != h.fault_code):
            codes.append(str(h.fault_code))

    t0, r0 = time.monotonic(), driver.state().robot_time_s
    _paced(seconds, body)
    realtime = (driver.state().robot_time_s - r0) / (time.monotonic() - t0)
    hold(driver, home, 1.5)
    h = driver.health()
    return {
        "seconds": seconds,
        "franky_sim_realtime_factor": round(realtime, 2),
        "faults": h.faults - faults0,
        "reflex_errors": codes.count("reflex"),
        "fault_codes": codes,
        "ik_failures": ik_failures,
        "stream_period_ms": _pct(list(driver.tick_periods_s), 1000.0),
        "stream_deadline_misses": driver.deadline_misses - misses0,
        "command_to_send_ms": _pct(latencies),
    }


def run() -> dict[str, Any]:
    seconds = float(os.environ.get("XRTEACH_FRANKA_SESSION_S", "120"))
    out: dict[str, Any] = {"rate_hz": RATE}
    with FrankySimProcess() as sim:
        import franky

        robot = franky.Robot(sim.host, realtime_config=franky.RealtimeConfig.Ignore)
        out["streaming_modes"] = streaming_modes(robot)
        robot.stop()
        del robot
        driver = FrankaDriver(fr3.SPEC, sim.host, FrankaOptions(no_realtime=True))
        driver.start()
        try:
            hold(driver, np.array(fr3.HOME_Q), 3.0)
            out["streaming_modes"]["driver_joint_velocity"] = driver_sine(driver)
            hold(driver, np.array(fr3.HOME_Q), 1.0)
            out["latency"] = step_latency(driver)
            out["ramp_10cm_0.2mps"] = ramp(driver)
            out["session"] = session(driver, seconds)
        finally:
            driver.stop()
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
