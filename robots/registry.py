"""Named robot setups: `xrteach serve --robot NAME` picks one."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from robots.base import DriverRequest, Robot
from robots.spec import RobotSpec

if TYPE_CHECKING:
    from robots.sim import GripperDriver, MujocoSim

DriverFactory = Callable[[DriverRequest], Robot]


@dataclass(frozen=True)
class Setup:
    """A named setup: its spec, its simulation, and the real-robot drivers that can drive it.

    `drivers` maps a `--backend` name to a factory; a factory imports its SDK only when called,
    so a missing extra is an error only for who selects that backend.
    """

    spec: RobotSpec
    # None where no MuJoCo scene of ours stands behind the setup (libero: its simulation is
    # the worker, a driver): the first driver is then the default backend.
    make_sim: Callable[[], MujocoSim] | None
    drivers: Mapping[str, DriverFactory] = field(default_factory=dict)
    # Extra lines `xrteach robots` prints under the setup (libero: its suites and tasks).
    details: Callable[[], list[str]] | None = None

    @property
    def backends(self) -> tuple[str, ...]:
        return (("sim",) if self.make_sim is not None else ()) + tuple(self.drivers)

    @property
    def default_backend(self) -> str:
        return self.backends[0]

    def backend_for(self, requested: str) -> str | None:
        """What `--backend requested` selects: the default "sim" on a setup without a scene of
        ours is its first driver (libero's worker); None when the setup has no such backend."""
        if requested == "sim" and self.make_sim is None:
            return self.default_backend
        return requested if requested in self.backends else None

    def default_robot(self, request: DriverRequest) -> Robot:
        """The robot of the default backend: our sim, or (libero) the first driver."""
        if self.make_sim is not None:
            return self.make_sim()
        return self.drivers[self.default_backend](request)


class UnknownSetup(KeyError):
    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name

    def __str__(self) -> str:
        return f"unknown robot setup {self.name!r}; known setups: {', '.join(setup_names())}"


class UnknownBackend(KeyError):
    def __init__(self, setup: str, backend: str, known: tuple[str, ...]) -> None:
        super().__init__(backend)
        self.setup, self.backend, self.known = setup, backend, known

    def __str__(self) -> str:
        return (
            f"setup {self.setup!r} has no backend {self.backend!r}; it can be driven by: "
            f"{', '.join(self.known)} (see `xrteach robots`)"
        )


def _franka_hand() -> dict[str, GripperDriver]:
    """The Franka Hand of the Panda and FR3 scenes."""
    from robots import panda
    from robots.sim import GripperDriver

    driver = GripperDriver(
        actuator="actuator8",
        to_ctrl=panda.gripper_ctrl,
        joint="finger_joint1",
        from_q=panda.gripper_closure,
    )
    return {"right": driver}


def _panda_sim() -> MujocoSim:
    from robots import panda
    from robots.sim import MujocoSim

    return MujocoSim(panda.SPEC, panda.build_scene(), _franka_hand(), task=panda.TASK)


def _fr3_sim() -> MujocoSim:
    from robots import fr3
    from robots.sim import MujocoSim

    return MujocoSim(fr3.SPEC, fr3.build_scene(), _franka_hand())


def _franka_allegro_sim() -> MujocoSim:
    from robots import arm_hand
    from robots.sim import MujocoSim

    return MujocoSim(arm_hand.FRANKA_SPEC, arm_hand.franka_scene(), {})


def _kinova_allegro_sim() -> MujocoSim:
    from robots import arm_hand
    from robots.sim import MujocoSim

    return MujocoSim(arm_hand.KINOVA_SPEC, arm_hand.kinova_scene(), {})


def _allegro_sim() -> MujocoSim:
    from robots import allegro
    from robots.sim import MujocoSim

    return MujocoSim(allegro.SPEC, allegro.build_scene(), {}, task=allegro.TASK)


def _xarm_gripper(prefix: str) -> GripperDriver:
    from robots import xarm7
    from robots.sim import GripperDriver

    return GripperDriver(
        actuator=f"{prefix}gripper",
        to_ctrl=xarm7.gripper_ctrl,
        joint=f"{prefix}left_driver_joint",
        from_q=xarm7.gripper_closure,
    )


def _xarm7_sim() -> MujocoSim:
    from robots import xarm7
    from robots.sim import MujocoSim

    return MujocoSim(xarm7.SPEC, xarm7.build_scene(), {"right": _xarm_gripper("")})


def _xarm_bimanual_sim() -> MujocoSim:
    from robots import xarm_bimanual as xb
    from robots.sim import MujocoSim

    grippers = {side: _xarm_gripper(f"{side}/") for side in ("left", "right")}
    return MujocoSim(xb.SPEC, xb.build_scene(), grippers, task=xb.TASK)


def _xarm7_driver(request: DriverRequest) -> Robot:
    from robots import xarm7
    from robots.drivers.xarm import XArmDriver

    return XArmDriver.from_request(xarm7.SPEC, request)


def _xarm_bimanual_driver(request: DriverRequest) -> Robot:
    from robots import xarm_bimanual
    from robots.drivers.xarm import XArmDriver

    return XArmDriver.from_request(xarm_bimanual.SPEC, request)


def _stretch_sim() -> MujocoSim:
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


def _xarm7_leap_sim() -> MujocoSim:
    from robots import xarm_leap
    from robots.sim import MujocoSim

    return MujocoSim(xarm_leap.SPEC, xarm_leap.build_scene(), {})


def _libero_robot(request: DriverRequest) -> Robot:
    from robots import libero

    robot: Robot = libero.make_robot(request.options)
    return robot


def _libero_details() -> list[str]:
    from robots.libero.tasks import listing

    return listing()


def _setups() -> dict[str, Setup]:
    from robots import allegro, arm_hand, fr3, libero, panda, stretch, xarm7, xarm_bimanual

    return {
        "panda": Setup(spec=panda.SPEC, make_sim=_panda_sim),
        "fr3": Setup(spec=fr3.SPEC, make_sim=_fr3_sim, drivers={"franka": fr3.make_franka}),
        "franka-allegro": Setup(spec=arm_hand.FRANKA_SPEC, make_sim=_franka_allegro_sim),
        "kinova-allegro": Setup(spec=arm_hand.KINOVA_SPEC, make_sim=_kinova_allegro_sim),
        "xarm7": Setup(spec=xarm7.SPEC, make_sim=_xarm7_sim, drivers={"xarm": _xarm7_driver}),
        "xarm7-bimanual": Setup(
            spec=xarm_bimanual.SPEC,
            make_sim=_xarm_bimanual_sim,
            drivers={"xarm": _xarm_bimanual_driver},
        ),
        "stretch": Setup(spec=stretch.SPEC, make_sim=_stretch_sim),
        "allegro": Setup(spec=allegro.SPEC, make_sim=_allegro_sim),
        "xarm7-leap": Setup(spec=_xarm7_leap_spec(), make_sim=_xarm7_leap_sim),
        "libero": Setup(
            spec=libero.SPEC,
            make_sim=None,
            drivers={"libero": _libero_robot},
            details=_libero_details,
        ),
    }


def _xarm7_leap_spec() -> RobotSpec:
    from robots import xarm_leap

    return xarm_leap.SPEC


def setup_names() -> list[str]:
    return list(_setups())


def get_setup(name: str) -> Setup:
    setups = _setups()
    if name not in setups:
        raise UnknownSetup(name)
    return setups[name]
