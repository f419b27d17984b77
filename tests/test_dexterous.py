"""Dexterous retargeting on the real Allegro model: task Jacobians, hand size, fingers, thumb."""

from __future__ import annotations

import mink
import numpy as np
import pytest

from retarget.dexterous import (
    CoreDistanceTask,
    DexterousRetargeter,
    HandSizeEstimator,
    PinchVectorTask,
    hand_length,
    robot_hand_length,
)
from retarget.ik import ArmIK
from retarget.synthetic_hand import synthetic_hand
from robots import allegro


@pytest.fixture(scope="module")
def model():  # type: ignore[no-untyped-def]
    return allegro.kinematic_model()  # floating wrist + hand: the palm moves too


def _numeric_jacobian(task: mink.Task, cfg: mink.Configuration, eps: float = 1e-6) -> np.ndarray:
    q0 = cfg.q.copy()
    cols = []
    for i in range(cfg.model.nv):
        dq = np.zeros(cfg.model.nv)
        dq[i] = eps
        cfg.update(cfg.integrate(dq, 1.0))
        e_plus = task.compute_error(cfg)
        cfg.update(q0)
        cols.append((e_plus - task.compute_error(cfg)) / eps)
    return np.column_stack(cols)


@pytest.mark.parametrize("task_kind", ["pinch", "core"])
def test_task_jacobians_match_finite_differences(model, task_kind: str) -> None:  # type: ignore[no-untyped-def]
    cfg = mink.Configuration(model)
    rng = np.random.default_rng(0)
    q = cfg.q.copy()
    q[:] = rng.uniform(-0.3, 0.3, size=model.nq)
    q[6:] = np.clip(q[6:] + 0.6, model.jnt_range[6:, 0], model.jnt_range[6:, 1])
    cfg.update(q)
    sites = dict(allegro.FINGERTIP_SITES)
    if task_kind == "pinch":
        task: mink.Task = PinchVectorTask(model, sites["thumb"], sites["index"], allegro.PALM_SITE)
    else:
        task = CoreDistanceTask(
            model,
            sites["thumb"].replace("_site", "_core"),
            sites["index"].replace("_site", "_core"),
            0.024,
        )
    J = task.compute_jacobian(cfg)
    assert np.allclose(J, _numeric_jacobian(task, cfg), atol=1e-4)


def test_hand_size_is_measured_in_the_first_second_and_frozen() -> None:
    est = HandSizeEstimator()
    big = synthetic_hand([0, 1, 0])
    for k in range(95):
        est.observe(big, k / 90)  # 0 … 1.04 s
    assert est.ready and est.length == pytest.approx(hand_length(big))
    est.observe(synthetic_hand([0, 1, 0], curl=1.0), 2.0)  # curling does not change it anyway
    assert est.length == pytest.approx(hand_length(big))
    assert hand_length(synthetic_hand([0, 1, 0], curl=1.0)) == pytest.approx(hand_length(big))


def _solve(joints: np.ndarray, ticks: int = 90) -> dict[str, np.ndarray]:
    m = allegro.hand_only_model()
    hand = allegro.make_hand(None)
    ik = ArmIK(m, [], dt=1 / 90, hands=[hand])
    dex = DexterousRetargeter(hand, robot_hand_length(m, hand))
    dex.observe(synthetic_hand([0, 0, 0]), 0.0)
    for _ in range(ticks):
        ik.solve({}, {"right": dex.targets(joints)})
    return ik.finger_tasks["right"].tip_positions(ik.configuration)


@pytest.mark.parametrize("finger", ["index", "middle", "ring"])
def test_thumb_opposes_each_finger(finger: str) -> None:
    tips = _solve(synthetic_hand([0, 0, 0], pinch=1.0, pinch_with=finger, curl=0.3))
    assert np.linalg.norm(tips["thumb"] - tips[finger]) < 0.015


def test_open_hand_tracks_the_scaled_fingertips() -> None:
    tips = _solve(synthetic_hand([0, 0, 0]))
    assert np.linalg.norm(tips["middle"] - np.array([0.0, 0.0, -robot_len()])) < 0.01


def robot_len() -> float:
    return robot_hand_length(allegro.hand_only_model(), allegro.make_hand(None))
