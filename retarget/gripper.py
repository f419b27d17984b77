"""Pinch-driven gripper: thumb–index distance with hysteresis, continuous or toggle."""

from __future__ import annotations

from typing import Literal

GripperMode = Literal["continuous", "toggle"]


class PinchGripper:
    """Turns pinch distances [m] into a gripper closure 0 (open) … 1 (closed).

    Hysteresis: the pinch counts as closed below `close_below` and open again only above
    `open_above`, so tracking noise around one threshold never flickers the gripper.
    - `continuous`: the width follows the pinch (fully open at `full_open_at`), and a closed pinch
      latches the gripper fully shut until the fingers part beyond `open_above`;
    - `toggle`: each new pinch flips the gripper (the reference system's behaviour).
    """

    def __init__(
        self,
        mode: GripperMode = "continuous",
        *,
        close_below: float = 0.02,
        open_above: float = 0.04,
        full_open_at: float = 0.08,
    ) -> None:
        if not 0 < close_below < open_above < full_open_at:
            raise ValueError("need 0 < close_below < open_above < full_open_at")
        self.mode: GripperMode = mode
        self.close_below = close_below
        self.open_above = open_above
        self.full_open_at = full_open_at
        self.pinched = False
        self.toggled_closed = False

    def update(self, distance: float) -> float:
        was_pinched = self.pinched
        if self.pinched:
            self.pinched = distance < self.open_above
        else:
            self.pinched = distance < self.close_below
        if self.mode == "toggle":
            if self.pinched and not was_pinched:
                self.toggled_closed = not self.toggled_closed
            return 1.0 if self.toggled_closed else 0.0
        if self.pinched:
            return 1.0
        span = self.full_open_at - self.close_below
        return min(1.0, max(0.0, (self.full_open_at - distance) / span))
