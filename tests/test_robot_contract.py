"""The robot contract on the sim backend: Home is a planned motion, e-stop halts, health is shown."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator

import mujoco
import numpy as np
import pytest

from robots.registry import get_setup
from robots.spec import RobotCommand
from server.homing import HomingPlan, home_q
from tests.conftest import RunningServer
from tests.tools.client import HandStreamer
from tests.tools.launch import REPO, engaged_operator

FORWARD = np.array([0.0, 0.0, -0.10])  # WebXR −Z: the operator's forward
HOME_SPEED = 0.3  # [rad/s] the default --home-speed


def q_of(server: RunningServer) -> np.ndarray:
    return np.array(server.status()["robot"]["q"])


@pytest.fixture
def moved_away(server: RunningServer) -> Iterator[HandStreamer]:
    """The Panda moved 10 cm forward by a scripted operator, then paused."""
    server.post("/api/estop/clear")
    server.post("/api/sim/reset")
    streamer = engaged_operator(server)
    time.sleep(0.3)
    streamer.move_right(FORWARD, 1.0)
    time.sleep(0.8)
    assert server.post("/api/teleop/pause").status_code == 200
    yield streamer
    streamer.stop()
    server.post("/api/estop/clear")


def test_homing_plan_peaks_at_the_speed_limit_and_ends_at_rest() -> None:
    q0, q1 = np.zeros(3), np.array([0.6, -0.3, 0.1])
    plan = HomingPlan(q0, q1, max_speed=0.3, t0_ns=0)
    ts = np.linspace(0.0, plan.duration_s, 2001)
    qs = np.array([plan.at(int(t * 1e9))[0] for t in ts])
    speed = np.abs(np.diff(qs, axis=0)) / np.diff(ts)[:, None]
    assert speed.max() == pytest.approx(0.3, rel=0.01)
    assert np.allclose(qs[-1], q1) and plan.at(int(plan.duration_s * 1e9) + 1)[1]
    assert speed[0].max() < 0.01 and speed[-1].max() < 0.01  # starts and ends at rest


def test_home_needs_confirmation_then_moves_home_within_the_speed_limit(
    server: RunningServer, moved_away: HandStreamer
) -> None:
    home = home_q(get_setup("panda").spec)
    away = q_of(server)
    assert np.abs(away - home).max() > 0.05, "the operator did not move the arm"
    refused = server.post("/api/robot/home")
    assert refused.status_code == 400
    assert refused.json()["error"]["code"] == "confirm_required"
    assert np.allclose(q_of(server), away, atol=2e-3), "an unconfirmed home moved the robot"

    assert server.post("/api/robot/home", {"confirm": True}).status_code == 200
    samples: list[tuple[float, np.ndarray]] = []
    deadline = time.monotonic() + 15.0
    saw_homing = False
    while time.monotonic() < deadline:
        st = server.status()
        saw_homing |= st["robot"]["homing"]
        # The robot's own clock (sim time): request latency on a busy machine does not blur it.
        samples.append((st["robot"]["robot_time_s"], np.array(st["robot"]["q"])))
        if saw_homing and not st["robot"]["homing"]:
            break
        time.sleep(0.05)
    assert saw_homing, "status never showed the Home motion"
    time.sleep(0.5)
    assert np.abs(q_of(server) - home).max() < 0.01, "Home did not end at the home configuration"
    t = np.array([s[0] for s in samples])
    q = np.array([s[1] for s in samples])
    keep = np.concatenate([[True], np.diff(t) > 0.02])  # distinct measurements ≥ 20 ms apart
    t, q = t[keep], q[keep]
    speed = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    # The sim's PD lags its target a little: 30 % margin.
    assert speed.max() < HOME_SPEED * 1.3, f"joint speed {speed.max():.3f} rad/s during Home"
    assert server.status()["teleop"]["state"] == "paused"


def test_estop_during_home_stops_the_robot_where_it_is(
    server: RunningServer, moved_away: HandStreamer
) -> None:
    assert server.post("/api/robot/home", {"confirm": True}).status_code == 200
    time.sleep(0.8)  # mid-motion
    assert server.status()["robot"]["homing"]
    assert server.post("/api/estop").status_code == 200
    time.sleep(0.15)
    q_stopped = q_of(server)
    time.sleep(1.0)
    assert np.abs(q_of(server) - q_stopped).max() < 3e-3, "the robot kept moving after e-stop"
    st = server.status()
    assert not st["robot"]["homing"] and st["teleop"]["state"] == "estopped"
    refused = server.post("/api/robot/home", {"confirm": True})
    assert refused.status_code == 409 and refused.json()["error"]["code"] == "estopped"


def test_halt_holds_the_sim_where_it_is_instead_of_finishing_the_command() -> None:
    sim = get_setup("panda").make_sim()
    q_home = sim.state().q.copy()
    far = q_home[:7] + 0.5
    sim.command(RobotCommand(arm_q={"right": far}, grippers={}))
    sim.step(50)  # 0.1 s of a 0.5 rad move
    sim.halt()
    q_halted = sim.state().q.copy()
    sim.step(1000)  # 2 s later
    assert np.abs(sim.state().q[:7] - q_halted[:7]).max() < 0.02
    assert np.abs(sim.state().q[:7] - far).max() > 0.3, "the halted robot went on to the target"


def test_status_reports_the_backend_health_and_sim_capability(server: RunningServer) -> None:
    robot = server.status()["robot"]
    assert robot["backend"] == "sim" and robot["simulated"] is True
    health = robot["health"]
    assert health["ok"] and health["connected"] and not health["fault"]
    assert "robot_time_s" in robot and len(robot["q"]) == 7


def test_a_backend_the_setup_does_not_have_is_a_one_line_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--backend", "nosuch", "--http"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--backend" in lines[0] and "sim" in lines[0], proc.stderr


def test_sim_velocities_are_measured() -> None:
    sim = get_setup("panda").make_sim()
    sim.command(RobotCommand(arm_q={"right": sim.state().q[:7] + 0.3}, grippers={}))
    sim.step(25)
    state = sim.state()
    assert state.dq.shape == (7,) and np.abs(state.dq).max() > 0.05
    assert state.robot_time_s == pytest.approx(25 * float(sim.model.opt.timestep), rel=1e-6)
    assert isinstance(sim.model, mujoco.MjModel)
