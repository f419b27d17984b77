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


def _setups() -> dict[str, Setup]:
    from robots import panda

    return {"panda": Setup(spec=panda.SPEC, make_sim=_panda_sim)}


def setup_names() -> list[str]:
    return list(_setups())


def get_setup(name: str) -> Setup:
    setups = _setups()
    if name not in setups:
        raise UnknownSetup(name)
    return setups[name]
