"""CoreDistanceTask (retarget/tasks/core_distance_task.py): Jacobian and distance, real Allegro."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.tasks import CoreDistanceTask
from tests.task_checks import (
    allegro_model,
    numeric_jacobian,
    random_configuration,
    site,
    wrist_dofs,
)


@pytest.mark.parametrize("finger", ["index", "middle", "ring"])
@pytest.mark.parametrize("seed", [0, 1])
def test_jacobian_matches_finite_differences(finger: str, seed: int) -> None:
    model = allegro_model()
    task = CoreDistanceTask(model, site("thumb", "core"), site(finger, "core"), 0.026)
    cfg = random_configuration(model, seed)
    J = task.compute_jacobian(cfg)
    assert J.shape == (1, model.nv)
    assert np.allclose(J, numeric_jacobian(task.compute_error, cfg), atol=1e-6)
    assert np.abs(J[:, wrist_dofs(model)]).max() < 1e-9  # a distance: rigid motion keeps it


def test_error_is_the_core_distance_minus_its_target() -> None:
    model = allegro_model()
    task = CoreDistanceTask(model, site("thumb", "core"), site("index", "core"), 0.026)
    cfg = random_configuration(model, 6)
    d = cfg.data
    a, b = model.site(site("thumb", "core")).id, model.site(site("index", "core")).id
    dist = float(np.linalg.norm(d.site_xpos[b] - d.site_xpos[a]))
    assert task.compute_error(cfg) == pytest.approx([dist - 0.026], abs=1e-12)
    task.set_cost(3.0)
    assert list(task.cost) == [3.0]
