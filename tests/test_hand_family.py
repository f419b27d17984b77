"""Issue 26's hands over a family of operators (bench/dex_goals.py `Operator`: hand scale
0.85–1.15, per-finger curl noise, the wrist turned up to 20°), on seeds never used while tuning:
a held fist is still, in the IK and on the simulated robot, and the thumb meets every finger."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from bench import dex_goals

SETUPS = dex_goals.HAND_SETUPS
# LEAP's fist over the family is not met (docs/robots.md): its thumb ends inside the hand and
# one operator's fist chatters; its thumb–finger oppositions are.
ALLEGRO_SETUPS = ("allegro", "franka-allegro", "kinova-allegro")
SEEDS = dex_goals.HELD_OUT_SEEDS[:4]  # the benchmark runs all of HELD_OUT_SEEDS


@pytest.fixture(scope="module", params=SETUPS)
def family(request: pytest.FixtureRequest) -> tuple[str, dict[str, Any]]:
    return request.param, dex_goals.family(request.param, SEEDS)


def test_operators_differ_in_size_curl_and_wrist() -> None:
    ops = [dex_goals.Operator.draw(s) for s in dex_goals.HELD_OUT_SEEDS]
    scales = [op.scale for op in ops]
    assert min(scales) < 0.95 and max(scales) > 1.05
    assert all(0.85 <= s <= 1.15 for s in scales)
    assert not set(dex_goals.HELD_OUT_SEEDS) & set(dex_goals.TUNING_SEEDS)
    angles = [np.degrees(2 * np.arccos(min(1.0, abs(float(op.wrist[0]))))) for op in ops]
    assert max(angles) <= dex_goals.WRIST_DEG + 1e-9 and max(angles) > 10.0
    for op in ops:
        assert max(abs(n) for n in op.curl_noise.values()) <= dex_goals.CURL_NOISE


@pytest.mark.parametrize("family", ALLEGRO_SETUPS, indirect=True)
def test_held_fist_moves_no_joint_more_than_2_mrad_a_tick(
    family: tuple[str, dict[str, Any]],
) -> None:
    setup, f = family
    for seed, m in f["members"].items():
        assert m["fist_max_step_rad"] <= dex_goals.REST_STEP, (setup, seed, m)
        assert m["fist_chatter_frames"] == 0, (setup, seed, m)
        # Nothing for the simulated hand to chatter on: the thumb is outside the hand.
        assert m["fist_thumb_clearance_mm"] >= 0.0, (setup, seed, m)


@pytest.mark.parametrize("family", ALLEGRO_SETUPS, indirect=True)
def test_fist_closes_60_percent(family: tuple[str, dict[str, Any]]) -> None:
    setup, f = family
    assert f["fist_min_closure"] >= 0.6, (setup, f["members"])


def test_thumb_meets_index_middle_and_ring(family: tuple[str, dict[str, Any]]) -> None:
    setup, f = family
    for seed, m in f["members"].items():
        for finger in dex_goals.TIP_ROWS:
            assert -1.0 <= m[f"{finger}_gap_mm"] <= 3.0, (setup, seed, finger, m)
            assert m[f"{finger}_penetration_mm"] <= 0.5, (setup, seed, finger, m)


@pytest.mark.parametrize("setup", ALLEGRO_SETUPS)
def test_simulated_fist_is_still(setup: str) -> None:
    """What `/api/status` reports: the measured hand joints of the simulated robot, through the
    server's control loop, a fist held 4 s (issue 26 measured 5.3 mrad between samples; before
    the thumb–proximal pairs, 48 mrad a tick on `allegro`)."""
    seed = None if setup == "allegro" else dex_goals.HELD_OUT_SEEDS[0]
    r = dex_goals.sim_fist(setup, seed)
    assert r["engaged"], r
    assert r["max_step_rad"] <= dex_goals.REST_STEP and r["chatter_ticks"] == 0, r
