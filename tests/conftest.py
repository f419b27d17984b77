"""Shared fixtures: Menagerie on offline machines, and a real server on a free loopback port."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.tools.launch import REPO, RunningServer, free_port, start_server

__all__ = ["REPO", "RunningServer", "free_port", "start_server", "stop_server"]

_shared = REPO.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _shared.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
os.environ.setdefault("MUJOCO_GL", "egl")


def stop_server(server: RunningServer) -> None:
    server.stop()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    srv = start_server(Path(tmp_path_factory.mktemp("server")))
    yield srv
    srv.stop()


# -- which tests run together (docs/testing.md) -------------------------------------------------
# `make test` runs the tests of these modules on two workers at once (pytest-xdist, marker
# `parallel`), then every other test alone (`-m "not parallel"`). Listed only once checked: no
# assertion on time (a rate, a latency, a deadline, a stream at 90 Hz) that another test beside
# it could make fail. A module not listed, a new one included, runs alone: slower, never flaky.
# One test of a listed module that must run alone is marked `@pytest.mark.alone`.
PARALLEL_MODULES = frozenset(
    {
        "test_arm_mapping",
        "test_cli",
        "test_controllers",
        "test_crafted_files",
        "test_dexterous",
        "test_export",
        "test_gripper",
        "test_hand_model",
        "test_ik",
        "test_ik_qp",
        "test_lerobot_layout",
        "test_messages",
        "test_motion_safety",
        "test_packages",
        "test_protocol",
        "test_session",
        "test_telemetry",
        "test_xarm7_table",
    }
)
# What `make test-fast` leaves out (marker `slow`): modules that start servers, simulators or
# the LIBERO worker, or run for seconds per test. A new module is in the fast loop until listed.
SLOW_MODULES = frozenset(
    {
        "test_access",
        "test_bimanual",
        "test_cli",
        "test_controllers_server",
        "test_core_process",
        "test_crafted_files",
        "test_dashboard",
        "test_dexterous",
        "test_docs",
        "test_faults",
        "test_franka",
        "test_franka_server",
        "test_hardening",
        "test_libero",
        "test_recording",
        "test_recording_durability",
        "test_robot_contract",
        "test_scene_tasks",
        "test_setups",
        "test_soak",
        "test_socket_and_rest_errors",
        "test_stretch",
        "test_teleop_integration",
        "test_twin",
        "test_video",
        "test_xarm",
    }
)


def pytest_configure(config: pytest.Config) -> None:
    for line in (
        "parallel: may run beside other tests on another worker (set from PARALLEL_MODULES)",
        "alone: runs alone even in a module of PARALLEL_MODULES",
        "slow: left out of `make test-fast` (set from SLOW_MODULES, or by hand)",
    ):
        config.addinivalue_line("markers", line)


@pytest.hookimpl(tryfirst=True)  # before `-m` selects on the markers set here
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = getattr(getattr(item, "module", None), "__name__", "").rsplit(".", 1)[-1]
        if module in PARALLEL_MODULES and item.get_closest_marker("alone") is None:
            item.add_marker(pytest.mark.parallel)
        if module in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
