"""retarget/qp.py and `HandTask` solve mink's IK QP: on real hand setups, the same velocity as
`mink.solve_ik` with every fingertip, pinch-vector and core-distance task given separately."""

from __future__ import annotations

import mink
import numpy as np
import pytest

from bench import dex_goals
from retarget.synthetic_hand import synthetic_hand
from robots.registry import get_setup


@pytest.mark.parametrize("setup", ["kinova-allegro", "xarm7-leap"])
def test_fast_qp_matches_mink(setup: str) -> None:
    rig = dex_goals.Rig.build(get_setup(setup).spec)
    ik = rig.ik
    assert ik._qp is not None
    ft = ik.finger_tasks[rig.hand.name]
    rig.tick(synthetic_hand([0, 0, 0]))  # sets the arm's frame target
    compared = 0
    # An open hand closing into a thumb–ring pinch: posture, damping, tip, coupling, pinch and
    # core tasks, the arm frame task, range/velocity box bounds and the collision limits' rows.
    for k in range(40):
        pose = synthetic_hand([0, 0, 0], pinch=min(1.0, k / 25), pinch_with="ring", curl=0.3)
        targets = rig.dex.targets(pose)
        ft.set_targets(targets)
        common = [*ik.frame_tasks.values(), ik.posture_task, ik.damping_task]
        tasks = [*common, *ft.active_tasks()]
        separate = [
            *common,
            ft.tips_task,
            *ft.coupling,
            *(ft.pinch_tasks[f] for f in targets.pinch if targets.pinch[f][1] > 0),
            *(
                ft.core_tasks[f]
                for f in targets.pinch
                if targets.pinch[f][1] > 0 and f in ft.core_tasks
            ),
        ]
        limits = [*ik.limits, *ft.limits()]
        # The collision limits one per pair group, as mink builds them, for the reference.
        one_by_one = [
            *ik.limits,
            *ft.fixed_limits,
            *(ft.guard_limits[f] for f in sorted(targets.guarded)),
        ]
        dt = ik.dt / ik.max_iters
        v = ik._qp.solve(ik.configuration, tasks, limits[2:], dt, damping=1e-3)
        ref = mink.solve_ik(ik.configuration, separate, dt, "daqp", damping=1e-3, limits=one_by_one)
        np.testing.assert_allclose(v * dt, ref * dt, atol=1e-9)
        compared += 1
        rig.tick(pose)
    assert compared == 40
    assert ft.hand_task.active, "no pinch task was on: the stacked pinch rows went untested"
    assert ft.collisions.compute_qp_inequalities(ik.configuration, 0.01).G is not None, (
        "no thumb–finger pair came within detection distance: the collision rows went untested"
    )
