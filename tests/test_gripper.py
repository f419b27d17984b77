"""Pinch gripper: hysteresis thresholds, continuous width and toggle mode."""

from __future__ import annotations

import pytest

from retarget.gripper import PinchGripper


def run(g: PinchGripper, distances: list[float]) -> list[float]:
    return [g.update(d) for d in distances]


def test_continuous_closes_below_two_cm_and_opens_only_above_four() -> None:
    out = run(PinchGripper("continuous"), [0.09, 0.025, 0.019, 0.03, 0.039, 0.041])
    assert out[0] == 0.0
    assert out[1] < 1.0  # not yet pinched: follows the width
    assert out[2] == out[3] == out[4] == 1.0  # latched between 2 and 4 cm
    assert out[5] < 1.0


def test_continuous_width_follows_the_pinch() -> None:
    g = PinchGripper("continuous")
    assert g.update(0.08) == 0.0
    assert g.update(0.05) == pytest.approx(0.5)
    assert g.update(0.065) == pytest.approx(0.25)


def test_noise_around_a_threshold_does_not_flicker() -> None:
    g = PinchGripper("toggle")
    states = run(g, [0.05, 0.019, 0.021, 0.019, 0.022, 0.018, 0.03])
    assert states == [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]


def test_toggle_flips_once_per_pinch() -> None:
    g = PinchGripper("toggle")
    states = run(g, [0.06, 0.01, 0.06, 0.06, 0.01, 0.01, 0.06])
    assert states == [0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_thresholds_must_be_ordered() -> None:
    with pytest.raises(ValueError):
        PinchGripper(close_below=0.05, open_above=0.04)
