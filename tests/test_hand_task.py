"""HandTask (retarget/tasks/hand_task.py): the stacked rows are the component tasks' rows, and its
Jacobian matches finite differences, on the real Allegro with every pinch active."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.tasks import CoreDistanceTask, FingertipsTask, HandTask, PinchVectorTask
from robots import allegro
from tests.task_checks import allegro_model, numeric_jacobian, random_configuration, site

FINGERS = [f for f, _ in allegro.FINGERTIP_SITES]  # thumb first


def _hand_task(active: list[str]) -> tuple[HandTask, list[object]]:
    model = allegro_model()
    tips = FingertipsTask(model, [site(f) for f in FINGERS], allegro.PALM_SITE)
    rng = np.random.default_rng(1)
    for i in range(len(FINGERS)):
        tips.set_target(i, rng.normal(0.0, 0.05, 3), 1.0 - 0.2 * i)
    pinch = {
        f: PinchVectorTask(model, site("thumb"), site(f), allegro.PALM_SITE) for f in FINGERS[1:]
    }
    cores = {
        f: CoreDistanceTask(model, site("thumb", "core"), site(f, "core"), 0.026)
        for f in FINGERS[1:]
    }
    for k, f in enumerate(FINGERS[1:]):
        pinch[f].set_target(rng.normal(0.0, 0.02, 3), 1.0 + k)
        cores[f].set_cost(0.5 + k)
    task = HandTask(model, tips, 0, {f: FINGERS.index(f) for f in pinch}, pinch, cores)
    task.active = active
    parts: list[object] = [tips, *(pinch[f] for f in active), *(cores[f] for f in active)]
    return task, parts


@pytest.mark.parametrize("active", [[], ["index"], ["index", "middle", "ring"]])
def test_rows_are_the_component_tasks_rows(active: list[str]) -> None:
    task, parts = _hand_task(active)
    cfg = random_configuration(allegro_model(), 2)
    e = np.concatenate([p.compute_error(cfg) for p in parts])  # type: ignore[attr-defined]
    J = np.vstack([p.compute_jacobian(cfg) for p in parts])  # type: ignore[attr-defined]
    cost = np.concatenate([p.cost for p in parts])  # type: ignore[attr-defined]
    assert np.allclose(task.compute_error(cfg), e, atol=1e-12)
    assert np.allclose(task.compute_jacobian(cfg), J, atol=1e-12)
    H, c, _ = task.compute_qp_residual(cfg)
    assert np.allclose(H, cost[:, None] * J, atol=1e-12) and np.allclose(c, -cost * e, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_jacobian_matches_finite_differences(seed: int) -> None:
    task, _ = _hand_task(["index", "middle", "ring"])
    cfg = random_configuration(allegro_model(), seed)
    J = task.compute_jacobian(cfg)
    assert J.shape == (12 + 9 + 3, cfg.model.nv)
    assert np.allclose(J, numeric_jacobian(task.compute_error, cfg), atol=1e-6)
