"""NearCollisionLimit and HandCollisions (retarget/limits/): each row is minus the gradient of the
pair's signed distance (finite differences of `mj_geomDistance`), apart or inside, the bound is a distance per step,
and the joined hand limit gives the same rows as the per-pair limits. Real Allegro."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from retarget.limits import HandCollisions, NearCollisionLimit, collision_step_bound
from tests.task_checks import allegro_model, numeric_jacobian, random_configuration

# Thumb tip capsule vs each finger's tip capsule and distal link box.
THUMB = ["allegro/th_tip"]
FINGERS = [f"allegro/{f}_{link}" for f in ("ff", "mf", "rf") for link in ("tip", "distal")]
FAR = 0.3  # [m] detection distance beyond every pair: every pair gets its row


def _geoms(model: mujoco.MjModel, bodies: list[str]) -> list[int]:
    ids = [model.body(b).id for b in bodies]
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] in ids and model.geom_contype[g]]


def _limit(model: mujoco.MjModel, distmax: float = FAR) -> NearCollisionLimit:
    return NearCollisionLimit(
        model,
        [(_geoms(model, THUMB), _geoms(model, FINGERS))],
        gain=0.5,
        minimum_distance_from_collisions=0.002,
        collision_detection_distance=distmax,
    )


def _distances(limit: NearCollisionLimit, cfg: mink.Configuration) -> np.ndarray:
    return np.array(
        [
            mujoco.mj_geomDistance(cfg.model, cfg.data, g1, g2, FAR, None)
            for g1, g2 in limit.geom_id_pairs
        ]
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_are_minus_the_distance_gradient(seed: int) -> None:
    model = allegro_model()
    limit = _limit(model)
    cfg = random_configuration(model, seed)
    assert len(_distances(limit, cfg)) == 6  # apart or inside each other (seeds 0, 1: both)
    G = limit.compute_qp_inequalities(cfg, 1 / 90).G
    assert G is not None and G.shape == (6, model.nv)
    assert np.allclose(G, -numeric_jacobian(lambda c: _distances(limit, c), cfg), atol=1e-5)


def test_bound_is_a_distance_per_step() -> None:
    model = allegro_model()
    limit = _limit(model)
    cfg = random_configuration(model, 0)
    h = limit.compute_qp_inequalities(cfg, 1 / 90).h
    expected = [collision_step_bound(x, 0.002, 0.5, 0.0) for x in _distances(limit, cfg)]
    assert h is not None and np.allclose(h, expected, atol=1e-12)
    # Independent of dt (mink's divides by it), and piecewise as documented.
    assert np.allclose(limit.compute_qp_inequalities(cfg, 1 / 270).h, h)  # type: ignore[arg-type]
    assert collision_step_bound(0.012, 0.002, 0.5, 0.0) == pytest.approx(0.005)
    assert collision_step_bound(0.001, 0.002, 0.5, 0.005) == 0.0
    assert collision_step_bound(-0.004, 0.002, 0.5, 0.0) == 0.0
    assert collision_step_bound(-0.004, 0.002, 0.5, 0.001) == pytest.approx(-0.001)
    assert collision_step_bound(-0.001, 0.002, 0.5, 0.005) == pytest.approx(-0.0005)
    # HandSpec.collision_restore: within d_min, back out by gain × the shortfall, ≤ restore.
    assert collision_step_bound(0.001, 0.002, 0.5, 0.0, 0.0005) == pytest.approx(-0.0005)
    assert collision_step_bound(0.0016, 0.002, 0.5, 0.0, 0.0005) == pytest.approx(-0.0002)
    assert collision_step_bound(-0.004, 0.002, 0.5, 0.001, 0.0005) == pytest.approx(-0.001)
    assert collision_step_bound(0.003, 0.002, 0.5, 0.0, 0.0005) == pytest.approx(0.0005)


def test_far_pairs_get_no_row() -> None:
    model = allegro_model()
    cfg = random_configuration(model, 1)
    near = _distances(_limit(model), cfg) < 0.03
    G = _limit(model, 0.03).compute_qp_inequalities(cfg, 1 / 90).G
    assert (0 if G is None else len(G)) == int(near.sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hand_collisions_give_the_per_pair_rows(seed: int) -> None:
    """Guarded or fixed, the joined limit (spheres pre-filtered, distances cached) is the same QP."""
    model = allegro_model()
    cfg = random_configuration(model, seed)
    for distmax in (FAR, 0.03):
        single = _limit(model, distmax).compute_qp_inequalities(cfg, 1 / 90)
        joined = HandCollisions(model, [], {"index": _limit(model, distmax)})
        assert joined.compute_qp_inequalities(cfg, 1 / 90).G is None  # nothing guarded yet
        joined.set_guarded(frozenset({"index"}))
        both = joined.compute_qp_inequalities(cfg, 1 / 90)
        if single.G is None:
            assert both.G is None
            continue
        assert np.allclose(both.G, single.G, atol=1e-12)  # type: ignore[arg-type]
        assert np.allclose(both.h, single.h, atol=1e-12)  # type: ignore[arg-type]
