"""Writes tests/data/libero_90_0_agentview_raw.npy: robosuite's own agentview render of LIBERO task
libero_90/0 in its first init states (128×128, as LIBERO's environment returns it, block-averaged
to 32×32 RGB; shape (INIT_STATES, 32, 32, 3)), the reference of tests/test_libero.py's
image-orientation check.

Runs in the LIBERO venv (robosuite renders): `.venv-libero/bin/python tests/data/make_libero_reference.py`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "libero_90_0_agentview_raw.npy"
SIZE, BLOCK = 128, 4
INIT_STATES = 3


def main() -> int:
    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    suite = benchmark.get_benchmark_dict()["libero_90"]()
    task = suite.get_task(0)
    bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
    env = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=SIZE, camera_widths=SIZE)
    images = []
    for k in range(INIT_STATES):
        env.reset()
        env.set_init_state(suite.get_task_init_states(0)[k])
        obs = None
        for _ in range(5):  # the worker holds the arm (gripper open) from the init state on
            obs, _r, _d, _i = env.step([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
        assert obs is not None
        raw = np.asarray(obs["agentview_image"], dtype=np.float64)  # robosuite: OpenGL row order
        images.append(raw.reshape(SIZE // BLOCK, BLOCK, SIZE // BLOCK, BLOCK, 3).mean(axis=(1, 3)))
    np.save(OUT, np.round(np.stack(images)).astype(np.uint8))
    env.close()
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
