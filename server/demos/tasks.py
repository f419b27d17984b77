"""The scripted demonstrators, one per task: each plans its path from the start it finds (the
object poses in the status) and drives the robot there with the operator's hands.

A demonstrator runs once the episode's recording has started (the scene reset to the episode's
seed, the session paused); it engages, does the task and returns; the server's success check
says whether it worked. It raises DemoFailed when a step cannot be done.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from server.demos.moves import (
    Server,
    ee,
    engage,
    mover,
    ramp,
    task_objects,
    tips,
    turn,
    wrist_turn,
    yaw_of,
)
from server.demos.operator import HandStreamer


@dataclass(frozen=True)
class Demonstrator:
    run: Callable[[Server, HandStreamer], None]
    left_hand: bool = False  # the operator tracks its left hand too (two arms)
    # How long the server's success may take to show once `run` returned [s].
    settle_s: float = 5.0


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _face_yaw(wxyz: np.ndarray) -> float:
    """A cube's heading folded onto (−45°, 45°]: the turn that lines a gripper up with a face."""
    return float((yaw_of(wxyz) + np.pi / 4) % (np.pi / 2) - np.pi / 4)


GRASP_TOLERANCE = 0.004  # [m] how close to its grasp point a gripper closes


def panda_cube_in_bowl(server: Server, streamer: HandStreamer) -> None:
    """Over the cube, the gripper turned to the cube's faces; down, close, up; over the bowl,
    down, open."""
    objects = task_objects(server)
    (cube, cube_wxyz), (bowl, _) = objects["cube"], objects["bowl"]
    engage(server)
    go = mover(server, streamer)
    hover = np.array([cube[0], cube[1], cube[2] + 0.12])
    go(hover)
    turn(streamer, "right", wrist_turn(_rz(_face_yaw(cube_wxyz))), 0.5)
    # Turning the wrist moves the end effector too (by up to 1.2 cm at a 30° turn: the hand's
    # tracked point is not on the wrist's axis): centre again, closely, before going down. At
    # the mover's 1.5 cm tolerance the gripper closed 1.2 cm off the cube's middle, held it by
    # an edge and dropped it on the way.
    go(hover, tolerance=GRASP_TOLERANCE)
    # The TCP (between the fingertips) 0.5 cm below the cube's middle, the fingertips 1 cm above
    # the table: the pads hold the cube across its middle. 1 cm above its middle, the grip held
    # only its upper half and the cube slipped out on the way to the bowl in 4 of 12 seeds
    # (load 25–30, the hand stream in bursts).
    go(np.array([cube[0], cube[1], cube[2] - 0.005]), speed=0.08, tolerance=GRASP_TOLERANCE)
    ramp(streamer, 0.5, pinch=1.0)  # close on the cube
    time.sleep(0.8)
    go(np.array([cube[0], cube[1], cube[2] + 0.15]), speed=0.08)
    go(np.array([bowl[0], bowl[1], cube[2] + 0.15]), speed=0.1)
    go(np.array([bowl[0], bowl[1], bowl[2] + 0.09]), speed=0.08)
    ramp(streamer, 0.3, pinch=0.0)  # let go


def allegro_cube_flipped(server: Server, streamer: HandStreamer) -> None:
    """The open hand, palm down, puts its middle fingertip 1 cm behind the cube's near face
    (along the cube's own heading), 2 cm above its middle (the cube is 6 cm: 1 cm below its top
    edge), and pushes 8 cm on along that heading: the cube tips over its far bottom edge."""
    cube, cube_wxyz = task_objects(server)["cube"]
    time.sleep(1.1)  # the first second of tracking measures the operator's hand
    engage(server)
    heading = _face_yaw(cube_wxyz)
    along = np.array([np.cos(heading), np.sin(heading), 0.0])
    tip_from_palm = tips(server)["middle"] - ee(server)
    palm = cube - (0.03 + 0.012 + 0.01) * along + [0.0, 0.0, 0.02] - tip_from_palm
    go = mover(server, streamer)
    go(palm + [0.0, 0.0, 0.1])
    go(palm, speed=0.1)
    go(palm + 0.08 * along)  # push
    go(palm + 0.03 * along + [0.0, 0.0, 0.12], speed=0.2)  # and away


DEMONSTRATORS: dict[str, Demonstrator] = {
    "panda/cube_in_bowl": Demonstrator(panda_cube_in_bowl),
    "allegro/cube_flipped": Demonstrator(allegro_cube_flipped),
}
