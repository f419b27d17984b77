"""Loading MuJoCo Menagerie models through the `mujoco-menagerie` package."""

from __future__ import annotations

import os

import mujoco


class ModelUnavailable(RuntimeError):
    """A Menagerie model could not be found or downloaded."""


def load_spec(robot: str, entry: str) -> mujoco.MjSpec:
    """The MjSpec of one Menagerie entry (e.g. `franka_emika_panda`, `panda`)."""
    import mujoco_menagerie

    try:
        return mujoco_menagerie.get(robot).spec(entry)
    except Exception as exc:  # the package raises several kinds (download, missing file)
        root = os.environ.get("MENAGERIE_ROOT")
        where = f"MENAGERIE_ROOT={root}" if root else "the mujoco-menagerie download"
        raise ModelUnavailable(
            f"could not load Menagerie model {robot}/{entry} from {where}: {exc}. "
            "On a machine without internet, set MENAGERIE_ROOT to a local Menagerie checkout."
        ) from exc
