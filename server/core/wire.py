"""The core's snapshots and replies as JSON: a closed set of dataclasses, numpy arrays as lists.

Only the types in `_TYPES` can be decoded (no pickle, no class names from the data become
code); an unknown tag is a `WireError`. Tuples keep being tuples, arrays keep dtype and shape.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from robots.base import RobotHealth
from robots.spec import EndEffectorPose, RobotCommand, RobotState, TaskState
from server.control import ControlSnapshot
from server.inputs import SideInput

_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        ControlSnapshot,
        RobotState,
        RobotCommand,
        RobotHealth,
        EndEffectorPose,
        TaskState,
        SideInput,
    )
}


_FIELDS: dict[type, tuple[str, ...]] = {
    cls: tuple(f.name for f in dataclasses.fields(cls)) for cls in _TYPES.values()
}


class WireError(ValueError):
    pass


def to_wire(value: Any) -> Any:
    """JSON-ready form of `value` (dataclasses of `_TYPES`, arrays, dicts, tuples, scalars)."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, np.ndarray):
        return {"@a": value.tolist(), "@d": value.dtype.str, "@s": list(value.shape)}
    names = _FIELDS.get(type(value))
    if names is not None:
        out = {"@t": type(value).__name__}
        for name in names:
            out[name] = to_wire(getattr(value, name))
        return out
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise WireError("wire dicts have string keys")
        return {"@m": {k: to_wire(v) for k, v in value.items()}}
    if isinstance(value, tuple):
        return {"@u": [to_wire(v) for v in value]}
    if isinstance(value, list):
        return [to_wire(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    raise WireError(f"{type(value).__name__} cannot cross to the core")


def from_wire(value: Any) -> Any:
    if isinstance(value, list):
        return [from_wire(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "@a" in value:
        return np.array(value["@a"], dtype=np.dtype(value["@d"])).reshape(value["@s"])
    if "@m" in value:
        return {k: from_wire(v) for k, v in value["@m"].items()}
    if "@u" in value:
        return tuple(from_wire(v) for v in value["@u"])
    tag = value.get("@t")
    cls = _TYPES.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise WireError(f"unknown wire type {tag!r}")
    return cls(**{k: from_wire(v) for k, v in value.items() if k != "@t"})


def dumps(value: Any) -> bytes:
    return json.dumps(to_wire(value), separators=(",", ":")).encode()


def loads(data: bytes) -> Any:
    return from_wire(json.loads(data))
