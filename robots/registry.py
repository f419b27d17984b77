"""Named robot setups: `xrteach serve --robot NAME` picks one."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from robots.base import Robot
from robots.spec import RobotSpec


@dataclass(frozen=True)
class Setup:
    spec: RobotSpec
    make_sim: Callable[[], Robot]


class UnknownSetup(KeyError):
    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name

    def __str__(self) -> str:
        return f"unknown robot setup {self.name!r}; known setups: {', '.join(setup_names())}"


def _panda_sim() -> Robot:
    from robots import panda
    from robots.sim import GripperDriver, MujocoSim

    grippers = {
        "right": GripperDriver(
            actuator="actuator8",
            to_ctrl=panda.gripper_ctrl,
            joint="finger_joint1",
            from_q=panda.gripper_closure,
        )
    }
    return MujocoSim(panda.SPEC, panda.build_scene(), grippers)


def _franka_allegro_sim() -> Robot:
    from robots import arm_hand
    from robots.sim import MujocoSim

    return MujocoSim(arm_hand.FRANKA_SPEC, arm_hand.franka_scene(), {})


def _kinova_allegro_sim() -> Robot:
    from robots import arm_hand
    from robots.sim import MujocoSim

    return MujocoSim(arm_hand.KINOVA_SPEC, arm_hand.kinova_scene(), {})


def _allegro_sim() -> Robot:
    from robots import allegro
    from robots.sim import MujocoSim

    return MujocoSim(allegro.SPEC, allegro.build_scene(), {})


def _xarm_bimanual_sim() -> Robot:
    from robots import xarm_bimanual as xb
    from robots.sim import GripperDriver, MujocoSim

    grippers = {
        side: GripperDriver(
            actuator=f"{side}/gripper",
            to_ctrl=xb.gripper_ctrl,
            joint=f"{side}/left_driver_joint",
            from_q=xb.gripper_closure,
        )
        for side in ("left", "right")
    }
    return MujocoSim(xb.SPEC, xb.build_scene(), grippers)


def _stretch_sim() -> Robot:
    from robots import stretch
    from robots.sim import GripperDriver, MujocoSim

    grippers = {
        "right": GripperDriver(
            actuator="gripper",
            to_ctrl=stretch.gripper_ctrl,
            joint="joint_gripper_slide",
            from_q=stretch.gripper_closure,
        )
    }
    return MujocoSim(stretch.SPEC, stretch.build_scene(), grippers)


def _setups() -> dict[str, Setup]:
    from robots import allegro, arm_hand, panda, stretch, xarm_bimanual

    return {
        "panda": Setup(spec=panda.SPEC, make_sim=_panda_sim),
        "franka-allegro": Setup(spec=arm_hand.FRANKA_SPEC, make_sim=_franka_allegro_sim),
        "kinova-allegro": Setup(spec=arm_hand.KINOVA_SPEC, make_sim=_kinova_allegro_sim),
        "xarm7-bimanual": Setup(spec=xarm_bimanual.SPEC, make_sim=_xarm_bimanual_sim),
        "stretch": Setup(spec=stretch.SPEC, make_sim=_stretch_sim),
        "allegro": Setup(spec=allegro.SPEC, make_sim=_allegro_sim),
    }


def setup_names() -> list[str]:
    return list(_setups())


def get_setup(name: str) -> Setup:
    setups = _setups()
    if name not in setups:
        raise UnknownSetup(name)
    return setups[name]
