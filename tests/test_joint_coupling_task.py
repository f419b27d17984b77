"""JointCouplingTask (retarget/tasks/joint_coupling_task.py): Jacobian and coupling, Allegro."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.tasks import JointCouplingTask
from robots import allegro
from tests.task_checks import allegro_model, numeric_jacobian, random_configuration

# (DIP, PIP) of index, middle, ring, as FingertipTasks couples them.
PAIRS = [(f"{allegro.PREFIX}{f}j3", f"{allegro.PREFIX}{f}j2") for f in ("ff", "mf", "rf")]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_matches_finite_differences(seed: int) -> None:
    model = allegro_model()
    task = JointCouplingTask(model, PAIRS, ratio=2 / 3, cost=0.05)
    cfg = random_configuration(model, seed)
    J = task.compute_jacobian(cfg)
    assert J.shape == (3, model.nv)
    assert np.allclose(J, numeric_jacobian(task.compute_error, cfg), atol=1e-8)


def test_error_is_zero_exactly_on_the_coupling() -> None:
    model = allegro_model()
    task = JointCouplingTask(model, PAIRS, ratio=2 / 3, cost=0.05)
    cfg = random_configuration(model, 7)
    q = cfg.q.copy()
    for dip, pip in PAIRS:
        q[model.joint(dip).qposadr[0]] = 2 / 3 * q[model.joint(pip).qposadr[0]]
    cfg.update(q)
    assert np.allclose(task.compute_error(cfg), 0.0, atol=1e-12)
    q[model.joint(PAIRS[1][0]).qposadr[0]] += 0.1  # the middle finger's DIP 0.1 rad past it
    cfg.update(q)
    assert np.allclose(task.compute_error(cfg), [0.0, 0.1, 0.0], atol=1e-12)
