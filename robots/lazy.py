"""Lazy re-exports for the packages' `__init__` (PEP 562): a public name is imported on first use.

It lives in `robots`, the lowest layer (`retarget` and `server` import it), so that importing one
submodule (a LIBERO sibling, the hand model) never loads MuJoCo scenes, mink or FastAPI.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, where: Mapping[str, tuple[str, ...]]) -> Callable[[str], Any]:
    """A module `__getattr__` for `package`: `where` maps a module to the names it exports."""
    module_of = {name: module for module, names in where.items() for name in names}

    def __getattr__(name: str) -> Any:
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    return __getattr__
