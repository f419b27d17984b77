"""Named robot setups: `xrteach serve --robot NAME` picks one."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from robots.base import DriverRequest, Robot
from robots.spec import RobotSpec

if TYPE_CHECKING:
    from robots.scene_tasks import SceneTask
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
    # the worker, a driver): the first driver is then the default backend. Called with no
    # argument it builds the scene with its default task; a setup with `tasks` also takes
    # `task=` one of them and `seed=` its first start (robots/scene_tasks.py).
    make_sim: Callable[..., MujocoSim] | None
    drivers: Mapping[str, DriverFactory] = field(default_factory=dict)
    # Extra lines `xrteach robots` prints under the setup (libero: its suites and tasks).
    details: Callable[[], list[str]] | None = None
    # The scene's named tasks with success checks (robots/scene_tasks.py); the first is the
    # default, `--task NAME` picks another.
    tasks: tuple[SceneTask, ...] = ()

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

    def task(self, text: str) -> SceneTask | None:
        """The task `--task text` names: its name (`allegro/peg_lift`), the name without the
        setup (`peg_lift`) or its language; "" is the default (the first). None: no tasks."""
        if not self.tasks:
            if text.strip():
                raise UnknownTask(self.spec.setup, text, ())
            return None
        wanted = " ".join(text.lower().split())
        if not wanted:
            return self.tasks[0]
        for t in self.tasks:
            if wanted in (t.name.lower(), t.name.lower().partition("/")[2], t.language.lower()):
                return t
        raise UnknownTask(self.spec.setup, text, tuple(t.name for t in self.tasks))

    def sim_for(self, task: str = "", seed: int | None = None) -> MujocoSim:
        """Our simulation of the setup with the task `--task task` names (raises UnknownTask),
        its objects placed from `seed`."""
        assert self.make_sim is not None
        chosen = self.task(task)
        return self.make_sim() if chosen is None else self.make_sim(task=chosen, seed=seed)

    def task_lines(self) -> list[str]:
        """Lines for `xrteach robots`: the setup's tasks, the default first."""
        return [
            f"    task {t.name:26s} {t.language}" + ("  (default)" if i == 0 else "")
            for i, t in enumerate(self.tasks)
        ]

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


class UnknownTask(ValueError):
    def __init__(self, setup: str, task: str, known: tuple[str, ...]) -> None:
        super().__init__(task)
        self.setup, self.task, self.known = setup, task, known

    def __str__(self) -> str:
        if not self.known:
            return f"setup {self.setup!r} has no tasks of ours, so no {self.task!r}"
        return (
            f"setup {self.setup!r} has no task {self.task!r}; its tasks: "
            f"{', '.join(self.known)} (the first is the default; see `xrteach robots`)"
        )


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


def _panda_sim(task: SceneTask | None = None, seed: int | None = None) -> MujocoSim:
    from robots import panda
    from robots.sim import MujocoSim

    scene = panda.build_scene()
    return MujocoSim(panda.SPEC, scene, _franka_hand(), task=task or panda.TASKS[0], seed=seed)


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


def _allegro_sim(task: SceneTask | None = None, seed: int | None = None) -> MujocoSim:
    from robots import allegro
    from robots.sim import MujocoSim

    return MujocoSim(
        allegro.SPEC, allegro.build_scene(), {}, task=task or allegro.TASKS[0], seed=seed
    )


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


def _xarm_bimanual_sim(task: SceneTask | None = None, seed: int | None = None) -> MujocoSim:
    from robots import xarm_bimanual as xb
    from robots.sim import MujocoSim

    grippers = {side: _xarm_gripper(f"{side}/") for side in ("left", "right")}
    return MujocoSim(xb.SPEC, xb.build_scene(), grippers, task=task or xb.TASKS[0], seed=seed)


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
        "panda": Setup(spec=panda.SPEC, make_sim=_panda_sim, tasks=panda.TASKS),
        "fr3": Setup(spec=fr3.SPEC, make_sim=_fr3_sim, drivers={"franka": fr3.make_franka}),
        "franka-allegro": Setup(spec=arm_hand.FRANKA_SPEC, make_sim=_franka_allegro_sim),
        "kinova-allegro": Setup(spec=arm_hand.KINOVA_SPEC, make_sim=_kinova_allegro_sim),
        "xarm7": Setup(spec=xarm7.SPEC, make_sim=_xarm7_sim, drivers={"xarm": _xarm7_driver}),
        "xarm7-bimanual": Setup(
            spec=xarm_bimanual.SPEC,
            make_sim=_xarm_bimanual_sim,
            drivers={"xarm": _xarm_bimanual_driver},
            tasks=xarm_bimanual.TASKS,
        ),
        "stretch": Setup(spec=stretch.SPEC, make_sim=_stretch_sim),
        "allegro": Setup(spec=allegro.SPEC, make_sim=_allegro_sim, tasks=allegro.TASKS),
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
