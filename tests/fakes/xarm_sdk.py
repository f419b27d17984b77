"""A fake xArm7 at the boundary of UFACTORY's xarm-python-sdk (there is no xArm simulator).

`FakeXArmAPI` has the methods and properties of `xarm.wrapper.XArmAPI` that the driver uses, with
the SDK's signatures (tests/test_xarm.py checks them against the installed SDK with `inspect`), its
units (degrees unless `is_radian`), and its return codes, read from the SDK's source
(xarm/x3/base.py, xarm.py, gripper.py, decorator.py; v1.18.4):

- every call on a closed connection returns -1 (a getter: `(-1, 'xArm is not connect')`);
- `set_servo_angle_j` checks the joint limits first (-8, 0.1° tolerance, XCONF's XARM7_X4
  limits), then returns the controller's verdict: 1 with an error, 9 if the arm is not ready
  (stopped or not enabled), else 0;
- `set_mode`, `set_state`, `motion_enable`, getters map the controller's 1 / 2 / 9 to 0, so only
  the error code tells the caller that an error is present;
- `get_gripper_position` returns a bare 102 (END_EFFECTOR_HAS_FAULT), not a tuple, when the
  gripper has an error; `set_gripper_position` returns 102 then too;
- `connect` raises `Exception('connect socket failed')` when nothing answers, and (as the SDK's
  SocketPort does) sets `socket.setdefaulttimeout(1)` for the whole process.

Controller behaviour that the SDK leaves to the robot is modelled after its docstrings and
examples: `set_mode` takes effect at the next `set_state(0)`; an error stops the arm (state 4)
and `clean_error` leaves it stopped until `motion_enable(True)` + `set_state(0)`; `set_state(4)`
stops at once. Joints track the servo target first-order (τ = 30 ms) at ≤ 180 °/s, advanced by
wall-clock time at every call; the gripper moves at 850 pulses per 0.4 s at 5000 r/min.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from xarm.core.config.x_config import XCONF
from xarm.x3.code import APIState

JOINT_LIMITS = XCONF.Robot.JOINT_LIMITS[7][XCONF.Robot.Type.XARM7_X4]  # [rad]
TOLERANCE = math.radians(0.1)
NOT_CONNECTED = APIState.NOT_CONNECTED  # -1
NOT_CONNECTED_GET = (APIState.NOT_CONNECTED, "xArm is not connect")
HAS_ERROR = XCONF.UxbusState.ERR_CODE  # 1
STATE_NOT_READY = XCONF.UxbusState.STATE_NOT_READY  # 9
OUT_OF_RANGE = APIState.OUT_OF_RANGE  # -8
GRIPPER_FAULT = APIState.END_EFFECTOR_HAS_FAULT  # 102


@dataclass
class Call:
    t_ns: int
    name: str
    args: tuple[Any, ...]
    kwargs: dict[str, Any] = field(default_factory=dict)


class FakeXArm:
    """The robot side of one xArm7 with the xArm Gripper: what the controller would do."""

    def __init__(
        self,
        q0: tuple[float, ...] = (0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0),
        *,
        axis: int = 7,
        version: tuple[int, int, int] = (2, 5, 103),
        tau_s: float = 0.03,
        max_speed: float = math.pi,
    ) -> None:
        self.lock = threading.RLock()
        self.axis = axis
        self.version = version
        self.tau_s = tau_s
        self.max_speed = max_speed
        self.q = np.array(q0, dtype=float)  # [rad]
        self.dq = np.zeros(7)
        self.target = self.q.copy()
        self.mode = 0
        self.pending_mode = 0
        self.state = 4  # powered on, not enabled
        self.enabled = False
        self.error_code = 0
        self.warn_code = 0
        self.sticky_error = False  # e.g. the e-stop button is still pushed in
        self.link_up = True  # the network path to the box
        self.refusals: dict[str, list[int]] = {}
        self.gripper_attached = True
        self.gripper_pos = 850.0  # [pulse]
        self.gripper_target = 850.0
        self.gripper_enabled = False
        self.gripper_speed = 0
        self.gripper_error = 0
        self.calls: list[Call] = []
        self.servo_targets: list[np.ndarray] = []  # every accepted set_servo_angle_j [rad]
        self._t = time.monotonic()

    # -- what tests do to the robot ------------------------------------------------------------
    def inject_error(self, code: int, *, sticky: bool = False) -> None:
        with self.lock:
            self.advance()
            self.error_code, self.sticky_error = code, sticky
            self._stop()

    def release_error(self) -> None:
        with self.lock:
            self.sticky_error = False

    def drop_link(self) -> None:
        with self.lock:
            self.link_up = False
            self._stop()  # the controller stops an arm that lost its client

    def restore_link(self) -> None:
        with self.lock:
            self.link_up = True

    def refuse(self, call: str, code: int, times: int = 1) -> None:
        with self.lock:
            self.refusals.setdefault(call, []).extend([code] * times)

    def calls_named(self, *names: str) -> list[Call]:
        with self.lock:
            return [c for c in self.calls if c.name in names]

    # -- the controller's dynamics ----------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.enabled and self.error_code == 0 and self.state in (0, 1, 2)

    def advance(self) -> None:
        now = time.monotonic()
        dt_total, self._t = now - self._t, now
        steps = max(1, math.ceil(dt_total / 0.002))
        dt = dt_total / steps
        for _ in range(steps):
            if self.ready and self.mode == 1:
                v = np.clip((self.target - self.q) / self.tau_s, -self.max_speed, self.max_speed)
            else:
                v = np.zeros(7)
            self.q = self.q + v * dt
            self.dq = v
            if self.gripper_enabled and self.gripper_error == 0:
                rate = 850.0 / 0.4 * self.gripper_speed / 5000.0  # [pulse/s]
                step = float(np.clip(self.gripper_target - self.gripper_pos, -rate * dt, rate * dt))
                self.gripper_pos += step
        if self.ready and self.mode == 1:
            self.state = 1 if np.abs(self.target - self.q).max() > 1e-4 else 2

    def _stop(self) -> None:
        self.target = self.q.copy()
        self.dq = np.zeros(7)
        self.state = 4


class FakeXArmAPI:
    """`xarm.wrapper.XArmAPI` for one `FakeXArm` (see the module docstring)."""

    def __init__(
        self,
        robot: FakeXArm | None,
        port: Any = None,
        is_radian: bool = False,
        do_not_open: bool = False,
    ) -> None:
        self._robot = robot
        self._port = port
        self._is_radian = is_radian
        self._open = False
        if not do_not_open:
            self.connect()

    # -- plumbing -------------------------------------------------------------------------------
    def _log(self, name: str, *args: Any, **kwargs: Any) -> FakeXArm | None:
        r = self._robot
        if r is None:
            return None
        with r.lock:
            r.calls.append(Call(time.monotonic_ns(), name, args, kwargs))
            r.advance()
        return r

    def _refused(self, r: FakeXArm, name: str) -> int:
        codes = r.refusals.get(name)
        return codes.pop(0) if codes else 0

    def _deg(self, rad: np.ndarray, is_radian: bool | None) -> list[float]:
        radian = self._is_radian if is_radian is None else is_radian
        return [float(f"{(x if radian else math.degrees(x)):.6f}") for x in rad]

    # -- connection -----------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        r = self._robot
        return self._open and r is not None and r.link_up

    @property
    def default_is_radian(self) -> bool:
        return self._is_radian

    def connect(
        self,
        port: str | None = None,
        baudrate: int | None = None,
        timeout: float | None = None,
        axis: int | None = None,
        **kwargs: Any,
    ) -> None:
        self._log("connect", port=port)
        if self.connected:
            return
        socket.setdefaulttimeout(1)  # as the SDK's SocketPort does
        if self._robot is None or not self._robot.link_up:
            raise Exception("connect socket failed")
        self._open = True

    def disconnect(self) -> None:
        self._log("disconnect")
        self._open = False

    # -- reported values ----------------------------------------------------------------------------
    @property
    def axis(self) -> int:
        return self._robot.axis if self._robot else 7

    @property
    def version_number(self) -> tuple[int, int, int]:
        return self._robot.version if self._robot else (0, 0, 0)

    @property
    def error_code(self) -> int:
        return self._robot.error_code if self._robot else 0

    @property
    def warn_code(self) -> int:
        return self._robot.warn_code if self._robot else 0

    @property
    def state(self) -> int:
        return self._robot.state if self._robot else 4

    @property
    def mode(self) -> int:
        return self._robot.mode if self._robot else 0

    # -- arm state calls ------------------------------------------------------------------------
    def motion_enable(self, enable: bool = True, servo_id: int | None = None) -> int:
        r = self._log("motion_enable", enable, servo_id=servo_id)
        if not self.connected or r is None:
            return NOT_CONNECTED
        with r.lock:
            if r.error_code == 0 or not r.sticky_error:
                r.enabled = bool(enable)
            return self._refused(r, "motion_enable")

    def set_mode(self, mode: int = 0, detection_param: int = 0) -> int:
        r = self._log("set_mode", mode, detection_param=detection_param)
        if not self.connected or r is None:
            return NOT_CONNECTED
        with r.lock:
            r.pending_mode = int(mode)
            return self._refused(r, "set_mode")

    def set_state(self, state: int = 0) -> int:
        r = self._log("set_state", state)
        if not self.connected or r is None:
            return NOT_CONNECTED
        with r.lock:
            code = self._refused(r, "set_state")
            if code:
                return code
            if state == 0:
                if r.enabled and r.error_code == 0:
                    r.mode = r.pending_mode
                    r.state = 2
                    r.target = r.q.copy()
            elif state in (4, 6):
                r._stop()
            elif state == 3:
                r.state = 3
            return 0

    def get_state(self) -> tuple[int, Any]:
        r = self._log("get_state")
        if not self.connected or r is None:
            return NOT_CONNECTED_GET
        return 0, r.state

    def get_err_warn_code(self, show: bool = False, lang: str = "en") -> tuple[int, Any]:
        r = self._log("get_err_warn_code")
        if not self.connected or r is None:
            return NOT_CONNECTED_GET
        return 0, [r.error_code, r.warn_code]

    def clean_error(self) -> int:
        r = self._log("clean_error")
        if not self.connected or r is None:
            return NOT_CONNECTED
        with r.lock:
            if not r.sticky_error:
                r.error_code = 0  # the arm stays stopped: motion_enable + set_state(0) next
            return 0

    def clean_warn(self) -> int:
        r = self._log("clean_warn")
        if not self.connected or r is None:
            return NOT_CONNECTED
        r.warn_code = 0
        return 0

    def emergency_stop(self) -> None:
        self.set_state(4)

    # -- joints -----------------------------------------------------------------------------------
    def set_servo_angle_j(
        self,
        angles: list[float],
        speed: float | None = None,
        mvacc: float | None = None,
        mvtime: float | None = None,
        is_radian: bool | None = None,
        **kwargs: Any,
    ) -> int:
        r = self._log("set_servo_angle_j", list(angles), is_radian=is_radian)
        if not self.connected or r is None:
            return NOT_CONNECTED
        radian = self._is_radian if is_radian is None else is_radian
        rad = np.array([a if radian else math.radians(a) for a in angles], dtype=float)
        for i, (lo, hi) in enumerate(JOINT_LIMITS):
            if rad[i] < lo - TOLERANCE or rad[i] > hi + TOLERANCE:
                return OUT_OF_RANGE
        with r.lock:
            code = self._refused(r, "set_servo_angle_j")
            if code:
                return code
            if r.error_code:
                return HAS_ERROR
            if not r.ready:
                return STATE_NOT_READY
            if r.mode == 1:
                r.target = rad
                r.servo_targets.append(rad)
            return 0

    def get_servo_angle(
        self, servo_id: int | None = None, is_radian: bool | None = None, is_real: bool = False
    ) -> tuple[int, Any]:
        r = self._log("get_servo_angle")
        if not self.connected or r is None:
            return NOT_CONNECTED_GET
        return 0, self._deg(r.q, is_radian)

    def get_joint_states(self, is_radian: bool | None = None, num: int = 3) -> tuple[int, Any]:
        r = self._log("get_joint_states", is_radian=is_radian, num=num)
        if not self.connected or r is None:
            return NOT_CONNECTED_GET
        with r.lock:
            code = self._refused(r, "get_joint_states")
            result = [self._deg(r.q, is_radian)]
            if num >= 2:
                result.append(self._deg(r.dq, is_radian))
            if num >= 3:
                result.append([0.0] * 7)
            return code, result

    # -- the xArm Gripper ------------------------------------------------------------------------
    def _gripper_call(self, name: str, *args: Any, **kwargs: Any) -> tuple[FakeXArm | None, int]:
        r = self._log(name, *args, **kwargs)
        if not self.connected or r is None:
            return None, NOT_CONNECTED
        if not r.gripper_attached:
            return None, XCONF.UxbusState.ERR_TOUT  # no Modbus reply
        return r, self._refused(r, name)

    def set_gripper_enable(self, enable: bool, **kwargs: Any) -> int:
        r, code = self._gripper_call("set_gripper_enable", enable)
        if r is None or code:
            return code
        r.gripper_enabled = bool(enable) and r.gripper_error == 0
        return 0

    def set_gripper_mode(self, mode: int, **kwargs: Any) -> int:
        _, code = self._gripper_call("set_gripper_mode", mode)
        return code

    def set_gripper_speed(self, speed: int, **kwargs: Any) -> int:
        r, code = self._gripper_call("set_gripper_speed", speed)
        if r is None or code:
            return code
        r.gripper_speed = int(speed)
        return 0

    def set_gripper_position(
        self,
        pos: float,
        wait: bool = False,
        speed: int | None = None,
        auto_enable: bool = False,
        timeout: float | None = None,
        **kwargs: Any,
    ) -> int:
        r, code = self._gripper_call("set_gripper_position", pos, wait=wait)
        if r is None or code:
            return code
        if r.gripper_error:
            return GRIPPER_FAULT
        r.gripper_target = float(np.clip(pos, 0, 850))
        return 0

    def get_gripper_position(self, **kwargs: Any) -> int | tuple[int, Any]:
        r, code = self._gripper_call("get_gripper_position")
        if code == NOT_CONNECTED:
            return NOT_CONNECTED_GET
        if r is None or code:
            return code, None
        if r.gripper_error:
            return GRIPPER_FAULT  # a bare int, as the SDK returns it
        return 0, int(r.gripper_pos)

    def get_gripper_err_code(self, **kwargs: Any) -> tuple[int, Any]:
        r, code = self._gripper_call("get_gripper_err_code")
        if code == NOT_CONNECTED:
            return NOT_CONNECTED_GET
        if r is None or code:
            return code, 0
        return 0, r.gripper_error

    def clean_gripper_error(self, **kwargs: Any) -> int:
        r, code = self._gripper_call("clean_gripper_error")
        if r is None or code:
            return code
        r.gripper_error = 0
        r.gripper_enabled = False  # re-enabled by set_gripper_enable(True)
        return 0


class FakeNetwork:
    """The control boxes on the lab network, by IP; `api_factory` stands in for `XArmAPI`."""

    def __init__(self) -> None:
        self.robots: dict[str, FakeXArm] = {}
        self.apis: list[FakeXArmAPI] = []

    def add(self, host: str, robot: FakeXArm | None = None) -> FakeXArm:
        self.robots[host] = robot or FakeXArm()
        return self.robots[host]

    def api_factory(
        self,
        port: str | None = None,
        is_radian: bool = False,
        do_not_open: bool = False,
        **kwargs: Any,
    ) -> FakeXArmAPI:
        """Has `XArmAPI(port, is_radian, do_not_open, **kwargs)`'s signature."""
        api = FakeXArmAPI(self.robots.get(port or ""), port, is_radian, do_not_open)
        self.apis.append(api)
        return api
