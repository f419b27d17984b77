"""PinchVectorTask (retarget/tasks/pinch_vector_task.py): Jacobian and frame identities, Allegro."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.tasks import FingertipsTask, PinchVectorTask
from robots import allegro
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
    task = PinchVectorTask(model, site("thumb"), site(finger), allegro.PALM_SITE)
    task.set_target(np.array([0.0, 0.01, -0.02]), 4.0)
    cfg = random_configuration(model, seed)
    J = task.compute_jacobian(cfg)
    assert J.shape == (3, model.nv)
    assert np.allclose(J, numeric_jacobian(task.compute_error, cfg), atol=1e-6)
    assert np.abs(J[:, wrist_dofs(model)]).max() < 1e-9  # arm motion carries the whole hand


def test_vector_is_the_difference_of_the_palm_frame_tips() -> None:
    model = allegro_model()
    task = PinchVectorTask(model, site("thumb"), site("ring"), allegro.PALM_SITE)
    tips = FingertipsTask(model, [site("thumb"), site("ring")], allegro.PALM_SITE)
    cfg = random_configuration(model, 5)
    p = tips.positions(cfg)
    assert np.allclose(task.compute_error(cfg), p[1] - p[0], atol=1e-12)
    J = tips.compute_jacobian(cfg)
    assert np.allclose(task.compute_jacobian(cfg), J[3:] - J[:3], atol=1e-12)
