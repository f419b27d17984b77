"""The robot twin in the headset: scene GLB export and the `XRP1` pose stream (docs/twin.md)."""

from server.twin.poses import MAGIC, PoseEncoder, decode
from server.twin.scene import SceneInfo
from server.twin.service import Twin

__all__ = ["MAGIC", "PoseEncoder", "SceneInfo", "Twin", "decode"]
