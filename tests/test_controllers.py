"""Quest controllers as an input: hold-to-move grip, trigger gripper, hand ↔ controller switching.

The control loop runs on the real MuJoCo scenes, ticked by hand with a synthetic clock (the sim is
stepped between ticks), so every number here is deterministic; the socket path is in
tests/test_controllers_server.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from retarget.controller import GripClutch, stick_value, trigger_closure
from retarget.synthetic_hand import head_pose, synthetic_hand
from retarget.transforms import quat_from_axis_angle
from robots.registry import get_setup
from server.config import Settings
from server.control import ControlLoop, ReceivedFrame
from server.inputs import InputSelector
from server.protocol import FrameError, decode_frame, encode_frame
from server.session import Session, TeleopState
from server.slots import LatestSlot
from server.telemetry import Telemetry

FORWARD = np.array([0.0, 0.0, -1.0])  # WebXR: the operator's forward at head yaw 0
RIGHT = np.array([1.0, 0.0, 0.0])
GRIP = np.array([0.2, 1.1, -0.3])


def controller(
    p: np.ndarray,
    wxyz: np.ndarray | None = None,
    *,
    trigger: float = 0.0,
    squeeze: float = 0.0,
    stick: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """A controller section, pose `px py pz qw qx qy qz` then the gamepad values."""
    q = np.array([1.0, 0.0, 0.0, 0.0]) if wxyz is None else wxyz
    return np.concatenate([p, q, [trigger, squeeze, stick[0], stick[1], 0.0, 0.0, 0.0, 0.0]])


class Rig:
    """One setup's sim and control loop, ticked at the control rate on a synthetic clock."""

    def __init__(self, setup: str = "panda", **settings: object) -> None:
        self.robot = get_setup(setup).make_sim()
        self.spec = self.robot.spec
        self.session = Session()
        self.loop = ControlLoop(
            self.robot, self.session, LatestSlot(), Telemetry(), Settings(robot=setup, **settings)
        )
        self.period_ns = int(1e9 / self.spec.control_rate_hz)
        dt = float(self.robot.model.opt.timestep)
        self.physics_steps = max(1, round(1.0 / self.spec.control_rate_hz / dt))
        self.t_ns = 10**9
        self.seq = 0
        self.commanded = 0

    def tick(self, **sections: np.ndarray | None) -> bool:
        self.seq += 1
        self.t_ns += self.period_ns
        data = encode_frame(seq=self.seq, t_ms=self.t_ns / 1e6, head=head_pose(), **sections)
        frame = decode_frame(data)
        received = ReceivedFrame(frame, self.t_ns, self.t_ns)
        if any(s is not None for s in sections.values()):
            self.session.input_seen(self.t_ns)
        commanded = self.loop.step(received, True, self.t_ns)
        self.commanded += commanded
        self.robot.step(self.physics_steps)
        return commanded

    def engage(self, **sections: np.ndarray | None) -> None:
        self.session.operator_changed(True)
        self.tick(**sections)
        self.session.engage(self.t_ns)
        self.tick(**sections)

    def target(self, arm: str = "right") -> np.ndarray:
        return self.loop.targets[arm][0].copy()

    def ee(self, arm: str = "right") -> np.ndarray:
        return self.robot.state().end_effectors[arm].position.copy()

    def closure(self, gripper: str = "right") -> float:
        assert self.loop.last_command is not None
        return self.loop.last_command.grippers[gripper]


@pytest.fixture(scope="module")
def panda() -> Rig:
    return Rig("panda")


def fresh(rig: Rig) -> Rig:
    """Back home, idle, nothing anchored (module-scoped rigs keep their compiled models)."""
    rig.session.pause()
    assert rig.robot.sim is not None
    rig.robot.sim.reset()
    rig.loop.last_command = None
    rig.loop.targets = {}
    rig.loop.inputs = InputSelector(
        rig.loop.inputs.sides, hold_to_move=rig.loop.inputs.hold_to_move
    )
    rig.loop._sides = rig.loop.inputs.current
    rig.loop._side_epochs = {}
    return rig


# -- pure parts -------------------------------------------------------------------------------------
def test_grip_clutch_has_hysteresis() -> None:
    c = GripClutch()
    assert [c.update(v) for v in (0.0, 0.5, 0.6, 0.5, 0.36, 0.34, 0.5, 0.61)] == [
        False, False, True, True, True, False, False, True,
    ]  # fmt: skip


@pytest.mark.parametrize("t", [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0])
def test_trigger_closure_is_proportional(t: float) -> None:
    assert trigger_closure(t) == pytest.approx(t, abs=0.021)
    assert trigger_closure(0.01) == 0.0 and trigger_closure(0.99) == 1.0


def test_thumbstick_dead_zone() -> None:
    assert stick_value(0.1) == 0.0 and stick_value(-0.14) == 0.0
    assert stick_value(1.0) == 1.0 and stick_value(-1.0) == -1.0
    assert 0.0 < stick_value(0.5) < 0.5


@pytest.mark.parametrize(
    ("index", "value", "code"),
    [
        (7, 1.5, "out_of_range"),  # trigger
        (8, -0.1, "out_of_range"),  # squeeze
        (9, 1.2, "out_of_range"),  # thumbstick x
        (12, 2.0, "out_of_range"),  # B/Y
        (7, float("nan"), "non_finite"),
        (8, float("inf"), "non_finite"),
    ],
)
def test_bad_controller_values_are_rejected(index: int, value: float, code: str) -> None:
    c = controller(GRIP)
    c[index] = value
    data = encode_frame(seq=1, t_ms=1.0, right_controller=c)
    with pytest.raises(FrameError) as err:
        decode_frame(data)
    assert err.value.code == code


def test_controller_values_at_their_range_ends_are_accepted() -> None:
    c = controller(GRIP, trigger=1.0, squeeze=0.0, stick=(-1.0, 1.0))
    frame = decode_frame(encode_frame(seq=1, t_ms=1.0, right_controller=c))
    np.testing.assert_allclose(frame.right_controller[7:11], [1.0, 0.0, -1.0, 1.0])


def test_selector_switches_source_and_bumps_the_epoch() -> None:
    sel = InputSelector(("right",))
    hand = synthetic_hand((0.2, 1.2, -0.35))

    def frame(**sections: np.ndarray) -> object:
        return decode_frame(encode_frame(seq=1, t_ms=1.0, **sections))

    a = sel.update(frame(right_hand=hand))["right"]  # type: ignore[arg-type]
    assert a.source == "hand" and a.clutched
    b = sel.update(frame(right_controller=controller(GRIP)))["right"]  # type: ignore[arg-type]
    assert b.source == "controller" and not b.clutched and b.epoch > a.epoch
    c = sel.update(frame(right_controller=controller(GRIP, squeeze=1.0)))["right"]  # type: ignore[arg-type]
    assert c.clutched and c.epoch > b.epoch  # every clutch-in anchors afresh
    # Both tracked (a scripted client): the one already driving keeps the side.
    both = frame(right_hand=hand, right_controller=controller(GRIP, squeeze=1.0))
    assert sel.update(both)["right"].source == "controller"  # type: ignore[arg-type]
    assert sel.update(frame())["right"].source is None  # type: ignore[arg-type]
    assert sel.switches == 1


# -- the control loop on the Panda ------------------------------------------------------------------
def test_grip_held_motion_follows_and_release_holds(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    t0, e0 = rig.target(), rig.ee()
    for i in range(1, 91):  # 10 cm forward over 1 s, grip held
        rig.tick(right_controller=controller(GRIP + 0.1 * FORWARD * i / 90, squeeze=1.0))
    for _ in range(45):
        rig.tick(right_controller=controller(GRIP + 0.1 * FORWARD, squeeze=1.0))
    moved = rig.target() - t0
    np.testing.assert_allclose(moved, [0.10, 0.0, 0.0], atol=0.003)
    np.testing.assert_allclose(rig.ee() - e0, [0.10, 0.0, 0.0], atol=0.01)
    assert rig.loop.inputs.summary()["right"]["clutch"] is True

    # Release: the controller keeps moving (10 cm right), the arm holds.
    held_target, held_ee = rig.target(), rig.ee()
    for i in range(1, 61):
        rig.tick(right_controller=controller(GRIP + 0.1 * FORWARD + 0.1 * RIGHT * i / 60))
    for _ in range(30):
        rig.tick(right_controller=controller(GRIP + 0.1 * FORWARD + 0.1 * RIGHT))
    assert np.linalg.norm(rig.target() - held_target) < 1e-9
    assert np.linalg.norm(rig.ee() - held_ee) < 0.002
    assert rig.session.state is TeleopState.ENGAGED  # released is "hold", not a pause

    # Grip again: it follows from where it is, relative to the new grip pose (no jump).
    start = GRIP + 0.1 * FORWARD + 0.1 * RIGHT
    rig.tick(right_controller=controller(start, squeeze=1.0))
    assert np.linalg.norm(rig.target() - held_target) < 1e-6
    for i in range(1, 46):  # 5 cm up
        rig.tick(right_controller=controller(start + [0, 0.05 * i / 45, 0], squeeze=1.0))
    np.testing.assert_allclose(rig.target() - held_target, [0.0, 0.0, 0.05], atol=0.003)


def test_trigger_closes_the_gripper_proportionally(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    closures, measured = [], []
    for t in np.linspace(0.0, 1.0, 11):
        for _ in range(40):  # the fingers take a moment to get there
            rig.tick(right_controller=controller(GRIP, squeeze=1.0, trigger=float(t)))
        closures.append(rig.closure())
        measured.append(rig.robot.state().grippers["right"])
    np.testing.assert_allclose(closures, np.linspace(0.0, 1.0, 11), atol=0.021)
    assert measured[0] < 0.05 and measured[-1] > 0.9, measured
    assert np.all(np.diff(measured) > -0.01), measured  # closes steadily as the trigger goes in
    assert abs(measured[5] - 0.5) < 0.1, measured


def test_trigger_works_with_the_grip_released(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP))
    rig.tick(right_controller=controller(GRIP, trigger=0.7))
    assert rig.closure() == pytest.approx(trigger_closure(0.7))


@pytest.mark.parametrize("order", ["hand_to_controller", "controller_to_hand"])
def test_switching_input_mid_motion_does_not_jump(panda: Rig, order: str) -> None:
    """Moving forward at 0.1 m/s, the operator picks up the controller (or puts it down): the
    new input is 6 cm away and turned 30°; the end effector must not jump (< 2 mm per tick)."""
    rig = fresh(panda)
    wrist = np.array([0.2, 1.2, -0.35])
    grip_offset = np.array([0.03, -0.05, -0.02])
    tilt = quat_from_axis_angle([1.0, 0.0, 0.0], np.pi / 6)

    def hand(k: int) -> dict[str, np.ndarray]:
        return {"right_hand": synthetic_hand(wrist + 0.1 * FORWARD * k / 90)}

    def ctl(k: int) -> dict[str, np.ndarray]:
        p = wrist + grip_offset + 0.1 * FORWARD * k / 90
        return {"right_controller": controller(p, tilt, squeeze=1.0)}

    first, second = (hand, ctl) if order == "hand_to_controller" else (ctl, hand)
    rig.engage(**first(0))
    targets, ees = [rig.target()], [rig.ee()]
    for k in range(1, 121):
        rig.tick(**(first(k) if k <= 60 else second(k)))
        targets.append(rig.target())
        ees.append(rig.ee())
    steps = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    ee_steps = np.linalg.norm(np.diff(ees, axis=0), axis=1)
    assert steps.max() < 0.002, f"largest target step {steps.max() * 1e3:.2f} mm"
    assert ee_steps.max() < 0.002, f"largest end-effector step {ee_steps.max() * 1e3:.2f} mm"
    # It kept following after the switch: 12 cm over the whole run (minus one settling tick).
    assert targets[-1][0] - targets[0][0] == pytest.approx(0.1333, abs=0.01)
    assert rig.loop.inputs.switches == 1
    assert rig.session.state is TeleopState.ENGAGED


def test_controller_tracking_loss_pauses_and_holds(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    for i in range(1, 31):
        rig.tick(right_controller=controller(GRIP + 0.03 * FORWARD * i / 30, squeeze=1.0))
    commanded = rig.commanded
    rig.tick()  # the controller is no longer tracked (no section, head only)
    assert rig.session.state is TeleopState.PAUSED
    assert "tracking lost" in rig.session.reason
    held = rig.target()
    for _ in range(60):
        rig.tick(right_controller=controller(GRIP + 0.2 * FORWARD, squeeze=1.0))
    assert rig.commanded == commanded, "nothing is commanded while paused"
    assert np.linalg.norm(rig.target() - held) < 1e-9
    assert np.linalg.norm(rig.ee() - held) < 0.002  # at the last target, not following


def test_stale_controller_input_pauses(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    rig.loop.step(None, False, rig.t_ns + rig.session.stale_after_ns + 1)
    assert rig.session.state is TeleopState.PAUSED and "stale" in rig.session.reason


def test_workspace_limit_is_flagged_for_the_haptic_pulse(panda: Rig) -> None:
    rig = fresh(panda)
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    assert rig.loop.inputs.summary()["right"]["at_limit"] is False
    for i in range(1, 121):  # 1.2 m up: far above the workspace box
        rig.tick(right_controller=controller(GRIP + [0, 1.2 * i / 120, 0], squeeze=1.0))
    summary = rig.loop.inputs.summary()["right"]
    assert summary["at_limit"] is True and summary["limit_events"] == 1
    assert rig.target()[2] == pytest.approx(rig.spec.workspace_max[2], abs=1e-6)


def test_session_clutch_mode_follows_without_the_grip() -> None:
    rig = Rig("panda", controller_clutch="session")
    rig.engage(right_controller=controller(GRIP))
    t0 = rig.target()
    for i in range(1, 46):
        rig.tick(right_controller=controller(GRIP + 0.05 * FORWARD * i / 45))
    np.testing.assert_allclose(rig.target() - t0, [0.05, 0.0, 0.0], atol=0.003)


# -- other setups -----------------------------------------------------------------------------------
def test_stretch_thumbstick_drives_the_base_the_way_the_stick_points() -> None:
    rig = Rig("stretch")
    base = rig.spec.arms[0].joint_names.index("base_translate")
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    assert rig.loop.last_command is not None
    q0 = rig.loop.last_command.arm_q["right"][base]
    for _ in range(30):  # move the controller 5 cm to the right: the paper's base mapping
        rig.tick(right_controller=controller(GRIP + 0.05 * RIGHT, squeeze=1.0))
    by_hand = rig.loop.last_command.arm_q["right"][base] - q0
    assert abs(by_hand) == pytest.approx(0.05, abs=0.01)
    q1 = rig.loop.last_command.arm_q["right"][base]
    n = int(rig.spec.control_rate_hz)  # 1 s of full right stick
    for _ in range(n):
        rig.tick(right_controller=controller(GRIP + 0.05 * RIGHT, squeeze=1.0, stick=(1.0, 0.0)))
    by_stick = rig.loop.last_command.arm_q["right"][base] - q1
    assert np.sign(by_stick) == np.sign(by_hand), (by_stick, by_hand)
    assert abs(by_stick) == pytest.approx(0.25, abs=0.03)  # BASE_SPEED × 1 s


def test_dexterous_trigger_closes_the_hand_into_a_power_grasp() -> None:
    rig = Rig("franka-allegro")
    hand = rig.spec.hands[0]
    rig.engage(right_controller=controller(GRIP, squeeze=1.0))
    for _ in range(30):
        rig.tick(right_controller=controller(GRIP, squeeze=1.0, trigger=0.0))
    assert rig.loop.last_command is not None
    open_q = rig.loop.last_command.hand_q[hand.name].copy()
    for _ in range(60):
        rig.tick(right_controller=controller(GRIP, squeeze=1.0, trigger=0.5))
    half_q = rig.loop.last_command.hand_q[hand.name].copy()
    for _ in range(60):
        rig.tick(right_controller=controller(GRIP, squeeze=1.0, trigger=1.0))
    closed_q = rig.loop.last_command.hand_q[hand.name].copy()
    # The fingers flex (the sum of the non-thumb joints grows by well over a radian), and a
    # half-pulled trigger is a half-closed hand.
    fingers = [i for i, n in enumerate(hand.joint_names) if "thumb" not in n]
    full = (closed_q - open_q)[fingers].sum()
    half = (half_q - open_q)[fingers].sum()
    assert full > 1.5, closed_q - open_q
    assert 0.2 * full < half < 0.8 * full, (half, full)


def test_bimanual_one_hand_one_controller_each_drive_their_arm() -> None:
    rig = Rig("xarm7-bimanual")
    left_wrist = np.array([-0.2, 1.2, -0.35])

    def sections(k: int, grip: float = 1.0) -> dict[str, np.ndarray]:
        d = 0.05 * FORWARD * k / 45
        return {
            "left_hand": synthetic_hand(left_wrist + d, side="left"),
            "right_controller": controller(GRIP + d, squeeze=grip),
        }

    rig.engage(**sections(0))
    t0 = {arm: rig.target(arm) for arm in ("left", "right")}
    for k in range(1, 46):
        rig.tick(**sections(k))
    for arm in ("left", "right"):
        np.testing.assert_allclose(rig.target(arm) - t0[arm], [0.05, 0.0, 0.0], atol=0.004)
    summary = rig.loop.inputs.summary()
    assert summary["left"]["source"] == "hand" and summary["right"]["source"] == "controller"
    # Releasing the right grip holds the right arm only.
    t1 = {arm: rig.target(arm) for arm in ("left", "right")}
    for k in range(46, 91):
        rig.tick(**sections(k, grip=0.0))
    np.testing.assert_allclose(rig.target("left") - t1["left"], [0.05, 0.0, 0.0], atol=0.004)
    assert np.linalg.norm(rig.target("right") - t1["right"]) < 1e-9


def test_joint_limit_monitor_flags_joints_within_two_percent_of_their_range() -> None:
    from server.inputs import JointLimitMonitor

    setup = get_setup("panda")
    model = setup.spec.kinematic_model()
    monitor = JointLimitMonitor(setup.spec, model)
    arm = setup.spec.arms[0]
    q = np.array(arm.home_q)
    assert not monitor.near_limit(arm.name, q)
    j = model.joint(arm.joint_names[3])
    lo, hi = model.jnt_range[j.id]
    q[3] = hi - 0.01 * (hi - lo)
    assert monitor.near_limit(arm.name, q)
    q[3] = hi - 0.03 * (hi - lo)
    assert not monitor.near_limit(arm.name, q)
