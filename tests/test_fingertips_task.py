"""FingertipsTask (retarget/tasks/fingertips_task.py): Jacobian and frame identities, real Allegro."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.tasks import FingertipsTask
from robots import allegro
from tests.task_checks import allegro_model, numeric_jacobian, random_configuration, wrist_dofs

SITES = [s for _, s in allegro.FINGERTIP_SITES]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_matches_finite_differences(seed: int) -> None:
    model = allegro_model()
    task = FingertipsTask(model, SITES, allegro.PALM_SITE)
    task.targets[:] = np.random.default_rng(seed).normal(0.0, 0.05, size=(len(SITES), 3))
    cfg = random_configuration(model, seed)
    J = task.compute_jacobian(cfg)
    assert J.shape == (3 * len(SITES), model.nv)
    assert np.allclose(J, numeric_jacobian(task.compute_error, cfg), atol=1e-6)


def test_moving_the_whole_hand_leaves_the_error_unchanged() -> None:
    """Palm-frame positions: the wrist joints' columns are zero (to first order and exactly)."""
    model = allegro_model()
    task = FingertipsTask(model, SITES, allegro.PALM_SITE)
    cfg = random_configuration(model, 3)
    e0 = task.compute_error(cfg)
    assert np.abs(task.compute_jacobian(cfg)[:, wrist_dofs(model)]).max() < 1e-9
    q = cfg.q.copy()
    q[[model.joint(j).qposadr[0] for j in allegro.WRIST_JOINTS]] += 0.2
    cfg.update(q)
    assert np.allclose(task.compute_error(cfg), e0, atol=1e-12)


def test_error_is_position_minus_target() -> None:
    model = allegro_model()
    task = FingertipsTask(model, SITES, allegro.PALM_SITE)
    cfg = random_configuration(model, 4)
    p = task.positions(cfg)
    for i in range(len(SITES)):
        task.set_target(i, p[i], cost=1.0)
    task.set_target(1, p[1] + [0.01, -0.02, 0.03], cost=2.0)
    e = task.compute_error(cfg).reshape(-1, 3)
    assert np.allclose(e[1], [-0.01, 0.02, -0.03]) and np.allclose(np.delete(e, 1, 0), 0.0)
    assert list(task.cost) == [1.0] * 3 + [2.0] * 3 + [1.0] * 6
