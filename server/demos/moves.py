"""What a scripted operator does with its hands: move an end effector to a point, close a pinch,
turn a wrist; each by moving the operator's synthetic hands (server/demos/operator.py) while it
watches the robot in the server's status, as a person watches the robot.

Every function takes a `Server`: a running server's REST door (server/demos/live.py, or the
tests' own launcher).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from retarget.arm import ClutchedArmMapper
from retarget.transforms import mat_to_quat, quat_to_mat
from server.demos.operator import HandStreamer

FORWARD = np.array([0.0, 0.0, -1.0])  # WebXR: the operator's forward at head yaw 0
LEFT = np.array([-1.0, 0.0, 0.0])
UP = np.array([0.0, 1.0, 0.0])


class Reply(Protocol):
    @property
    def status_code(self) -> int: ...

    @property
    def text(self) -> str: ...

    def json(self) -> Any: ...


class Server(Protocol):
    """A running xrteach server as a script drives it: its status and its REST calls."""

    ws_url: str

    def status(self) -> dict[str, Any]: ...

    def get(self, path: str) -> Reply: ...

    def post(self, path: str, json: object | None = None) -> Reply: ...


class DemoFailed(AssertionError):
    """The scripted operator could not do a step (the robot did not get there, a call was
    refused). An AssertionError: a test that runs a demonstrator fails as on any assertion."""


def wait_for(predicate: Callable[[], bool], timeout: float = 3.0, interval: float = 0.05) -> bool:
    """Poll `predicate` until it holds or `timeout` [s] passes; it is asked once more at the end,
    so a wait that was descheduled past its deadline still sees the last state."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


def ee(server: Server, arm: str = "right") -> np.ndarray:
    return np.array(server.status()["robot"]["end_effectors"][arm]["position"])


def ee_rotation(server: Server, arm: str = "right") -> np.ndarray:
    return quat_to_mat(server.status()["robot"]["end_effectors"][arm]["wxyz"])


def tips(server: Server, hand: str = "right") -> dict[str, np.ndarray]:
    raw = server.status()["robot"]["fingertips"][hand]
    return {f: np.array(p) for f, p in raw.items()}


def task_objects(server: Server) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The task's objects now: name → (position [m], wxyz), from the status."""
    task = server.status()["robot"]["task"]
    wxyz = task.get("object_wxyz", {})
    return {
        name: (np.array(p), np.array(wxyz.get(name, (1.0, 0.0, 0.0, 0.0))))
        for name, p in task["objects"].items()
    }


def yaw_of(wxyz: np.ndarray) -> float:
    """The heading about world z of a body turned by `wxyz` [rad]."""
    R = quat_to_mat(wxyz)
    return float(np.arctan2(R[1, 0], R[0, 0]))


def control_state(server: Server) -> dict[str, object]:
    """What a failed wait reports: teleop state and reason, control errors, input rates."""
    status = server.status()
    return {k: status[k] for k in ("teleop", "control", "input")}


def call(server: Server, path: str, body: object | None = None) -> dict[str, Any]:
    """A REST call that must succeed (else DemoFailed with the server's answer)."""
    r = server.post(path, body)
    if r.status_code != 200:
        raise DemoFailed(f"POST {path} answered {r.status_code}: {r.text}")
    out: dict[str, Any] = r.json()
    return out


def engage(server: Server) -> None:
    if call(server, "/api/teleop/engage")["state"] != "engaged":
        raise DemoFailed(f"engage did not engage: {control_state(server)}")
    time.sleep(0.3)


def ramp(
    streamer: HandStreamer, duration_s: float = 0.6, side: str = "right", **targets: float
) -> None:
    """Move finger parameters (curl, pinch; the left hand has a pinch only) linearly to their
    targets over `duration_s` (blocking)."""
    if side == "left":
        start, set_side = {"pinch": streamer.left_pinch}, streamer.set_left
    else:
        start = {"curl": streamer.right_curl, "pinch": streamer.right_pinch}
        set_side = streamer.set_right
    n = max(1, int(duration_s * 90))
    for i in range(1, n + 1):
        a = i / n
        set_side(**{k: start[k] + a * (v - start[k]) for k, v in targets.items()})
        time.sleep(duration_s / n)


def xr(delta_base: np.ndarray) -> np.ndarray:
    """A displacement in the robot base frame as the operator's wrist moves it (head yaw 0)."""
    return delta_base[0] * FORWARD + delta_base[1] * LEFT + delta_base[2] * UP


def wrist_turn(R_turn_base: np.ndarray) -> np.ndarray:
    """The operator wrist orientation (WebXR wxyz, from the identity it engaged with) that turns
    the end effector by `R_turn_base` (a rotation in the base frame; head yaw 0)."""
    R_base_xr = ClutchedArmMapper().rotation_base_from_xr(0.0)
    return mat_to_quat(R_base_xr.T @ R_turn_base @ R_base_xr)


def turn(
    streamer: HandStreamer, side: str, wxyz: np.ndarray, duration_s: float, *, back: bool = False
) -> None:
    """Turn a wrist from the identity to `wxyz` about one axis over `duration_s` (blocking);
    `back`: from `wxyz` to the identity."""
    w = float(np.clip(wxyz[0], -1.0, 1.0))
    angle, axis = 2.0 * np.arccos(w), np.asarray(wxyz[1:]) / max(1e-9, np.sqrt(1.0 - w * w))
    n = max(1, int(duration_s * 90))
    for i in range(1, n + 1):
        a = angle * ((n - i) / n if back else i / n)
        q = np.array([np.cos(a / 2), *(np.sin(a / 2) * axis)])
        (streamer.set_left if side == "left" else streamer.set_right)(wxyz=q)
        time.sleep(duration_s / n)


# Why the session paused when the scripted operator's own hand stream faltered (its thread
# starved on a loaded machine): stale input, and then its lease released as idle.
INPUT_LOST = ("input stale", "operator disconnected", "tracking lost")


def reengage_if_stale(server: Server) -> bool:
    """Engage again when the session paused because the hand stream faltered, as an operator
    whose tracking dropped out would: the next frame takes the lease back, and the clutch
    re-anchors where the hand and the robot are, so nothing jumps."""
    teleop = server.status()["teleop"]
    if teleop["state"] != "paused" or not str(teleop.get("reason", "")).startswith(INPUT_LOST):
        return False
    if not wait_for(lambda: bool(server.status()["teleop"]["operator_connected"]), timeout=5):
        return False
    engage(server)
    return True


def wait_still(server: Server, arm: str, timeout: float = 3.0) -> None:
    """Until the end effector moved less than 2 mm in 0.2 s (or `timeout`)."""
    deadline = time.monotonic() + timeout
    before = ee(server, arm)
    while time.monotonic() < deadline:
        time.sleep(0.2)
        now = ee(server, arm)
        if np.linalg.norm(now - before) < 0.002:
            return
        before = now


def mover(
    server: Server, streamer: HandStreamer, arm: str = "right", tolerance: float = 0.015
) -> Callable[..., None]:
    """`go(goal, speed=0.15, tolerance=…)`: move `arm`'s end effector to `goal` [m, base frame]
    in a straight line by moving its operator wrist (scale 1; the other wrist still), and wait
    until it is there. Like an operator watching the robot, it corrects once it has stopped
    short: at most twice, by what is left.

    Why: at load 11 a hand sometimes stopped part way (28 % and 68 % along a 21 cm path at
    0.25 and 0.15 m/s; engaged, no IK failure, the input at 43–72 Hz of the 90 sent) and stayed
    there. Likely, not confirmed (its count is not in the status): the jump guard
    (retarget/safety.py, 5 cm or 3 m/s × the time between the frames' arrivals) took frames
    that arrived together after a stall for a leap, held and re-anchored where the hand was."""

    def go(goal: np.ndarray, speed: float = 0.15, tolerance: float = tolerance) -> None:
        there = lambda: bool(np.linalg.norm(ee(server, arm) - goal) < tolerance)  # noqa: E731
        for attempt in range(3):
            start = ee(server, arm)
            delta = goal - start
            duration = max(0.1, float(np.linalg.norm(delta)) / speed)
            if arm == "right":
                streamer.move_right(xr(delta), duration_s=duration)
            else:
                streamer.move_both(np.zeros(3), xr(delta), duration_s=duration)
            if wait_for(there, timeout=3 if attempt < 2 else 5):
                return
            wait_still(server, arm)
            reengage_if_stale(server)
        raise DemoFailed(f"{arm} at {ee(server, arm)}, wanted {goal}; {control_state(server)}")

    return go


def start_operator(server: Server, *, left: bool = False) -> HandStreamer:
    """A fresh scripted operator on `server`'s socket, the session paused at scale 1 and the
    scene reset to its next start."""
    call(server, "/api/teleop/pause")
    call(server, "/api/estop/clear")
    call(server, "/api/sim/reset")
    call(server, "/api/teleop/scale", {"scale": 1.0})
    streamer = HandStreamer(server.ws_url)
    if left:
        streamer.set_left(LEFT_WRIST)
    streamer.start()
    if not wait_for(lambda: server.status()["teleop"]["operator_connected"]):
        streamer.stop()
        raise DemoFailed(f"the operator's socket did not connect: {control_state(server)}")
    return streamer


LEFT_WRIST = (-0.2, 1.2, -0.35)  # where a tracked left hand starts [m, WebXR local-floor]


def rest_hands(streamer: HandStreamer) -> None:
    """Both hands back at their starting poses, open (while paused: nothing moves)."""
    streamer.set_right((0.2, 1.2, -0.35), wxyz=(1.0, 0.0, 0.0, 0.0), pinch=0.0, curl=0.0)
    if streamer.left_wrist is not None:
        streamer.set_left(LEFT_WRIST, wxyz=(1.0, 0.0, 0.0, 0.0), pinch=0.0)
