"""Every package's `__all__` names a real object, and importing a package loads none of them."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = [
    "server",
    "server.cameras",
    "server.dashboard",
    "server.recording",
    "server.twin",
    "robots",
    "robots.drivers",
    "robots.libero",
    "retarget",
]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_public_name_resolves(name: str) -> None:
    package = importlib.import_module(name)
    missing = [n for n in package.__all__ if getattr(package, n, None) is None]
    assert missing == [], f"{name}.__all__ lists names it does not have: {missing}"


def test_importing_a_top_package_loads_no_heavy_module() -> None:
    code = "import server, robots, retarget, sys; print(sorted({'mujoco', 'mink', 'fastapi'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
